"""Mesh topology of MANO: the wrist opening, closing it, and per-face hand-part labels."""

from __future__ import annotations

import logging

import numpy as np

from ..errors import ConfigError, MeshError
from .constants import (
    NATIVE_JOINT_PART,
    NUM_FACES,
    REFERENCE_CAP_APEXES,
    WRIST_LOOP_LEN,
)

logger = logging.getLogger(__name__)


def _as_faces(faces) -> np.ndarray:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise MeshError(f"faces must be a non-empty (F, 3) array, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError(f"faces must be integers, got dtype {f.dtype}")
    if f.min() < 0:
        raise MeshError("faces contain negative vertex indices")
    return f.astype(np.int64)


def find_boundary_loops(faces) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges used by exactly one face).

    Parameters
    ----------
    faces : (F, 3) int array
        Triangles; a manifold, consistently oriented mesh is expected.

    Returns
    -------
    list of (n_i,) int64 arrays
        One array per loop, listing the loop's vertices in the direction the boundary
        half-edges run inside their faces (``loop[k] -> loop[k+1]`` is an edge of a face).
        Each loop starts at its smallest vertex id; loops are sorted by that id.

    Raises
    ------
    MeshError
        If an edge is used by more than two faces, or twice in the same direction
        (inconsistent orientation), or boundary edges do not form simple loops.
    """
    f = _as_faces(faces)
    he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    nv = int(f.max()) + 1
    key = he[:, 0] * nv + he[:, 1]
    if np.unique(key).size != key.size:
        raise MeshError("faces use a directed edge twice: non-manifold or inconsistently "
                        "oriented mesh")
    und = np.sort(he, axis=1)
    ukey, counts = np.unique(und[:, 0] * nv + und[:, 1], return_counts=True)
    if counts.max(initial=0) > 2:
        raise MeshError("an edge is shared by more than two faces (non-manifold mesh)")
    single = set(ukey[counts == 1].tolist())
    bmask = np.array([k in single for k in (und[:, 0] * nv + und[:, 1]).tolist()])
    bedges = he[bmask]
    nxt: dict[int, int] = {}
    for a, b in bedges.tolist():
        if a in nxt:
            raise MeshError(f"vertex {a} starts two boundary edges (boundary is not simple)")
        nxt[a] = b
    loops = []
    remaining = set(nxt)
    while remaining:
        start = min(remaining)
        loop = [start]
        remaining.discard(start)
        cur = nxt[start]
        while cur != start:
            if cur not in remaining:
                raise MeshError("boundary edges do not form closed simple loops")
            loop.append(cur)
            remaining.discard(cur)
            cur = nxt[cur]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def _fan(loop: np.ndarray, apex_pos: int) -> np.ndarray:
    loop = np.roll(loop, -apex_pos)
    n = len(loop)
    # boundary runs loop[k] -> loop[k+1] inside the mesh, so the cap runs backwards
    return np.array([(loop[0], loop[k + 1], loop[k]) for k in range(1, n - 1)], dtype=np.int64)


#: Wrist caps :func:`close_wrist` can make (see its ``cap`` parameter).
WRIST_CAPS = ("reference", "single_fan")


def _two_fan(loop: np.ndarray, first: int, second: int) -> np.ndarray:
    """The reference cap: ``first`` fans over the shorter loop arc between the two apexes,
    ``second`` over the longer one (forward arc from ``first`` on a tie).

    Both arcs are walked from ``first``, so the rows come in the reference's order (the fan
    of 122, from 38 to 215, then the fan of 215, from 118 back to 214 on the right model);
    each triangle is ``(apex, q, p)`` for the boundary half-edge ``p -> q`` it covers, i.e.
    oriented against the boundary like :func:`_fan`. A mirrored loop (the left model: same
    ids, opposite direction) gets the mirrored cap, each row reversed.
    """
    n = len(loop)
    i = int(np.flatnonzero(loop == first)[0])
    j = int(np.flatnonzero(loop == second)[0])
    forward = [int(loop[(i + k) % n]) for k in range((j - i) % n + 1)]
    backward = [int(loop[(i - k) % n]) for k in range((i - j) % n + 1)]
    short, long_ = (forward, backward) if len(forward) <= len(backward) else (backward, forward)
    nxt = {int(loop[k]): int(loop[(k + 1) % n]) for k in range(n)}

    def tri(apex, u, v):
        p, q = (u, v) if nxt[u] == v else (v, u)
        return apex, q, p

    rows = [tri(first, short[k], short[k + 1]) for k in range(1, len(short) - 1)]
    rows += [tri(second, long_[k], long_[k + 1]) for k in range(len(long_) - 2)]
    return np.array(rows, dtype=np.int64).reshape(-1, 3)


def close_wrist(faces, vertices=None, *, cap: str = "reference") -> np.ndarray:
    """Close MANO's wrist opening with ``n - 2`` triangles over its ``n``-vertex loop (no new
    vertex).

    Parameters
    ----------
    faces : (1538, 3) int array
        The model's faces (any consistent orientation; left models have the reverse
        winding of right ones and get a reversed cap automatically).
    vertices : (V, 3) float array, optional
        Only for the single fan (``cap="single_fan"``, or the reference cap's fallback): the
        fan apex is then the loop vertex whose fan has the best worst-triangle shape on these
        vertices (pass the template, not a posed mesh, so the faces stay the same for every
        sample). If omitted, the apex is the loop's smallest vertex id.
    cap : {"reference", "single_fan"}
        ``"reference"`` (default): the closed-hand topology of AlignSDF / gSDF / homan
        (``closed_fmano.npy``): two fans from the loop vertices 122 and 215
        (:data:`~sdfprep.mano.constants.REFERENCE_CAP_APEXES`), 122 over the shorter loop
        arc between them (on MANO 122, 38, 92, 234, 239, 279, 215), 215 over the rest. On
        the real right model its 14 rows are the reference's 14 triangles, in the same
        order, each possibly rotated cyclically (same triangle, same orientation). When the
        loop lacks either vertex, the single fan is used instead (logged).
        ``"single_fan"``: one fan from one apex (see ``vertices``), sdfprep's cap before
        issue 13; against the reference it moves the hand SDF near the wrist by
        0.17-0.31 mm (measured on the real model, issue 13).

    Returns
    -------
    (F + n - 2, 3) int64
        The input faces in their original order, then the cap triangles; for MANO
        (1552, 3). The result is closed and consistently oriented with the input.

    Raises
    ------
    MeshError
        If the faces do not have exactly one boundary loop.
    ConfigError
        If ``cap`` is not one of :data:`WRIST_CAPS`.
    """
    if cap not in WRIST_CAPS:
        raise ConfigError(f"wrist cap must be one of {', '.join(WRIST_CAPS)}, got {cap!r}")
    f = _as_faces(faces)
    loops = find_boundary_loops(f)
    if len(loops) != 1:
        raise MeshError(f"expected exactly one boundary loop (the wrist), found {len(loops)} "
                        f"(lengths {[len(boundary) for boundary in loops]})")
    loop = loops[0]
    mano_sized = f.shape[0] == NUM_FACES
    if mano_sized and len(loop) != WRIST_LOOP_LEN:
        logger.warning("MANO-sized mesh has a %d-vertex boundary loop (expected %d)",
                       len(loop), WRIST_LOOP_LEN)
    if cap == "reference":
        first, second = REFERENCE_CAP_APEXES
        if np.isin(REFERENCE_CAP_APEXES, loop).all():
            return np.concatenate([f, _two_fan(loop, first, second)])
        (logger.warning if mano_sized else logger.debug)(
            "wrist loop %s lacks vertex %d or %d of the reference cap: closing it with a "
            "single fan", loop.tolist(), first, second)
    apex = 0
    if vertices is not None:
        v = np.asarray(vertices, dtype=np.float64)
        best = -np.inf
        for k in range(len(loop)):
            tri = v[_fan(loop, k)]
            e = tri[:, [1, 2, 0]] - tri
            area2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
            quality = area2 / np.maximum((e ** 2).sum(axis=(1, 2)), 1e-300)
            if quality.min() > best + 1e-12:
                best, apex = quality.min(), k
    return np.concatenate([f, _fan(loop, apex)])


def hand_part_labels(model) -> np.ndarray:
    """Per-face hand-part labels of the closed MANO mesh, derived from skinning weights.

    Each face takes the native joint with the largest sum of skinning weights over its
    three vertices; the wrist joint means palm, every finger joint maps to its finger and
    segment through MANO's native joint order. The wrist cap faces are palm.

    Parameters
    ----------
    model : ManoModel

    Returns
    -------
    (1552, 2) int8
        Column 0, coarse: 0 palm, 1 thumb, 2 index, 3 middle, 4 ring, 5 little.
        Column 1, fine: 0 palm, else ``3 * finger + segment + 1`` with finger 0..4 =
        thumb, index, middle, ring, little and segment 0 = distal (fingertip), 1 = middle,
        2 = proximal (1..15). Rows follow :func:`close_wrist` (first 1538 = model faces).
    """
    faces = close_wrist(model.faces)
    nf = model.faces.shape[0]
    score = model.weights[model.faces].sum(axis=1)  # (F, 16)
    dom = np.argmax(score, axis=1)
    coarse = np.zeros(faces.shape[0], dtype=np.int8)
    fine = np.zeros(faces.shape[0], dtype=np.int8)
    for j, (finger, segment) in NATIVE_JOINT_PART.items():
        m = np.zeros(faces.shape[0], dtype=bool)
        m[:nf] = dom == j
        coarse[m] = finger + 1
        fine[m] = 3 * finger + segment + 1
    return np.stack([coarse, fine], axis=1)


__all__ = ["WRIST_CAPS", "find_boundary_loops", "close_wrist", "hand_part_labels"]
