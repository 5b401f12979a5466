"""Generalised winding numbers: exact, fast-approximate, and by signed ray crossings.

Inside means winding number > 0.5 (:data:`~sdfprep.tolerances.WINDING_INSIDE_THRESHOLD`).

* :func:`exact_winding_numbers` sums the signed solid angles of all triangles
  (van Oosterom & Strackee): exact, O(points x faces); used for references and for the few
  points a fast method leaves ambiguous.
* :func:`ray_winding_numbers` counts signed crossings along rays. For a CLOSED, consistently
  oriented mesh the winding number is an integer, constant between surface sheets, changing by
  +1/-1 at every crossing; counting crossings (+1 leaving through a face, -1 entering) along a
  ray to infinity gives it exactly. Unlike ray parity it stays right inside overlapping closed
  parts (winding 2, "inside") and in self-intersecting regions (MANO fingers). Several rays are
  cast per point and the median kept, so a ray that grazes an edge (counted twice or not at
  all in float32) cannot flip a sign.
* :func:`fast_winding_numbers` (point-cloud-utils' Barnes-Hut approximation) for open meshes,
  where the winding number is fractional; values near 0.5 are recomputed exactly by
  :func:`hierarchical_exact_winding_numbers` (libigl, exact and tree-accelerated).
"""

from __future__ import annotations

import numpy as np

from .._optional import require
from ..tolerances import FAST_WINDING_EXACT_MARGIN, WINDING_INSIDE_THRESHOLD

#: Fixed, generic ray directions (unit vectors, not aligned with any axis or diagonal), so that
#: axis-aligned meshes (boxes, voxel-like models) never present an edge along a ray.
RAY_DIRECTIONS = np.array(
    [
        [0.5377, 0.8131, 0.2234],
        [-0.6112, 0.1987, -0.7661],
        [0.3119, -0.7431, 0.5920],
        [-0.2743, -0.4562, -0.8467],
        [0.8719, -0.3187, -0.3717],
    ]
)
RAY_DIRECTIONS /= np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True)


def exact_winding_numbers(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, batch_elems: int = 4_000_000
) -> np.ndarray:
    """Exact generalised winding number of each point, (N,) float64.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    points : (N, 3) float64
    batch_elems : int
        Bound on points x faces evaluated at once (memory ~ 100 B per element).

    Notes
    -----
    w(p) = 1/(4 pi) sum_f Omega_f(p), with the solid angle of triangle (a, b, c) seen from p
    Omega = 2 atan2(a.(b x c), |a||b||c| + (a.b)|c| + (b.c)|a| + (c.a)|b|), a, b, c relative
    to p. Cost O(N F): intended for small meshes and for the few ambiguous points.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    p = np.asarray(points, np.float64)
    out = np.empty(len(p))
    step = max(1, batch_elems // max(1, len(f)))
    A, B, C = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    for s in range(0, len(p), step):
        q = p[s : s + step, None, :]
        a, b, c = A[None] - q, B[None] - q, C[None] - q
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ijk,ijk->ij", a, b) * lc
            + np.einsum("ijk,ijk->ij", b, c) * la
            + np.einsum("ijk,ijk->ij", c, a) * lb
        )
        out[s : s + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def fast_winding_numbers(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, int]:
    """Winding numbers for open (or non-manifold) meshes: fast approximation, exact near 0.5.

    Returns
    -------
    winding : (N,) float64
    n_exact : int
        How many points were recomputed exactly because the approximation was within
        :data:`~sdfprep.tolerances.FAST_WINDING_EXACT_MARGIN` of the inside threshold.
    """
    pcu = require("point_cloud_utils")
    # Centred on the mesh: the approximation's tree is 2.3x slower on a mesh 0.6 m from the
    # origin (a camera frame) than on the same mesh centred (measured; values identical).
    centre = 0.5 * (np.min(vertices, axis=0) + np.max(vertices, axis=0))
    w = np.asarray(
        pcu.triangle_soup_fast_winding_number(
            np.ascontiguousarray(vertices - centre, np.float64),
            np.ascontiguousarray(faces, np.int64),
            np.ascontiguousarray(points - centre, np.float64),
        ),
        np.float64,
    ).reshape(-1)
    ambiguous = np.flatnonzero(np.abs(w - WINDING_INSIDE_THRESHOLD) < FAST_WINDING_EXACT_MARGIN)
    if len(ambiguous):
        w[ambiguous] = hierarchical_exact_winding_numbers(vertices, faces, points[ambiguous])
    return w, int(len(ambiguous))


def hierarchical_exact_winding_numbers(vertices: np.ndarray, faces: np.ndarray,
                                       points: np.ndarray) -> np.ndarray:
    """Exact generalised winding numbers, (N,) float64, by libigl's hierarchical evaluation.

    Same value as :func:`exact_winding_numbers` (to float64 round-off: tested), at a cost of
    roughly O(log F) per point instead of O(F): libigl's ``winding_number`` descends a
    bounding-box tree and replaces every subtree whose box does not contain the point by the
    (exact) solid angle of a fan over that subtree's boundary edges (Jacobson et al. 2013).
    On a 30k-triangle open mesh: ~40 us per point against ~12 ms for the full sum.

    Known limit (libigl 2.6.3): for a query point within ~1e-17 of a symmetry plane of the
    mesh (a revolved bottle's centroid, ``(9.8e-19, 0, 0)``, on the plane x = 0 where its
    meridian vertices lie at ~1e-17) identical calls returned 1.0, 0.91 or 0.59. The points
    sdfprep asks about are surface samples plus Gaussian noise, never that close to such a
    plane, and none of 6,000 random points x 20 repeats on three meshes differed from the
    full sum; references in the tests use the full sum where the point is constructed.
    """
    igl = require("igl")
    p = np.ascontiguousarray(points, np.float64)
    if len(p) == 0:
        return np.zeros(0)
    return np.asarray(igl.winding_number(np.ascontiguousarray(vertices, np.float64),
                                         np.ascontiguousarray(faces, np.int64), p),
                      np.float64).reshape(-1)


def ray_winding_numbers(
    scene, face_normals: np.ndarray, points: np.ndarray, n_rays: int = 3, threads=None
) -> np.ndarray:
    """Winding numbers of a CLOSED, consistently oriented mesh by signed ray crossings.

    Parameters
    ----------
    scene : TriangleScene
        The mesh's BVH (:class:`sdfprep.geometry.distance.TriangleScene`).
    face_normals : (F, 3) float64
        Face normals following the faces' vertex order (need not be unit length).
    points : (N, 3) float64
    n_rays : int
        Rays per point (odd, <= 5); the per-point median of the ray counts is returned.
        Only (n_rays + 1) // 2 rays are cast to a point whose counts already agree.

    Returns
    -------
    (N,) int64
        The winding number (0 outside, 1 inside one body, 2 inside two overlapping parts,
        -1 inside an inward-oriented mesh).
    """
    if not 1 <= n_rays <= len(RAY_DIRECTIONS) or n_rays % 2 == 0:
        raise ValueError(f"n_rays must be odd and <= {len(RAY_DIRECTIONS)}, got {n_rays}")
    points = np.asarray(points, np.float64)
    # A closed surface winds 0 times around every point outside its bounding box (it lies
    # inside the box, so a ray leaving the box away from it crosses nothing): no rays there.
    # About half of a sample's points lie outside each mesh's box.
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    in_box = np.flatnonzero(((points >= lo) & (points <= hi)).all(axis=1))
    result = np.zeros(len(points), np.int64)
    if len(in_box) == 0:
        return result
    if len(in_box) < len(points):
        result[in_box] = ray_winding_numbers(scene, face_normals, points[in_box], n_rays, threads)
        return result

    def cast(k: int, pts: np.ndarray) -> np.ndarray:
        d = RAY_DIRECTIONS[k]
        ray_ids, tri = scene.list_intersections(pts, np.broadcast_to(d, pts.shape), threads)
        # +1 when the ray leaves through the face (normal along the ray), -1 when it enters.
        crossing = np.sign(face_normals[tri] @ d)
        return np.bincount(ray_ids, weights=crossing, minlength=len(pts)).astype(np.int64)

    # A majority needs (n+1)/2 equal counts: cast that many rays to every point, and the rest
    # only to the points where those disagree (rare: a ray grazing an edge or a vertex).
    first = (n_rays + 1) // 2
    counts = np.stack([cast(k, points) for k in range(first)])
    result = counts[0].copy()
    if n_rays == 1:
        return result
    undecided = np.flatnonzero((counts != counts[0]).any(axis=0))
    if len(undecided):
        rest = [cast(k, points[undecided]) for k in range(first, n_rays)]
        allc = np.vstack([counts[:, undecided]] + rest)
        result[undecided] = np.median(allc, axis=0).astype(np.int64)
    return result


def _patch_lies_on_mesh(vertices: np.ndarray, faces: np.ndarray, patch_tris: np.ndarray) -> bool:
    """Whether any patch triangle overlaps the mesh's own surface (a flat sheet's patch lies on
    the sheet): the closed mesh would then hold coincident faces, which a ray reports once,
    so crossings would miscount. Tested at 7 points inside each patch triangle (centroid and
    points towards each corner and edge), against the mesh with a float64 search."""
    from .distance import CertifiedDistance

    bary = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4], [2, 2, 1], [1, 2, 2],
                     [2, 1, 2]], np.float64)
    bary /= bary.sum(axis=1, keepdims=True)
    probes = np.einsum("kj,tjd->tkd", bary, patch_tris).reshape(-1, 3)
    size = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    d, _, _ = CertifiedDistance(vertices, faces).query(probes)
    return bool((d <= 1e-9 * size).any())


class PatchedWinding:
    """Exact generalised winding numbers of an OPEN, consistently oriented manifold mesh.

    The winding number is additive over triangles. Closing every hole with a fan of triangles
    around the hole's centroid (a *patch*, oriented against the hole's boundary) gives a
    closed surface, whose winding number is an integer computed exactly by signed ray
    crossings; the open mesh's winding number is that integer minus the patches' own
    winding number, a sum of solid angles over the few patch triangles:

        w_open(p) = w_closed(p) - w_patches(p)

    A patch's solid angle is evaluated exactly for points near it and by its dipole term far
    from it; points whose result lies within 0.1 of the 0.5 threshold are recomputed with
    every patch exactly. Cost: the closed-mesh ray cost plus O(points near holes x patch
    triangles), instead of a hierarchical approximation over the whole mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Manifold, consistently oriented, with boundary loops (see :meth:`build`).
    """

    #: Ambiguity margin around the threshold for the all-exact recomputation.
    MARGIN = 0.1
    #: A patch is "near" a point within its radius plus this many times its size.
    NEAR = 2.0

    def __init__(self, closed_vertices, closed_faces, patch_tris, patch_centres, patch_radii,
                 patch_vector_areas, patch_slices):
        from .distance import TriangleScene
        from .mesh import face_cross

        self.scene = TriangleScene(closed_vertices, closed_faces)
        self.normals = face_cross(closed_vertices, closed_faces)
        self.patch_tris = patch_tris  # (P, 3, 3) all patch triangles' corners
        self.patch_centres = patch_centres  # (H, 3)
        self.patch_radii = patch_radii  # (H,)
        self.patch_vector_areas = patch_vector_areas  # (H, 3)
        self.patch_slices = patch_slices  # (H, 2) rows of patch_tris per hole

    @classmethod
    def build(cls, vertices: np.ndarray, faces: np.ndarray):
        """Patch the holes of a welded mesh; None when its boundary is not simple loops or a
        patch lies in the plane of mesh faces (coincident faces miscount ray crossings)."""
        n = len(vertices)
        a = faces.reshape(-1)
        b = faces[:, [1, 2, 0]].reshape(-1)
        key = a * n + b
        rev = b * n + a
        boundary = ~np.isin(key, rev)
        ba, bb = a[boundary], b[boundary]
        if len(ba) == 0:
            return None  # closed
        # The boundary half-edges form a 1-cycle (in-degree = out-degree at every vertex), so
        # walking unused outgoing edges until back at the start splits it into closed loops,
        # also at pinch vertices shared by two holes. Any such split patches correctly: the
        # patches' boundary is the reverse of the mesh's boundary either way.
        outgoing: dict[int, list[int]] = {}
        for u, w_ in zip(ba.tolist(), bb.tolist(), strict=True):
            outgoing.setdefault(u, []).append(w_)
        indeg = np.bincount(bb, minlength=n)
        outdeg = np.bincount(ba, minlength=n)
        if not np.array_equal(indeg, outdeg):
            return None
        loops = []
        for start in list(outgoing):
            while outgoing[start]:
                loop = [start]
                cur = outgoing[start].pop()
                while cur != start:
                    loop.append(cur)
                    if not outgoing.get(cur):
                        return None
                    cur = outgoing[cur].pop()
                if len(loop) >= 3:
                    loops.append(np.asarray(loop, np.int64))
                elif len(loop) == 2:  # two half-edges u->v->u: a slit, patched by nothing
                    continue
        new_vertices = [vertices]
        new_faces = [faces]
        tris, centres, radii, areas, slices = [], [], [], [], []
        next_index = n
        row = 0
        for loop in loops:
            ring = vertices[loop]
            c = ring.mean(axis=0)
            # boundary half-edge loop[i] -> loop[i+1]; the patch triangle holds the reverse
            fa = loop
            fb = np.roll(loop, -1)
            fan = np.stack([fb, fa, np.full(len(loop), next_index)], axis=1)
            new_vertices.append(c[None])
            new_faces.append(fan)
            corners = np.stack([vertices[fb], vertices[fa], np.broadcast_to(c, ring.shape)], axis=1)
            tris.append(corners)
            centres.append(c)
            radii.append(float(np.linalg.norm(ring - c, axis=1).max()))
            areas.append(0.5 * np.cross(corners[:, 1] - corners[:, 0],
                                        corners[:, 2] - corners[:, 0]).sum(axis=0))
            slices.append((row, row + len(loop)))
            row += len(loop)
            next_index += 1
        closed_v, closed_f = np.vstack(new_vertices), np.vstack(new_faces)
        patch_tris = np.concatenate(tris)
        if _patch_lies_on_mesh(vertices, faces, patch_tris):
            return None
        return cls(closed_v, closed_f, patch_tris,
                   np.asarray(centres), np.asarray(radii), np.asarray(areas),
                   np.asarray(slices, np.int64))

    @property
    def n_patches(self) -> int:
        return len(self.patch_centres)

    def _patch_exact(self, h: int, points: np.ndarray) -> np.ndarray:
        s, e = self.patch_slices[h]
        tri = self.patch_tris[s:e]
        flat = tri.reshape(-1, 3)
        f = np.arange(len(flat)).reshape(-1, 3)
        return exact_winding_numbers(flat, f, points)

    def patches_winding(self, points: np.ndarray, all_exact: bool = False) -> np.ndarray:
        """Winding number of the patches alone, (N,) float64."""
        n, h = len(points), self.n_patches
        w = np.zeros(n)
        if all_exact:
            for k in range(h):
                w += self._patch_exact(k, points)
            return w
        near_idx: list[list[np.ndarray]] = [[] for _ in range(h)]
        step = max(1, 2_000_000 // max(1, h))
        reach = self.patch_radii * (1.0 + self.NEAR)
        for s in range(0, n, step):
            d = points[s:s + step, None, :] - self.patch_centres[None]  # (n, H, 3)
            dist = np.linalg.norm(d, axis=2)
            near = dist < reach
            # dipole term of each far patch: A.(c - p) / (4 pi |c - p|^3)
            with np.errstate(divide="ignore", invalid="ignore"):
                far_term = -np.einsum("nhk,hk->nh", d, self.patch_vector_areas) / (
                    4.0 * np.pi * dist ** 3)
            w[s:s + step] = np.where(near, 0.0, far_term).sum(axis=1)
            rows, cols = np.nonzero(near)
            for k in np.unique(cols):
                near_idx[k].append(rows[cols == k] + s)
        for k in range(h):
            if near_idx[k]:
                idx = np.concatenate(near_idx[k])
                w[idx] += self._patch_exact(k, points[idx])
        return w

    def __call__(self, points: np.ndarray, n_rays: int = 3, threads=None) -> tuple[np.ndarray, int]:
        """Winding numbers (N,) float64 of the open mesh, and how many needed full exactness."""
        closed = ray_winding_numbers(self.scene, self.normals, points, n_rays, threads)
        w = closed - self.patches_winding(points)
        amb = np.flatnonzero(np.abs(w - WINDING_INSIDE_THRESHOLD) < self.MARGIN)
        if len(amb):
            w[amb] = closed[amb] - self.patches_winding(points[amb], all_exact=True)
        return w, int(len(amb))
