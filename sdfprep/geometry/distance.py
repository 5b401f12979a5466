"""Exact point-to-triangle distances, and the mesh BVH for ray queries.

:class:`CertifiedDistance` is what signed distances use: libigl's AABB tree searched entirely in
float64, so the triangle it returns is the nearest one (up to float64 ties) and the distance
is the float64 point-triangle distance to it. A float32 search is not enough: open3d's float32
closest-point routine misjudges sliver triangles (measured: errors of 1e-2 to 2 mesh units on
triangles of quality 2 area / longest edge^2 below 1e-3, 2e-4 below 1e-2), so on CAD-like
meshes it returned a triangle that was not the nearest for ~1 % of the points near the
surface, and the stored distance was 4-20x too large there.

:class:`TriangleScene` (open3d's ``RaycastingScene``, Embree, float32) is kept for what it does
well: lists of ray intersections and first hits, used for signs. Both work in a frame centred
on the mesh, which keeps coordinates small when a mesh sits far from the origin.
"""

from __future__ import annotations

import numpy as np

from .._optional import require
from ..threads import default_threads
from ..tolerances import SLIVER_QUALITY


def closest_point_on_triangles(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Closest point on each triangle to each point (pairwise, vectorised, float64).

    Parameters
    ----------
    points : (N, 3) float64 (or wider)
    tri : (N, 3, 3) float64 (or wider)
        Triangle ``i``'s three corners, same frame and unit as ``points``.

    Returns
    -------
    (N, 3) float64, or the wider input type (``np.longdouble``)
        Closest points; degenerate triangles (zero area) are handled as segments/points.

    Notes
    -----
    Region classification by barycentric tests (Ericson, *Real-Time Collision Detection*,
    5.1.5), evaluated for all points at once with masks.
    """
    # float64, or wider when given wider (tests use np.longdouble for reference values)
    dt = np.result_type(np.asarray(points).dtype, np.asarray(tri).dtype, np.float64)
    p = np.asarray(points, dt)
    tri = np.asarray(tri, dt)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)

    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    out = np.empty_like(p)
    done = np.zeros(len(p), bool)

    def assign(mask, value):
        m = mask & ~done
        if m.any():
            out[m] = value[m] if value.ndim == 2 else value
            done[m] = True
        return m

    with np.errstate(divide="ignore", invalid="ignore"):
        # vertex regions
        assign((d1 <= 0) & (d2 <= 0), a)
        assign((d3 >= 0) & (d4 <= d3), b)
        assign((d6 >= 0) & (d5 <= d6), c)
        # edge regions
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = np.where(m, d1 / (d1 - d3), 0.0)
        assign(m, a + t[:, None] * ab)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = np.where(m, d2 / (d2 - d6), 0.0)
        assign(m, a + t[:, None] * ac)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = np.where(m, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        assign(m, b + t[:, None] * (c - b))
        # face interior
        denom = va + vb + vc
        rest = ~done
        if rest.any():
            inv = 1.0 / denom[rest]
            v_ = (vb[rest] * inv)[:, None]
            w_ = (vc[rest] * inv)[:, None]
            out[rest] = a[rest] + ab[rest] * v_ + ac[rest] * w_
    # Degenerate triangles (zero area) can leave NaN (0/0, e.g. two equal corners). Such a
    # triangle is the union of its three edges (collinear corners: its longest edge), so the
    # closest point is the nearest of the three segments' closest points.
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        q, corners = p[bad], tri[bad]
        best = corners[:, 0].copy()  # kept only if every edge distance is NaN or inf
        best_d = np.full(len(q), np.inf, dt)
        for i, j in ((0, 1), (0, 2), (1, 2)):
            on = _closest_on_segments(q, corners[:, i], corners[:, j])
            d = np.einsum("ij,ij->i", on - q, on - q)
            closer = d < best_d
            best[closer], best_d[closer] = on[closer], d[closer]
        out[bad] = best
    return out


def _closest_on_segments(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest point of each segment ``a[i] b[i]`` to ``points[i]`` ((N, 3) each); a segment
    of zero length is its point."""
    ab = b - a
    length2 = np.einsum("ij,ij->i", ab, ab)
    along = np.einsum("ij,ij->i", points - a, ab)
    t = np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0)
    return a + np.clip(t, 0.0, 1.0)[:, None] * ab


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """Insert two zero bits after each of the low 21 bits of ``x`` (uint64)."""
    x = x & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def spatial_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """A permutation (N,) int64 that visits ``points`` (N, 3) along a Morton (Z-order) curve.

    Queries in this order touch the same BVH nodes and triangles one after another, which
    keeps them in the CPU caches: libigl's float64 search runs ~1.4x faster on a sample's
    40,000 points, Embree's ray lists ~1.1x (bench/bench_sample.py). Results do not depend
    on the order.
    """
    p = np.asarray(points, np.float64)
    if len(p) < 2:
        return np.arange(len(p))
    lo, hi = p.min(axis=0), p.max(axis=0)
    scale = (2**bits - 1) / np.maximum(hi - lo, 1e-300)
    q = ((p - lo) * scale).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) \
        | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(code)


def _sliver_edges(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edges of a mesh's slivers: triangles of quality (height over the longest edge,
    ``2 area / longest^2``) below :data:`~sdfprep.tolerances.SLIVER_QUALITY`, zero-area ones
    included.

    Parameters
    ----------
    v : (V, 3) float64
    f : (F, 3) int64

    Returns
    -------
    edges : (E, 2) int64
        Each undirected edge once (smaller vertex index first), in order of first occurrence.
    owner : (E,) int64
        A triangle (index into ``f``) the edge belongs to: the first sliver that has it.
    """
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    longest2 = np.max([np.einsum("ij,ij->i", x, x) for x in (b - a, c - b, a - c)], axis=0)
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    with np.errstate(invalid="ignore"):  # 0 / 0 for a triangle that is a point
        quality = twice_area / longest2
    sliver = np.flatnonzero(~(quality >= SLIVER_QUALITY))  # NaN (a point) is a sliver
    pairs = np.sort(f[sliver][:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2))  # along each row
    _, first = np.unique(pairs, axis=0, return_index=True)
    first = np.sort(first)
    return pairs[first], np.repeat(sliver, 3)[first]


class CertifiedDistance:
    """Nearest triangle and distance for many points, searched in float64 (libigl AABB tree).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Degenerate (zero-area) triangles are allowed: they are segments or points.

    Notes
    -----
    The tree is built once (a few ms for 30k triangles); queries use libigl's threads
    (``IGL_NUM_THREADS``, set by :func:`sdfprep.pin_threads`).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        igl = require("igl")
        self.origin = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._v = np.ascontiguousarray(vertices - self.origin, np.float64)
        self._f = np.ascontiguousarray(faces, np.int64)
        self._tree = igl.AABB()
        self._tree.init(self._v, self._f)
        # Slivers are searched as their edges too (tolerances.SLIVER_QUALITY): libigl's
        # closest point on a flat triangle can be far off, and a sliver whose distance comes
        # out too large is not even found.
        self._edges, self._edge_owner = _sliver_edges(self._v, self._f)
        self._edge_tree = None
        if len(self._edges):
            self._edge_tree = igl.AABB()
            self._edge_tree.init(self._v, self._edges)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance of each point to the mesh.

        Parameters
        ----------
        points : (N, 3) float64
            Same frame and unit as the vertices.

        Returns
        -------
        distance : (N,) float64
            Euclidean distance to the nearest triangle, the vertices' unit.
        triangle : (N,) int64
            Index of that triangle (into ``faces``).
        closest : (N, 3) float64
            The closest point on it, in the caller's frame.
        """
        q = np.ascontiguousarray(np.asarray(points, np.float64) - self.origin)
        if len(q) == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))
        sq, tri, closest = self._tree.squared_distance(self._v, self._f, q)
        if self._edge_tree is not None:
            # both answers are distances to points of the mesh: the smaller is the better one
            # (libigl returns (N,) float64, (N,) int64 and (N, 3) float64 arrays)
            esq, edge, on = self._edge_tree.squared_distance(self._v, self._edges, q)
            closer = esq < sq
            sq = np.where(closer, esq, sq)
            tri = np.where(closer, self._edge_owner[edge], tri)
            closest = np.where(closer[:, None], on, closest)
        return (np.sqrt(np.maximum(sq, 0.0)), np.asarray(tri, np.int64).reshape(-1),
                np.asarray(closest) + self.origin)


class TriangleScene:
    """A mesh's BVH for closest-point and ray queries (wraps open3d ``RaycastingScene``).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        A mesh already checked by :func:`sdfprep.geometry.mesh.as_mesh_arrays`.

    Notes
    -----
    The scene stores the mesh shifted by ``-origin`` (the bounding-box centre) in float32;
    every query shifts its inputs the same way. Results are in the caller's frame.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        o3d = require("open3d")
        self.vertices = vertices
        self.faces = faces
        self.origin = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(vertices - self.origin, np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)),
        )
        self._o3c = o3d.core

    def _threads(self, threads: int | None) -> int:
        return default_threads() if threads is None else int(threads)

    def closest_triangle(self, points: np.ndarray, threads: int | None = None) -> np.ndarray:
        """Index of the closest triangle to each point, (N,) int64 (float32 BVH search)."""
        q = self._o3c.Tensor(np.ascontiguousarray(points - self.origin, np.float32))
        ans = self._scene.compute_closest_points(q, nthreads=self._threads(threads))
        return ans["primitive_ids"].numpy().astype(np.int64)

    def distance(
        self, points: np.ndarray, threads: int | None = None, refine: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unsigned distance from each point to the mesh, by open3d's float32 search.

        Not used for signed distances (see :class:`CertifiedDistance`: the float32 search
        can return a triangle that is not the nearest on slivers); kept for comparisons.
        With ``refine`` (default) the closest point on the BVH's closest triangle is recomputed
        in float64; without, the BVH's float32 closest point is used (error ~1e-7 of the
        mesh's size, since the BVH works in a centred frame), which saves ~15 % of a query.

        Returns
        -------
        distance : (N,) float64
            Euclidean point-to-triangle distance, float64, in the mesh's unit.
        triangle : (N,) int64
            Index of the closest triangle.
        closest : (N, 3) float64
            The closest point on that triangle.
        """
        if refine:
            tri_id = self.closest_triangle(points, threads)
            tri = self.vertices[self.faces[tri_id]]
            closest = closest_point_on_triangles(points, tri)
        else:
            q = self._o3c.Tensor(np.ascontiguousarray(points - self.origin, np.float32))
            ans = self._scene.compute_closest_points(q, nthreads=self._threads(threads))
            tri_id = ans["primitive_ids"].numpy().astype(np.int64)
            closest = ans["points"].numpy().astype(np.float64) + self.origin
        dist = np.linalg.norm(points - closest, axis=1)
        return dist, tri_id, closest

    def list_intersections(
        self, origins: np.ndarray, directions: np.ndarray, threads: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every intersection of each ray (origin + t * direction, t > 0) with the mesh.

        Returns
        -------
        ray_ids : (H,) int64
            Which ray each hit belongs to.
        triangle : (H,) int64
            Which triangle it hit.
        """
        rays = np.empty((len(origins), 6), np.float32)
        rays[:, :3] = origins - self.origin
        rays[:, 3:] = directions
        ans = self._scene.list_intersections(
            self._o3c.Tensor(rays), nthreads=self._threads(threads)
        )
        return (
            ans["ray_ids"].numpy().astype(np.int64),
            ans["primitive_ids"].numpy().astype(np.int64),
        )

    def first_hits(
        self, origins: np.ndarray, directions: np.ndarray, threads: int | None = None,
        with_uv: bool = False,
    ):
        """Triangle hit first by each ray, (N,) int64, -1 where the ray misses.

        With ``with_uv`` also the hit's barycentric coordinates u, v ((N,) float32 each).
        """
        rays = np.empty((len(origins), 6), np.float32)
        rays[:, :3] = origins - self.origin
        rays[:, 3:] = directions
        ans = self._scene.cast_rays(self._o3c.Tensor(rays), nthreads=self._threads(threads))
        ids = ans["primitive_ids"].numpy().astype(np.int64)
        ids[ids == 4294967295] = -1  # open3d's INVALID_ID
        if with_uv:
            uv = ans["primitive_uvs"].numpy()
            return ids, uv[:, 0], uv[:, 1]
        return ids
