"""Mesh validation and topology: what kind of surface a triangle mesh is.

The signing method is chosen from the topology computed here (see :mod:`sdfprep.geometry.signed`),
so this module answers exactly one question per mesh: is it a closed, consistently oriented
surface (every edge shared by exactly two triangles that traverse it in opposite directions)?
Only then is its winding number an integer that a ray's signed crossing count computes exactly.

Topology is computed on a copy whose equal vertex positions are merged (-0.0 and 0.0 are one
position): real object models
(YCB ``textured_simple.obj`` loaded without processing, ShapeNet OBJs) duplicate vertices along
texture seams, which makes a geometrically closed surface look open.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from ..tolerances import DEGENERATE_AREA_REL

log = logging.getLogger(__name__)


def as_mesh_arrays(vertices, faces, name: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Check a triangle mesh and return it as contiguous float64 vertices and int64 faces.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Vertex positions (any frame, any unit; sdfprep uses metres).
    faces : (F, 3) array_like of int
        Triangle vertex indices, 0-based. Any integer dtype (uint32 MANO faces, int16
        ObMan faces are widened here, never narrowed).
    name : str
        Used in error messages ("hand", "object 02876657/1a7ba1f4...").

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Raises
    ------
    MeshError
        Empty mesh, wrong shapes, NaN/inf vertices, face indices out of range, or a mesh
        whose triangles all have zero area.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f_in = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{name}: vertices must have shape (V, 3), got {v.shape}")
    if f_in.ndim != 2 or f_in.shape[1] != 3:
        raise MeshError(f"{name}: faces must have shape (F, 3), got {f_in.shape}")
    if len(v) == 0 or len(f_in) == 0:
        raise MeshError(f"{name}: empty mesh ({len(v)} vertices, {len(f_in)} faces)")
    if not np.issubdtype(f_in.dtype, np.integer):
        raise MeshError(f"{name}: faces must be integers, got dtype {f_in.dtype}")
    f = np.ascontiguousarray(f_in, dtype=np.int64)
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v).all(axis=1)).sum())
        raise MeshError(f"{name}: {bad} vertices are NaN or infinite")
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= len(v):
        raise MeshError(
            f"{name}: face indices span [{lo}, {hi}] but there are {len(v)} vertices"
        )
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if diag == 0.0 or not _any_area_above(v, f, DEGENERATE_AREA_REL * diag * diag):
        raise MeshError(f"{name}: degenerate mesh (all {len(f)} triangles have zero area)")
    return v, f


#: Triangles whose areas the degenerate-mesh test computes at once: its temporaries (~150
#: bytes a triangle) stay ~0.3 MB whatever the mesh, rather than several times the faces.
_AREA_BLOCK = 2048


def _any_area_above(v: np.ndarray, f: np.ndarray, threshold: float) -> bool:
    """Whether any triangle's area exceeds ``threshold``, a block of :data:`_AREA_BLOCK`
    triangles at a time (stopping at the first block that has one)."""
    for start in range(0, len(f), _AREA_BLOCK):
        if (triangle_areas(v, f[start:start + _AREA_BLOCK]) > threshold).any():
            return True
    return False


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas of the triangles, (F,) float64, in the square of the vertices' unit."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) float64 cross products (b - a) x (c - a): twice the area times the unit normal.

    The direction follows the right-hand rule on the face's vertex order, so for an outward
    oriented closed mesh it points outside.
    """
    a = vertices[faces[:, 0]]
    return np.cross(vertices[faces[:, 1]] - a, vertices[faces[:, 2]] - a)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume (divergence theorem); positive for an outward-oriented closed mesh.

    Computed relative to the bounding-box centre to limit round-off. Meaningful only for
    closed meshes; for open ones it is the volume of the cone over the surface.
    """
    c = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    v = vertices - c
    a, b, d = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


@dataclass(frozen=True)
class MeshTopology:
    """Topological summary of a triangle mesh (after merging exactly equal vertex positions).

    Attributes
    ----------
    n_vertices, n_faces : int
        Of the merged mesh (degenerate faces with a repeated vertex dropped).
    boundary_edges : int
        Undirected edges used by exactly one face.
    nonmanifold_edges : int
        Undirected edges used by three or more faces.
    misoriented_edges : int
        Interior edges whose two faces traverse them in the same direction.
    components : int
        Edge-connected components.
    volume : float
        Signed volume (see :func:`signed_volume`), in the vertices' unit cubed.
    coplanar_part_faces : int
        Faces lying in the same plane as a face of ANOTHER component (checked only when
        there are several components). A ray crossing two coincident faces at the same
        distance reports only one hit, so such meshes are not signed by ray crossings.
    """

    n_vertices: int
    n_faces: int
    boundary_edges: int
    nonmanifold_edges: int
    misoriented_edges: int
    components: int
    volume: float
    coplanar_part_faces: int = 0

    @property
    def is_closed(self) -> bool:
        """Every edge has exactly two faces, traversed in opposite directions."""
        return (
            self.boundary_edges == 0
            and self.nonmanifold_edges == 0
            and self.misoriented_edges == 0
        )

    @property
    def is_outward(self) -> bool:
        """Closed with positive volume: normals point out of the solid."""
        return self.is_closed and self.volume > 0


def weld_exact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with exactly equal positions (-0.0 == 0.0); drop faces that become degenerate.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64, F' <= F (faces with a repeated index removed)
    """
    uniq, inverse = np.unique(vertices, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, f[keep]


def mesh_topology(vertices: np.ndarray, faces: np.ndarray, welded: bool = False) -> MeshTopology:
    """Compute the :class:`MeshTopology` of a mesh (vertices (V,3) float, faces (F,3) int).

    ``welded=True`` says the mesh has no two vertices at the same position and no face with a
    repeated vertex (e.g. :attr:`SingleSided.sign_faces`), which skips the merge.
    """
    if welded:
        v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    else:
        v, f = weld_exact(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    n = len(v)
    if len(f) == 0:  # every face collapsed in the weld (np.add.reduceat needs an edge)
        return MeshTopology(n_vertices=n, n_faces=0, boundary_edges=0, nonmanifold_edges=0,
                            misoriented_edges=0, components=0, volume=0.0)
    # Directed half-edges a->b of every face, as one int64 key each.
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    undirected = lo * n + hi
    forward = (a < b).astype(np.int64)  # direction of the half-edge along its undirected edge
    order = np.argsort(undirected, kind="stable")
    und_sorted = undirected[order]
    starts = np.flatnonzero(np.r_[True, und_sorted[1:] != und_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(und_sorted)])
    fwd_count = np.add.reduceat(forward[order], starts)
    boundary = int((counts == 1).sum())
    nonmanifold = int((counts > 2).sum())
    two = counts == 2
    misoriented = int((two & (fwd_count != 1)).sum())
    components, labels = _components(n, f)
    coplanar = _coplanar_part_faces(v, f, labels) if components > 1 else 0
    return MeshTopology(
        n_vertices=n,
        n_faces=len(f),
        boundary_edges=boundary,
        nonmanifold_edges=nonmanifold,
        misoriented_edges=misoriented,
        components=components,
        volume=signed_volume(v, f),
        coplanar_part_faces=coplanar,
    )


def _components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Number of edge-connected components and each face's component label (F,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return 0, np.zeros(0, np.int64)
    rows = faces[:, [0, 1, 2]].reshape(-1)
    cols = faces[:, [1, 2, 0]].reshape(-1)
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices,) * 2)
    _, labels = connected_components(graph, directed=False)
    face_labels = labels[faces[:, 0]]
    return int(len(np.unique(face_labels))), face_labels


def _coplanar_part_faces(v: np.ndarray, f: np.ndarray, face_component: np.ndarray) -> int:
    """Count faces sharing their plane with a face of another component.

    Planes (unit normal up to sign, offset) are quantised on two grids offset by half a bin,
    so two equal planes never fall on opposite sides of a bin boundary on both grids.
    """
    cross = face_cross(v, f)
    norm = np.linalg.norm(cross, axis=1)
    ok = norm > 0
    if not ok.any():  # only zero-area faces: no plane to share
        return 0
    n = cross[ok] / norm[ok, None]
    # canonical sign: first non-zero coordinate positive
    first = np.argmax(np.abs(n) > 1e-12, axis=1)
    n *= np.sign(n[np.arange(len(n)), first])[:, None]
    size = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    d = np.einsum("ij,ij->i", n, v[f[ok, 0]]) / size
    comp = face_component[ok]
    flagged = np.zeros(len(n), bool)
    for shift in (0.0, 0.5):
        key = np.ascontiguousarray(np.floor(np.c_[n * 1e6, d * 1e6] + shift).astype(np.int64))
        # rows as opaque 32-byte items: a 1-D unique, much faster than unique(axis=0)
        _, group = np.unique(key.view(np.dtype((np.void, 32))).reshape(-1), return_inverse=True)
        group = group.reshape(-1)
        # a group is mixed when its faces do not all belong to one component
        cmin = np.full(group.max() + 1, np.iinfo(np.int64).max)
        cmax = np.full(group.max() + 1, -1)
        np.minimum.at(cmin, group, comp)
        np.maximum.at(cmax, group, comp)
        flagged |= (cmin != cmax)[group]
    return int(flagged.sum())


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Content hash (sha256 hex) of a mesh's float64 vertices and int64 faces.

    Used to cache per-model work (the double-sided test) across the thousands of samples
    that share one object model.
    """
    h = hashlib.sha256()
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    h.update(np.asarray(v.shape, np.int64).tobytes())
    h.update(v.tobytes())
    h.update(np.asarray(f.shape, np.int64).tobytes())
    h.update(f.tobytes())
    return h.hexdigest()


def rotation_and_scale(T) -> tuple[np.ndarray, float]:
    """The pose of a 4x4 similarity without its scale: the closest proper rotation (polar
    decomposition of ``T[:3, :3]``, as gSDF's ``scipy.linalg.polar``; a reflection's last
    singular direction flipped) and the isotropic scale ``|det A|^(1/3)``, float64."""
    A = np.asarray(T, np.float64)[:3, :3]
    u, _, vt = np.linalg.svd(A)
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return R, float(np.cbrt(abs(np.linalg.det(A))))
