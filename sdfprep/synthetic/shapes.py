"""Mesh primitives and mesh helpers shared by the synthetic generators (tests, demo, benchmarks).

* primitives (vertices (V, 3) float64 and outward polygons): :func:`revolve`,
  :func:`cylinder`, :func:`sphere`, :func:`torus`, :func:`box`, :func:`grid_box`;
* polygons: :func:`triangulate` (split as an OBJ reader does), :func:`reversed_polygon`,
  :func:`signed_volume`, :func:`orient_outward`;
* messing up and cleaning up meshes like ShapeNet's: :func:`doubled` (every triangle
  stored twice, the twin with the opposite winding), :func:`merge_positions`.
"""

from __future__ import annotations

import numpy as np

# ============================================================================ mesh primitives
# Polygons are tuples of vertex indices (triangles or quads); a closed primitive's polygons are
# oriented with outward normals (right-hand rule). Units are whatever the caller uses.

def revolve(profile, n_seg: int) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Surface of revolution about +y.

    Parameters
    ----------
    profile : sequence of (r, y) pairs
        Bottom -> top; ``r == 0`` is a pole (one vertex). A profile starting and ending at a
        pole gives a closed surface.
    n_seg : int
        Segments around the axis.

    Returns
    -------
    vertices : (V, 3) float64
    polygons : list of tuples
        Quads between rings, triangles at the poles; outward for a profile running
        bottom -> top on the +r side.
    """
    ang = 2 * np.pi * np.arange(n_seg) / n_seg
    verts, rings = [], []
    for r, y in profile:
        if r == 0.0:
            rings.append([len(verts)])
            verts.append((0.0, y, 0.0))
        else:
            start = len(verts)
            verts.extend((r * np.cos(a), y, -r * np.sin(a)) for a in ang)
            rings.append(list(range(start, start + n_seg)))
    polys = []
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        for j in range(n_seg):
            j1 = (j + 1) % n_seg
            if len(a) == 1:
                polys.append((a[0], b[j], b[j1]))
            elif len(b) == 1:
                polys.append((a[j], b[0], a[j1]))
            else:
                polys.append((a[j], b[j], b[j1], a[j1]))
    return np.array(verts, dtype=np.float64), polys


def cylinder(radius: float, height: float, n_seg: int, bands: int = 1):
    """Closed cylinder about +y centred at the origin, ``bands`` quad rows on its side.

    Returns vertices (V, 3) float64 and outward polygons (see :func:`revolve`).
    """
    ys = np.linspace(-height / 2, height / 2, bands + 1)
    prof = [(0.0, ys[0])] + [(radius, float(y)) for y in ys] + [(0.0, ys[-1])]
    return revolve(prof, n_seg)


def sphere(radius: float, n_seg: int, n_rings: int):
    """Closed UV sphere at the origin (``n_rings`` bands pole to pole); see :func:`revolve`."""
    th = np.linspace(0.0, np.pi, n_rings + 1)
    prof = [(0.0, -radius)] + [(radius * float(np.sin(t)), -radius * float(np.cos(t)))
                               for t in th[1:-1]] + [(0.0, radius)]
    return revolve(prof, n_seg)


def torus(major: float, minor: float, n_u: int, n_v: int, centre=(0.0, 0.0, 0.0)):
    """Closed torus in the x-y plane (axis z) about ``centre``: vertices (V, 3), quads."""
    u = 2 * np.pi * np.arange(n_u) / n_u
    v = 2 * np.pi * np.arange(n_v) / n_v
    uu, vv = np.meshgrid(u, v, indexing="ij")
    x = (major + minor * np.cos(vv)) * np.cos(uu)
    y = (major + minor * np.cos(vv)) * np.sin(uu)
    z = minor * np.sin(vv)
    verts = np.stack([x, y, z], axis=-1).reshape(-1, 3) + np.asarray(centre)
    idx = np.arange(n_u * n_v).reshape(n_u, n_v)
    polys = []
    for i in range(n_u):
        for j in range(n_v):
            i1, j1 = (i + 1) % n_u, (j + 1) % n_v
            polys.append((idx[i, j], idx[i1, j], idx[i1, j1], idx[i, j1]))
    return verts, polys


def box(extents) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Closed axis-aligned box centred at the origin: 8 vertices, 6 outward quads."""
    hx, hy, hz = np.asarray(extents, dtype=np.float64) / 2.0
    verts = np.array([[sx * hx, sy * hy, sz * hz]
                      for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    # corner index = 4*(sx>0) + 2*(sy>0) + (sz>0)
    polys = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return verts, polys


def grid_box(extents, divisions) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Closed axis-aligned box centred at the origin, each face a grid of quads.

    Parameters
    ----------
    extents : (3,) float
        Edge lengths along x, y, z.
    divisions : (3,) int
        Quads along x, y, z (a face normal to x has ``divisions[1] * divisions[2]`` quads).

    Returns
    -------
    vertices : (V, 3) float64
        The lattice points on the surface, shared between faces (a closed manifold).
    polygons : list of 4-tuples, outward
    """
    n = [int(d) for d in divisions]
    ext = np.asarray(extents, dtype=np.float64)
    index: dict[tuple[int, int, int], int] = {}
    verts = []

    def vid(ijk):
        if ijk not in index:
            index[ijk] = len(verts)
            verts.append([ext[a] * (ijk[a] / n[a] - 0.5) for a in range(3)])
        return index[ijk]

    polys = []
    for axis in range(3):
        u, w = [a for a in range(3) if a != axis]
        for side in (0, n[axis]):
            for i in range(n[u]):
                for j in range(n[w]):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        ijk = [0, 0, 0]
                        ijk[axis], ijk[u], ijk[w] = side, i + di, j + dj
                        quad.append(vid(tuple(ijk)))
                    # (u, w, axis) is right-handed up to the order of u < w; keep the quad
                    # whose normal points away from the centre along `axis`
                    sign = 1 if side else -1
                    if (axis == 1) == (sign > 0):
                        quad.reverse()
                    polys.append(tuple(quad))
    return np.array(verts, dtype=np.float64), polys


def triangulate(polys) -> np.ndarray:
    """(T, 3) int64 triangles of polygons, split as an OBJ reader does: a quad (a, b, c, d)
    as (a, b, c), (c, d, a); larger polygons as a fan (0, k, k + 1)."""
    tris = []
    for p in polys:
        if len(p) == 4:
            tris += [(p[0], p[1], p[2]), (p[2], p[3], p[0])]
        else:
            tris += [(p[0], p[k], p[k + 1]) for k in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def reversed_polygon(poly) -> tuple[int, ...]:
    """The polygon with the opposite winding, keeping its first vertex: (a, d, c, b) for
    (a, b, c, d). Triangulated like :func:`triangulate`, its triangles are exactly the
    reversed triangles of ``poly`` (an exact twin per triangle)."""
    return (poly[0],) + tuple(poly[:0:-1])


def signed_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume enclosed by triangles (V, 3)/(T, 3); positive for outward closed."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def orient_outward(vertices: np.ndarray, polys) -> list[tuple[int, ...]]:
    """The polygons of a closed part, all reversed if they enclose a negative volume."""
    if signed_volume(vertices, triangulate(polys)) < 0:
        return [reversed_polygon(p) for p in polys]
    return list(polys)


def merge_positions(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Merge bit-identical vertex positions (no tolerance), keeping first-occurrence order.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
    faces : (F, 3) array_like of int

    Returns
    -------
    vertices : (V', 3) float64
        The distinct positions in the order they first occur in ``vertices`` (unreferenced
        ones included); the identity when no position repeats.
    faces : (F, 3) int64
        ``faces`` re-indexed; every face is kept (twins and degenerate ones too).
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    uniq, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return uniq[order], rank[inverse.reshape(-1)][f]


def doubled(vertices, faces, order: str = "first", seed: int = 0,
            duplicate_vertices: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Store every triangle twice, the second copy with the opposite winding, like most
    ShapeNetCore.v2 files ("two-sided faces").

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Any unit; returned unchanged (as float64) unless ``duplicate_vertices``.
    faces : (F, 3) array_like of int
        The single-sided (e.g. outward) triangles.
    order : {"first", "last", "mixed"}
        Rows ``2i`` and ``2i + 1`` of the result are triangle ``i`` and its twin
        ``(a, c, b)``: "first" puts the given triangle first, "last" its twin first, "mixed"
        picks the order per triangle at random (``seed``).
    seed : int
        Seeds "mixed".
    duplicate_vertices : bool
        Make the twins reference a second copy of the vertices (rows ``V .. 2V - 1``, same
        coordinates), as files that duplicate positions per ``v/vt/vn`` token do.

    Returns
    -------
    vertices : (V, 3) or (2V, 3) float64
    faces : (2F, 3) int64
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if order not in ("first", "last", "mixed"):
        raise ValueError(f"order must be first|last|mixed, got {order!r}")
    twin = f[:, [0, 2, 1]] + (len(v) if duplicate_vertices else 0)
    if order == "first":
        given_first = np.ones(len(f), bool)
    elif order == "last":
        given_first = np.zeros(len(f), bool)
    else:
        given_first = np.random.default_rng(seed).random(len(f)) < 0.5
    out = np.empty((2 * len(f), 3), np.int64)
    out[0::2] = np.where(given_first[:, None], f, twin)
    out[1::2] = np.where(given_first[:, None], twin, f)
    return (np.concatenate([v, v]) if duplicate_vertices else v.copy()), out
