"""Twin faces and the single-sided mesh a signed distance is signed with.

Most ShapeNetCore.v2 models store every triangle twice, the second copy with the opposite
winding ("two-sided" faces), often through duplicate ``v`` lines holding the same position.
The generalised winding number of such a soup is 0 everywhere (each copy cancels the
other), so a winding-number sign would put every point outside: an object with no inside.
The reference pipeline does not see the problem because it renders the mesh and takes signs
from the *visible* surface, whose normals it turns towards the camera.

:func:`single_sided` reduces a mesh to one triangle per position triple and orients it:

1. **Weld** vertices with bit-identical positions (``-0.0`` and ``0.0`` are one position).
2. **Twin sets**: triangles with the same three welded vertices, in any order, any number of
   copies, same or opposite winding, copies anywhere in the face list. Each set becomes one
   triangle. A set holding both windings is *free* (its orientation is not given by the
   file); a set of one winding keeps it (*fixed*; a plain single triangle is a set of one).
3. **Patches**: triangles joined across manifold edges (edges of exactly two triangles) are
   oriented consistently with each other (connected components of the orientation double
   cover), so a patch has one orientation to decide, up to a global flip.
4. **What an outside viewer sees** decides each patch's flip: orthographic rays from
   ``TWIN_VIEWS`` directions (the double-sided test's camera set-up at a lower resolution)
   vote, per first hit, for the side of the triangle they meet (pixel counts, so votes are
   area weighted). A patch turns its majority-seen side outwards. A patch whose votes
   give no majority (none reaches it, or they tie) keeps the winding of its fixed
   triangles; if it has none, a closed patch is turned to positive volume, and an open
   patch of free triangles (an internal doubled wall; also a doubled sheet whose sides are
   seen equally, or a doubled Moebius strip, which has no outward side, whose votes cancel)
   is left out of the sign mesh: both copies together added nothing to the soup's winding
   number. A mesh can therefore lose every sign face (``MeshSDF`` then raises MeshError).
   Fixed triangles follow their patch's decision too, so a flipped face inside a patch is
   corrected; a clean, consistently oriented mesh without twins is returned as it is.

A triangle seen from both sides (a doubled thin sheet) is counted in
:attr:`TwinReport.sheet_faces`; the double-sided test on the mesh as stored is what rejects
such models, exactly as the reference test counts them (see
:mod:`sdfprep.geometry.double_sided`). Distances are unaffected by all of this: the
distance mesh keeps one copy of every twin set (the same point set as the soup), and
triangle indices are reported in the caller's face numbering.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..tolerances import (
    DOUBLE_SIDED_GRAZING_COS,
    TWIN_VIEW_RESOLUTION,
    TWIN_VIEWS,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TwinReport:
    """What :func:`single_sided` found and did.

    Attributes
    ----------
    twin_sets : int
        Sets of two or more coincident triangles (same three welded vertices).
    opposite_sets : int
        Twin sets holding both windings (the ShapeNet "two-sided" faces).
    duplicate_faces : int
        Triangles beyond one per set, i.e. removed from the single-sided mesh.
    reoriented_faces : int
        Triangles of the single-sided mesh whose winding differs from the stored winding of
        the set's first copy (free sets turned outwards, flipped faces corrected).
    dropped_faces : int
        Triangles of free sets left out of the sign mesh (an open patch whose visibility
        votes give no majority, none reaching it or a tie, and that nothing else orients).
    sheet_faces : int
        Triangles the visibility rays saw from both sides.
    patches : int
        Orientation patches that had to be decided (0 when nothing needed orienting).
    welded_vertices : int
        Vertices after merging bit-identical positions.
    """

    twin_sets: int = 0
    opposite_sets: int = 0
    duplicate_faces: int = 0
    reoriented_faces: int = 0
    dropped_faces: int = 0
    sheet_faces: int = 0
    patches: int = 0
    welded_vertices: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class SingleSided:
    """A mesh reduced for signing (see :func:`single_sided`).

    Attributes
    ----------
    vertices : (V', 3) float64
        Welded vertices (first occurrence of each position), the input's unit and frame.
    sign_faces : (S, 3) int64
        The single-sided, oriented triangles into ``vertices`` used for winding numbers.
    distance_faces : (D, 3) int64
        One triangle per twin set plus degenerate (repeated-vertex) triangles into
        ``vertices``: the same point set as the input soup, for distances.
    distance_index : (D,) int64
        For each distance triangle, the index of the input triangle it stands for.
    report : TwinReport
    """

    vertices: np.ndarray
    sign_faces: np.ndarray
    distance_faces: np.ndarray
    distance_index: np.ndarray
    report: TwinReport


def weld_positions(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with bit-identical positions.

    Parameters
    ----------
    vertices : (V, 3) float64

    Returns
    -------
    welded : (V', 3) float64
        The first occurrence of each distinct position, in order of first occurrence.
    inverse : (V,) int64
        ``welded[inverse] == vertices`` (``-0.0`` is merged with ``0.0``).
    """
    v = np.ascontiguousarray(np.asarray(vertices, np.float64) + 0.0)  # -0.0 + 0.0 == +0.0
    rows = v.view(np.dtype((np.void, v.dtype.itemsize * 3))).reshape(-1)
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    # renumber by first occurrence so the welded order follows the input's
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return v[first[order]], rank[inverse.reshape(-1)].astype(np.int64)


def _even_permutation(f: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(F,) bool: whether each face's vertex order is an even permutation (a rotation) of its
    sorted order ``s``, i.e. the same winding as (s0, s1, s2)."""
    rows = np.arange(len(f))
    pos = np.argmin(f, axis=1)
    return f[rows, (pos + 1) % 3] == s[:, 1]


#: Below this many (welded) vertices a sorted position triple is one int64 key
#: ``(a n + b) n + c`` (n**3 fits in int64), which np.unique sorts ~5x faster than rows;
#: above it the rows themselves are compared (the same sets).
_SCALAR_KEY_MAX_VERTICES = 2_000_000


def single_sided(vertices: np.ndarray, faces: np.ndarray, *, views: int = TWIN_VIEWS,
                 resolution: int = TWIN_VIEW_RESOLUTION) -> SingleSided:
    """Reduce a triangle soup to one oriented triangle per position triple (module doc).

    Parameters
    ----------
    vertices : (V, 3) float64
        Any frame and unit (the visibility rays work in a normalised copy).
    faces : (F, 3) int64
        Valid indices (see :func:`sdfprep.geometry.mesh.as_mesh_arrays`).
    views, resolution : int
        Visibility rays: directions on a Fibonacci sphere and the square grid per view.

    Returns
    -------
    SingleSided
    """
    welded, inverse = weld_positions(vertices)
    fw = inverse[np.asarray(faces, np.int64)]
    n_v = len(welded)
    degenerate = (fw[:, 0] == fw[:, 1]) | (fw[:, 1] == fw[:, 2]) | (fw[:, 0] == fw[:, 2])
    good = np.flatnonzero(~degenerate)
    s = np.sort(fw[good], axis=1)
    if n_v < _SCALAR_KEY_MAX_VERTICES:
        key = (s[:, 0] * n_v + s[:, 1]) * n_v + s[:, 2]
        _, first, group, counts = np.unique(key, return_index=True, return_inverse=True,
                                            return_counts=True)
    else:
        _, first, group, counts = np.unique(s, axis=0, return_index=True, return_inverse=True,
                                            return_counts=True)
    group = group.reshape(-1)
    even = _even_permutation(fw[good], s)
    n_even = np.bincount(group, weights=even, minlength=len(first)).astype(np.int64)
    free = (n_even > 0) & (n_even < counts)  # both windings present
    rep = good[first]  # input index of each set's first copy (np.unique: first occurrence)
    rep_faces = fw[rep]

    distance_index = np.concatenate([rep, np.flatnonzero(degenerate)])
    distance_faces = fw[distance_index]
    n_sets = len(first)
    base = dict(twin_sets=int((counts > 1).sum()), opposite_sets=int(free.sum()),
                duplicate_faces=int(len(good) - n_sets), welded_vertices=n_v)

    adjacency = _manifold_pairs(rep_faces, n_v)
    if not free.any() and not (adjacency[2]).any():
        # nothing to orient: no two-sided sets, and every manifold edge already consistent
        return SingleSided(welded, rep_faces, distance_faces, distance_index,
                           TwinReport(**base))

    orientation, info = _orient_patches(welded, rep_faces, free, adjacency, views, resolution)
    keep = orientation != 0
    sign_faces = rep_faces[keep].copy()
    flip = orientation[keep] < 0
    sign_faces[flip] = sign_faces[flip][:, ::-1]
    report = TwinReport(**base, reoriented_faces=int(flip.sum()),
                        dropped_faces=int((~keep).sum()), **info)
    log.debug("single-sided mesh: %s", report)
    return SingleSided(welded, sign_faces, distance_faces, distance_index, report)


def _manifold_pairs(faces: np.ndarray, n_v: int):
    """Pairs of triangles sharing an edge that exactly two triangles use.

    Returns
    -------
    first, second : (P,) int64
        The two triangles of each manifold edge.
    same_direction : (P,) bool
        Both traverse the edge the same way (their windings disagree).
    open_face : (F,) bool
        Triangles with at least one edge that is not manifold (boundary or 3+ triangles).
    """
    n_f = len(faces)
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    fid = np.repeat(np.arange(n_f), 3)
    und = np.minimum(a, b) * n_v + np.maximum(a, b)
    order = np.argsort(und, kind="stable")
    us = und[order]
    starts = np.flatnonzero(np.r_[True, us[1:] != us[:-1]])
    counts = np.diff(np.r_[starts, len(us)])
    two = starts[counts == 2]
    h1, h2 = order[two], order[two + 1]
    open_face = np.zeros(n_f, bool)
    bad = np.repeat(counts != 2, counts)
    open_face[fid[order[bad]]] = True
    return fid[h1], fid[h2], a[h1] == a[h2], open_face


def _orient_patches(v, faces, free, adjacency, views, resolution):
    """Orientation per triangle (+1 as stored, -1 flipped, 0 left out) and report fields."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f1, f2, same, open_face = adjacency
    n_f = len(faces)
    # Orientation double cover: node f is "f as stored", node f + n_f is "f flipped". A
    # consistent pair joins (f1, f2) and (f1', f2'); an inconsistent one (f1, f2') and (f1', f2).
    r = np.concatenate([f1, f1 + n_f])
    c = np.concatenate([np.where(same, f2 + n_f, f2), np.where(same, f2, f2 + n_f)])
    ones = np.ones(len(r), np.int8)
    _, cover = connected_components(coo_matrix((ones, (r, c)), shape=(2 * n_f,) * 2),
                                    directed=False)
    n_p, patch = connected_components(coo_matrix((ones[:len(f1)], (f1, f2)), shape=(n_f,) * 2),
                                      directed=False)
    ref = np.full(n_p, n_f)
    np.minimum.at(ref, patch, np.arange(n_f))
    # +1: the face as stored belongs to the same sheet of the cover as its patch's first face
    rel = np.where(cover[:n_f] == cover[ref[patch]], 1, -1)

    front, back = _visibility(v, faces, views, resolution)
    seen = (front - back) * rel
    patch_vote = np.bincount(patch, weights=seen, minlength=n_p)
    fixed_vote = np.bincount(patch, weights=np.where(free, 0, rel), minlength=n_p)
    # signed volume of each patch as oriented by `rel` (meaningful for closed patches)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    a, b, d = (v[faces[:, k]] - centre for k in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, d)) * rel
    patch_volume = np.bincount(patch, weights=vol, minlength=n_p)
    patch_open = np.bincount(patch, weights=open_face, minlength=n_p) > 0

    decision = np.sign(patch_vote)
    undecided = decision == 0
    decision[undecided] = np.sign(fixed_vote[undecided])
    closed_left = (decision == 0) & ~patch_open
    decision[closed_left] = np.where(patch_volume[closed_left] < 0, -1, 1)
    orientation = (decision[patch] * rel).astype(np.int64)
    # A patch still undecided is open, unseen or seen equally from both sides: its fixed
    # faces keep their winding, its free faces (both copies cancelled in the soup) are
    # left out.
    still = decision[patch] == 0
    orientation[still & ~free] = 1
    orientation[still & free] = 0
    info = {"sheet_faces": int(((front > 0) & (back > 0)).sum()), "patches": int(n_p)}
    return orientation, info


def _visibility(v, faces, views, resolution):
    """(front, back): per triangle, first-hit pixel counts from each of its sides.

    Orthographic rays as in the double-sided test (mesh normalised on its own, cameras at
    distance 1.1 on a Fibonacci sphere), robust Embree traversal (open3d's when embreex is
    not importable); grazing hits are ignored.
    "Front" is the side the stored winding's normal points to.
    """
    from .double_sided import _make_caster, fibonacci_sphere, normalised_mesh, view_ray_origins

    vn, _, unit = normalised_mesh(v, faces)
    caster = _make_caster("auto", vn, faces, robust=True)  # Embree, else open3d
    n_f = len(faces)
    front = np.zeros(n_f, np.int64)
    back = np.zeros(n_f, np.int64)
    pix = (np.arange(resolution, dtype=np.float64) + 0.5) / resolution * 2.0 - 1.0
    for view in fibonacci_sphere(views):
        direction = -view
        origins = view_ray_origins(vn, view, pix)
        if origins is None:
            continue
        hits = np.asarray(caster.first_hits(origins, direction.astype(np.float32)[None, :],
                                            with_uv=False), np.int64)
        hits = hits[hits >= 0]
        cos = unit[hits] @ direction
        counted = np.abs(cos) >= DOUBLE_SIDED_GRAZING_COS
        facing = counted & (cos < 0)
        front += np.bincount(hits[facing], minlength=n_f)
        back += np.bincount(hits[counted & ~facing], minlength=n_f)
    return front, back
