"""A synthetic, licence-free stand-in for the MANO hand model files.

The real ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` cannot be shipped or used in CI, so this
module builds a hand-LIKE model with exactly MANO's structure: 778 vertices, 1538 faces
with a single 16-vertex wrist opening (the open mesh is a topological disc, Euler
characteristic 1; closed with 14 triangles it is a sphere), 16 joints in MANO's native
order and kinematic tree, smooth skinning weights, a sparse joint regressor, small pose
blend shapes, 20 stored shape components of which the first 10 are used, a 45 x 45 PCA
articulation basis and a non-zero mean articulation. Fingertips sit at the vertex ids that
manopth uses (745 thumb, 317 index, 444 (left: 445) middle, 556 ring, 673 little), and the
wrist opening has the real right model's vertex ids in its order
(:data:`~sdfprep.mano.constants.REFERENCE_WRIST_LOOP`, so the reference wrist cap of
:func:`~sdfprep.mano.close_wrist` applies to it; where on the wrist each id lies is not
copied).

Frame and units copy the real right model: metres, fingers point along -x from a wrist at
x ~ +0.095, the index finger is on the +z side, the back of the hand faces +y, the thumb
leaves the palm on the +z, palmar (-y) side. The left model is the mirror image
``x -> -x`` made exactly as the real pair is related (see :func:`make_synthetic_mano`).

:func:`write_synthetic_mano` pickles it the way the real files are pickled (protocol 2,
Python-2 byte strings, ``shapedirs`` as a ``chumpy.reordering.Select`` over a
``chumpy.ch.Ch``, ``J_regressor`` as ``scipy.sparse.csc.csc_matrix``, arrays through
``numpy.core.multiarray._reconstruct``), without chumpy being installed.

Everything is deterministic (fixed seeds, no dependence on the platform's RNG).
"""

from __future__ import annotations

import functools
import io
import logging
import pickle
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .._files import atomic_write
from ..mano.constants import (
    KINTREE_ROOT,
    NUM_FACES,
    NUM_JOINTS,
    NUM_VERTS,
    PARENTS,
    REFERENCE_WRIST_LOOP,
    TIP_VERTEX_IDS,
    WRIST_LOOP_LEN,
)

logger = logging.getLogger(__name__)

_SEED = 20240607
#: Number of stored shape components; the loader must select the first 10.
SYNTHETIC_STORED_SHAPE_COMPS = 20

# ----------------------------------------------------------------------------- layout
# (right hand, metres) chains MCP, PIP, DIP, TIP; ring counts per finger after the base.
_WRIST = np.array([0.095, 0.006, 0.006])
_FINGERS = {  # native chain start joint -> data
    "index": dict(joint0=1, rings=15, radius=0.0085, pts=[
        (0.008, 0.002, 0.027), (-0.025, 0.005, 0.029),
        (-0.047, 0.004, 0.029), (-0.069, 0.003, 0.029)]),
    "middle": dict(joint0=4, rings=16, radius=0.0090, pts=[
        (0.001, 0.005, 0.003), (-0.030, 0.007, -0.002),
        (-0.054, 0.006, -0.006), (-0.077, 0.004, -0.009)]),
    "ring": dict(joint0=10, rings=15, radius=0.0082, pts=[
        (0.014, 0.002, -0.020), (-0.014, 0.004, -0.026),
        (-0.038, 0.003, -0.032), (-0.060, 0.002, -0.037)]),
    "pinky": dict(joint0=7, rings=12, radius=0.0072, pts=[
        (0.027, -0.003, -0.037), (0.009, -0.003, -0.049),
        (-0.007, -0.004, -0.058), (-0.024, -0.005, -0.066)]),
}
_FINGER_ORDER = ("index", "middle", "ring", "pinky")  # +z to -z across the palm
_THUMB_RINGS = 10
_THUMB_RING_SIZE = 10
_THUMB_RADIUS = 0.0095
_THUMB_DIRS = [(-0.45, -0.25, 0.86), (-0.70, -0.15, 0.70), (-0.80, -0.10, 0.59)]
_THUMB_LENGTHS = (0.026, 0.024, 0.024)
_FINGER_RING = 8
_PALM_RING = 32
_PALM_RINGS_U = (0.13, 0.30, 0.48, 0.66, 0.83, 1.0)  # lerp wrist -> knuckle base ring
_THUMB_HOLE_RING = 1  # hole between palm rings 1 and 2 (ring 0 is the wrist)
_THUMB_HOLE_COLS = (29, 30, 31)  # quads starting at these ring positions
_WRIST_HALF = (0.028, 0.017)  # half width (z), half thickness (y)
_KNUCKLE_HALF_THICK = 0.0115
_TIP_IDS_R = dict(zip(("thumb", "index", "middle", "ring", "pinky"), TIP_VERTEX_IDS["right"],
                      strict=True))
_SIGMOID_WIDTH = 0.0025  # m, skinning blend half-width across a joint


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _sigmoid(t):
    return 0.5 * (1.0 + np.tanh(0.5 * t))


def _row_profile(n, half_w, half_h, sign):
    """n points of a superellipse half (exponent 4) from +z to -z (sign=+1, dorsal) or
    from -z to +z (sign=-1, palmar), as (z, y) offsets."""
    z = half_w * (n - 1 - 2 * np.arange(n)) / n
    y = half_h * (1.0 - (z / half_w) ** 4) ** 0.25
    if sign < 0:
        z, y = z[::-1], -y[::-1]
    return z, y


def _palm_like_ring(n_per_row, center, half_w, half_h):
    zd, yd = _row_profile(n_per_row, half_w, half_h, +1)
    zp, yp = _row_profile(n_per_row, half_w, half_h, -1)
    z = np.concatenate([zd, zp])
    y = np.concatenate([yd, yp])
    return np.stack([np.full_like(z, center[0]), center[1] + y, center[2] + z], axis=1)


def _frame(d, up=(0.0, 1.0, 0.0)):
    """(e1, e2) orthonormal, perpendicular to d, with e1 x e2 = d and e2 close to `up`."""
    d = _unit(d)
    e2 = np.asarray(up, float) - np.dot(up, d) * d
    e2 = _unit(e2)
    e1 = np.cross(e2, d)
    return e1, e2


def _ring(center, d, rz, ry, n, phase, up=(0.0, 1.0, 0.0)):
    e1, e2 = _frame(d, up)
    ang = phase + 2 * np.pi * np.arange(n) / n
    return center + np.outer(rz * np.cos(ang), e1) + np.outer(ry * np.sin(ang), e2)


def _angles(points, center, axis, up=(0.0, 1.0, 0.0)):
    e1, e2 = _frame(axis, up)
    rel = points - center
    return np.mod(np.arctan2(rel @ e2, rel @ e1), 2 * np.pi)


def _stitch(a_idx, a_ang, b_idx, b_ang):
    """Triangle band between two closed loops, both counter-clockwise about the band's
    direction (from a to b), oriented outward; len(a) + len(b) triangles."""
    a_idx, b_idx = list(a_idx), list(b_idx)
    a_ang, b_ang = np.asarray(a_ang, float), np.asarray(b_ang, float)
    sa, sb = int(np.argmin(a_ang)), int(np.argmin(b_ang))
    a_idx = a_idx[sa:] + a_idx[:sa]
    b_idx = b_idx[sb:] + b_idx[:sb]
    a_ang = np.roll(a_ang, -sa)
    b_ang = np.roll(b_ang, -sb)
    if np.any(np.diff(a_ang) <= 0) or np.any(np.diff(b_ang) <= 0):
        raise RuntimeError("synthetic MANO: loop angles are not monotone")
    na, nb = len(a_idx), len(b_idx)
    tris = []
    i = j = 0
    while i < na or j < nb:
        next_a = a_ang[i + 1] if i + 1 < na else a_ang[0] + 2 * np.pi
        next_b = b_ang[j + 1] if j + 1 < nb else b_ang[0] + 2 * np.pi
        if i < na and (j >= nb or next_a <= next_b):
            tris.append((a_idx[i], a_idx[(i + 1) % na], b_idx[j % nb]))
            i += 1
        else:
            tris.append((a_idx[i % na], b_idx[(j + 1) % nb], b_idx[j]))
            j += 1
    return tris


def _quad_band(a_idx, b_idx, skip=()):
    n = len(a_idx)
    tris = []
    for j in range(n):
        if j in skip:
            continue
        a0, a1, b0, b1 = a_idx[j], a_idx[(j + 1) % n], b_idx[j], b_idx[(j + 1) % n]
        tris.append((a0, a1, b1))
        tris.append((a0, b1, b0))
    return tris


class _Builder:
    def __init__(self):
        self.verts: list[np.ndarray] = []
        self.faces: list[tuple[int, int, int]] = []
        # per-vertex chain info for skinning: chain name ('palm' or finger), arc length s
        self.chain: list[str] = []
        self.s: list[float] = []
        self.joint_rings: dict[int, list[int]] = {}

    def add(self, pts, chain, s):
        start = len(self.verts)
        pts = np.atleast_2d(pts)
        self.verts.extend(pts)
        self.chain.extend([chain] * len(pts))
        self.s.extend(np.broadcast_to(np.asarray(s, float), (len(pts),)).tolist())
        return list(range(start, start + len(pts)))


def _polyline_point(pts, s):
    """Point and direction at arc length s along a polyline (bisector at joints)."""
    seg = np.diff(pts, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lens) - 1))
    p = pts[k] + (s - cum[k]) / lens[k] * seg[k]
    d = seg[k] / lens[k]
    for kk in range(1, len(pts) - 1):  # bisector exactly at interior joints
        if abs(s - cum[kk]) < 1e-12:
            d = _unit(seg[kk - 1] / lens[kk - 1] + seg[kk] / lens[kk])
    return p, d, cum


def _ring_positions(cum, n):
    """n arc-length positions: the joints, two tip-cap rings, the rest spread evenly."""
    length = cum[-1]
    fixed = [cum[0], cum[1], cum[2], length - 0.006, length - 0.0025]
    spans = [(cum[0], cum[1]), (cum[1], cum[2]), (cum[2], length - 0.006)]
    extra = n - len(fixed)
    span_len = np.array([b - a for a, b in spans])
    share = extra * span_len / span_len.sum()
    counts = np.floor(share).astype(int)
    for k in np.argsort(-(share - counts))[: extra - counts.sum()]:
        counts[k] += 1
    out = list(fixed)
    for (a, b), c in zip(spans, counts, strict=True):
        out.extend(a + (b - a) * (np.arange(1, c + 1) / (c + 1)))
    return sorted(out)


def _build_right_mesh():
    """Vertices (778,3), open faces (1538,3) and construction metadata (right hand)."""
    b = _Builder()
    # --- wrist ring (16): ring 0, the opening
    wrist = b.add(_palm_like_ring(WRIST_LOOP_LEN // 2, _WRIST, *_WRIST_HALF), "palm", 0.0)
    b.joint_rings[0] = wrist
    # --- knuckle base ring (32), one group of 8 per finger
    half_groups = {}
    base = np.zeros((_PALM_RING, 3))
    finger_pts = {}
    for k, name in enumerate(_FINGER_ORDER):
        pts = np.array(_FINGERS[name]["pts"])
        finger_pts[name] = pts
        d0 = _unit(pts[1] - pts[0])
        c = pts[0] - 0.008 * d0
        if k == 0:
            gap_hi = 0.011
        else:
            gap_hi = 0.5 * (np.array(_FINGERS[_FINGER_ORDER[k - 1]]["pts"][0])[2] - pts[0][2])
        if k == 3:
            gap_lo = 0.010
        else:
            gap_lo = 0.5 * (pts[0][2] - np.array(_FINGERS[_FINGER_ORDER[k + 1]]["pts"][0])[2])
        a = 0.5 * (gap_hi + gap_lo)
        zc = c[2] + 0.5 * (gap_hi - gap_lo) * 0.5
        off = np.array([0.75, 0.25, -0.25, -0.75]) * a * 0.92
        prof = (1.0 - (off / a) ** 4) ** 0.25
        dors = np.stack([c[0] + 0 * off, c[1] + _KNUCKLE_HALF_THICK * prof, zc + off], axis=1)
        palm = np.stack([c[0] + 0 * off, c[1] - _KNUCKLE_HALF_THICK * prof, zc + off], axis=1)[::-1]
        base[4 * k: 4 * k + 4] = dors
        base[28 - 4 * k: 32 - 4 * k] = palm
        half_groups[name] = [28 - 4 * k + j for j in range(4)] + [4 * k + j for j in range(4)]
    # --- palm rings 1..6 (lerp from a 32-vertex wrist shape to the knuckle ring)
    wrist32 = _palm_like_ring(_PALM_RING // 2, _WRIST, *_WRIST_HALF)
    palm_rings = [wrist]
    for u in _PALM_RINGS_U:
        pts = (1 - u) * wrist32 + u * base
        # slight palm bulge in width and thickness mid-way
        bulge = 4 * u * (1 - u)
        ctr = np.array([pts[:, 0].mean(), 0.5 * (pts[:, 1].max() + pts[:, 1].min()), 0.0])
        pts[:, 2] += 0.10 * bulge * (pts[:, 2] - pts[:, 2].mean())
        pts[:, 1] += 0.08 * bulge * (pts[:, 1] - ctr[1])
        palm_rings.append(b.add(pts, "palm", 0.0))
    # bands: wrist (16) -> ring 1 (32), then quad bands; thumb hole between rings 1 and 2
    w_ang = 2 * np.pi * (2 * np.arange(16) + 1) / 32
    p_ang = 2 * np.pi * (np.arange(32) + 0.5) / 32
    b.faces += _stitch(palm_rings[0], w_ang, palm_rings[1], p_ang)
    for r in range(1, len(palm_rings) - 1):
        skip = _THUMB_HOLE_COLS if r == _THUMB_HOLE_RING else ()
        b.faces += _quad_band(palm_rings[r], palm_rings[r + 1], skip=skip)
    knuckle = palm_rings[-1]
    # webs between the finger groups
    for k in range(3):
        d_last, d_next = knuckle[4 * k + 3], knuckle[4 * k + 4]
        p_next, p_first = knuckle[27 - 4 * k], knuckle[28 - 4 * k]
        b.faces += [(d_last, d_next, p_next), (d_last, p_next, p_first)]
    # --- fingers
    tip_vertex = {}
    for name in _FINGER_ORDER:
        spec = _FINGERS[name]
        pts = finger_pts[name]
        _, _, cum = _polyline_point(pts, 0.0)
        length = cum[-1]
        prev = [knuckle[j] for j in half_groups[name]]
        joint_s = {spec["joint0"]: cum[0], spec["joint0"] + 1: cum[1], spec["joint0"] + 2: cum[2]}
        for s in _ring_positions(cum, spec["rings"]):
            p, d, _ = _polyline_point(pts, s)
            r = spec["radius"] * (1.0 - 0.22 * s / length)
            if s > length - 0.007:
                r *= 0.85 if s < length - 0.003 else 0.52
            ring = b.add(_ring(p, d, r, 0.88 * r, _FINGER_RING, np.deg2rad(202.5)), name, s)
            b.faces += _quad_band(prev, ring)
            for j, sj in joint_s.items():
                if abs(sj - s) < 1e-12:
                    b.joint_rings[j] = ring
            prev = ring
        p_tip, d_tip, _ = _polyline_point(pts, length)
        if name == "middle":  # two apex vertices side by side (ids 444 and 445)
            e1, _ = _frame(d_tip)
            apex = b.add(np.stack([p_tip + 0.0018 * e1, p_tip - 0.0018 * e1]), name, length)
            last_c = np.mean(_verts_of(b, prev), axis=0)
            b.faces += _stitch(prev, _angles(_verts_of(b, prev), last_c, d_tip),
                               apex, [0.0, np.pi])
            tip_vertex["middle"] = apex[0]
            tip_vertex["middle_b"] = apex[1]
        else:
            apex = b.add(p_tip, name, length)[0]
            n = len(prev)
            b.faces += [(prev[j], prev[(j + 1) % n], apex) for j in range(n)]
            tip_vertex[name] = apex
    # --- thumb, from the hole between palm rings 1 and 2
    ra, rb = palm_rings[_THUMB_HOLE_RING], palm_rings[_THUMB_HOLE_RING + 1]
    cols = list(_THUMB_HOLE_COLS) + [(_THUMB_HOLE_COLS[-1] + 1) % _PALM_RING]
    hole = [ra[c] for c in cols] + [rb[c] for c in cols[::-1]]
    hv = _verts_of(b, hole)
    hc = hv.mean(axis=0)
    newell = np.zeros(3)
    for i in range(len(hv)):
        p, q = hv[i], hv[(i + 1) % len(hv)]
        newell += np.cross(p, q)
    n_out = _unit(newell)
    cmc = hc + 0.010 * n_out
    tpts = [cmc]
    for dvec, ln in zip(_THUMB_DIRS, _THUMB_LENGTHS, strict=True):
        tpts.append(tpts[-1] + ln * _unit(dvec))
    tpts = np.array(tpts)
    _, _, tcum = _polyline_point(tpts, 0.0)
    tlen = tcum[-1]
    thumb_up = _unit(np.cross(_unit(tpts[1] - tpts[0]), n_out))  # nail side
    thumb_up = -thumb_up if thumb_up[1] < 0 else thumb_up
    prev, prev_c = hole, hc
    joint_s = {13: tcum[0], 14: tcum[1], 15: tcum[2]}
    for s in _ring_positions(tcum, _THUMB_RINGS):
        p, d, _ = _polyline_point(tpts, s)
        if s == 0.0:
            d = _unit(_unit(tpts[1] - tpts[0]) + n_out)
        r = _THUMB_RADIUS * (1.0 - 0.2 * s / tlen)
        if s > tlen - 0.007:
            r *= 0.85 if s < tlen - 0.003 else 0.52
        ring = b.add(_ring(p, d, r, 0.9 * r, _THUMB_RING_SIZE, 0.0, up=thumb_up), "thumb", s)
        axis = p - prev_c
        b.faces += _stitch(prev, _angles(_verts_of(b, prev), prev_c, axis, thumb_up),
                           ring, _angles(_verts_of(b, ring), p, axis, thumb_up))
        for j, sj in joint_s.items():
            if abs(sj - s) < 1e-12:
                b.joint_rings[j] = ring
        prev, prev_c = ring, p
    apex = b.add(tpts[-1], "thumb", tlen)[0]
    n = len(prev)
    b.faces += [(prev[j], prev[(j + 1) % n], apex) for j in range(n)]
    tip_vertex["thumb"] = apex

    verts = np.array(b.verts)
    faces = np.array(b.faces, dtype=np.int64)
    if len(verts) != NUM_VERTS or len(faces) != NUM_FACES:
        raise RuntimeError(f"synthetic MANO: {len(verts)} verts / {len(faces)} faces")
    chains = {"palm": None, "thumb": tpts}
    chains.update(finger_pts)
    meta = dict(chain=np.array(b.chain), s=np.array(b.s), joint_rings=b.joint_rings,
                chains=chains, tip_vertex=tip_vertex)
    return verts, faces, meta


def _verts_of(b, idx):
    return np.array([b.verts[i] for i in idx])


def _permutation(tip_vertex, wrist_loop):
    """new id -> old id, placing the tip vertices at manopth's ids and the wrist loop (old
    ids in boundary order) at the real right model's loop ids, in the same order."""
    order = list(range(NUM_VERTS))
    wanted = [(tip_vertex[n], _TIP_IDS_R[n]) for n in ("thumb", "index", "middle", "ring", "pinky")]
    wanted.append((tip_vertex["middle_b"], TIP_VERTEX_IDS["left"][2]))
    wanted += list(zip((int(v) for v in wrist_loop), REFERENCE_WRIST_LOOP, strict=True))
    for old, target in wanted:
        pos = order.index(old)
        order[pos], order[target] = order[target], order[pos]
    return np.array(order)


def _skinning(verts, meta):
    chain, s = meta["chain"], meta["s"]
    w = np.zeros((NUM_VERTS, NUM_JOINTS))
    tau = _SIGMOID_WIDTH
    joint0 = {"index": 1, "middle": 4, "pinky": 7, "ring": 10, "thumb": 13}
    for name, j0 in joint0.items():
        pts = meta["chains"][name]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        m = chain == name
        ss = s[m]
        l1, l2, l3 = (_sigmoid((ss - cum[k]) / tau) for k in range(3))
        w[m, 0] = 1 - l1
        w[m, j0] = l1 - l2
        w[m, j0 + 1] = l2 - l3
        w[m, j0 + 2] = l3
    # palm vertices: mostly wrist, a smooth share for the nearest MCP / the thumb CMC
    m = chain == "palm"
    p = verts[m]
    infl = np.zeros((m.sum(), 5))
    cols = []
    for k, name in enumerate(("index", "middle", "ring", "pinky", "thumb")):
        pts = meta["chains"][name]
        d = _unit(pts[1] - pts[0])
        sk = (p - pts[0]) @ d
        lat = np.linalg.norm((p - pts[0]) - np.outer(sk, d), axis=1)
        infl[:, k] = np.exp(-(lat / 0.012) ** 2) * _sigmoid(sk / (2 * tau))
        cols.append(joint0[name])
    total = infl.sum(axis=1)
    scale = np.where(total > 0.9, 0.9 / np.maximum(total, 1e-300), 1.0)
    infl *= scale[:, None]
    w[m, 0] = 1 - infl.sum(axis=1)
    for k, c in enumerate(cols):
        w[m, c] = infl[:, k]
    w[w < 1e-5] = 0.0
    return w / w.sum(axis=1, keepdims=True)


def _smooth_fields(verts, n, rng, amp):
    """n smooth displacement fields (778,3,n): quadratic polynomials of position."""
    c = verts.mean(axis=0)
    q = (verts - c) / 0.1
    feats = np.stack([np.ones(len(q)), q[:, 0], q[:, 1], q[:, 2], q[:, 0] ** 2, q[:, 1] ** 2,
                      q[:, 2] ** 2, q[:, 0] * q[:, 1], q[:, 1] * q[:, 2], q[:, 0] * q[:, 2]],
                     axis=1)
    coef = rng.normal(size=(feats.shape[1], 3, n)) * amp
    return np.einsum("vf,fcn->vcn", feats, coef)


@functools.cache
def _right_arrays():
    from ..mano.topology import find_boundary_loops

    verts0, faces0, meta = _build_right_mesh()
    (loop,) = find_boundary_loops(faces0)
    order = _permutation(meta["tip_vertex"], loop)
    inv = np.empty_like(order)
    inv[order] = np.arange(NUM_VERTS)
    verts = verts0[order]
    faces = inv[faces0]
    meta = dict(meta, chain=meta["chain"][order], s=meta["s"][order],
                joint_rings={j: inv[np.array(r)] for j, r in meta["joint_rings"].items()})
    rng = np.random.default_rng(_SEED)
    # joint regressor: uniform average of the vertex ring at each joint
    rows, cols, vals = [], [], []
    for j in range(NUM_JOINTS):
        ring = meta["joint_rings"][j]
        rows += [j] * len(ring)
        cols += list(ring)
        vals += [1.0 / len(ring)] * len(ring)
    jreg = sp.csc_matrix((vals, (rows, cols)), shape=(NUM_JOINTS, NUM_VERTS), dtype=np.float64)
    weights = _skinning(verts, meta)
    joints = jreg @ verts
    # pose blend shapes: localised around each joint, random directions, ~1-2 mm
    posedirs = np.zeros((NUM_VERTS, 3, 135))
    for j in range(1, NUM_JOINTS):
        fall = np.exp(-np.sum((verts - joints[j]) ** 2, axis=1) / 0.012 ** 2)
        dirs = rng.normal(size=(3, 9)) * 0.0015
        posedirs[:, :, 9 * (j - 1): 9 * j] = fall[:, None, None] * dirs[None]
    # shape blend shapes: 20 stored, first 10 used; component 0 = overall scale
    shapedirs = _smooth_fields(verts, SYNTHETIC_STORED_SHAPE_COMPS, rng, 0.002)
    shapedirs[:, :, 0] += 0.03 * (verts - joints[0])
    # PCA basis: orthogonal rows, decreasing non-unit norms
    q, _ = np.linalg.qr(rng.normal(size=(45, 45)))
    norms = 1.1 * np.exp(-np.linspace(0.0, 3.0, 45))
    components = q.T * norms[:, None]
    # mean articulation: gentle flexion (about +z for the fingers), thumb slightly in
    mean = np.zeros((15, 3))
    for j0 in (1, 4, 7, 10):
        mean[j0 - 1: j0 + 2, 2] = (0.22, 0.30, 0.18)
    mean[12:15] = [(0.05, -0.10, 0.12), (0.0, -0.08, 0.15), (0.0, -0.05, 0.12)]
    mean += rng.normal(size=(15, 3)) * 0.02
    coeffs = rng.normal(size=(1554, 45))
    return dict(v_template=verts, f=faces, J_regressor=jreg, weights=weights,
                posedirs=posedirs, shapedirs_full=shapedirs, hands_components=components,
                hands_mean=mean.ravel(), hands_coeffs=coeffs)


def _mirror_pose_rows(a):
    """Mirror (..., 45) axis-angle vectors per joint: (x, y, z) -> (x, -y, -z)."""
    shp = a.shape
    return (a.reshape(shp[:-1] + (15, 3)) * np.array([1.0, -1.0, -1.0])).reshape(shp)


def _side_arrays(side):
    r = _right_arrays()
    if side == "right":
        return r
    if side != "left":
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    m = np.array([-1.0, 1.0, 1.0])
    # posedirs: entry (c, [a, b]) of joint j picks up m_c * m_a * m_b under the mirror
    sign = np.einsum("c,a,b->cab", m, m, m).reshape(3, 9)
    posedirs = (r["posedirs"].reshape(NUM_VERTS, 3, 15, 9) * sign[None, :, None, :]).reshape(
        NUM_VERTS, 3, 135)
    return dict(
        v_template=r["v_template"] * m,
        f=r["f"][:, ::-1].copy(),
        J_regressor=r["J_regressor"].copy(),
        weights=r["weights"].copy(),
        posedirs=posedirs,
        # NOT mirrored: reproduces the known bug of the real MANO_LEFT.pkl (see docs/mano.md)
        shapedirs_full=r["shapedirs_full"].copy(),
        hands_components=_mirror_pose_rows(r["hands_components"]),
        hands_mean=_mirror_pose_rows(r["hands_mean"]),
        hands_coeffs=r["hands_coeffs"].copy(),
    )


def make_synthetic_mano(side: str = "right") -> dict:
    """The synthetic model as a plain dict shaped like a chumpy-free ("cleaned") MANO file.

    Parameters
    ----------
    side : {"right", "left"}

    Returns
    -------
    dict
        The 13 keys of a real MANO file: ``v_template`` float64 (778, 3) metres, ``f``
        uint32 (1538, 3), ``J`` float64 (16, 3), ``J_regressor`` scipy csc float64
        (16, 778), ``weights`` float64 (778, 16), ``kintree_table`` int64 (2, 16) with root
        4294967295, ``posedirs`` float64 (778, 3, 135), ``shapedirs`` float64 (778, 3, 10),
        ``hands_components`` (45, 45), ``hands_coeffs`` (1554, 45), ``hands_mean`` (45,),
        ``bs_style`` ``'lbs'``, ``bs_type`` ``'lrotmin'``. Fresh copies on every call.

    Notes
    -----
    The left model is derived from the right one as the real pair is: vertices mirrored
    ``x -> -x``; identical regressor, weights and kinematic tree; reversed face winding;
    per-joint ``(x, -y, -z)`` mirrored PCA basis and mean; mirrored pose blend shapes;
    but shape blend shapes copied UNMIRRORED (the real left file's bug).
    """
    a = _side_arrays(side)
    kintree = np.stack([np.where(PARENTS < 0, KINTREE_ROOT, PARENTS), np.arange(NUM_JOINTS)])
    return {
        "hands_components": a["hands_components"].copy(),
        "f": a["f"].astype(np.uint32),
        "J_regressor": a["J_regressor"].copy(),
        "kintree_table": kintree.astype(np.int64),
        "J": np.asarray(a["J_regressor"] @ a["v_template"]),
        "bs_style": "lbs",
        "hands_coeffs": a["hands_coeffs"].copy(),
        "weights": a["weights"].copy(),
        "posedirs": a["posedirs"].copy(),
        "hands_mean": a["hands_mean"].copy(),
        "v_template": a["v_template"].copy(),
        "shapedirs": a["shapedirs_full"][:, :, :10].copy(),
        "bs_type": "lrotmin",
    }


def synthetic_shapedirs_stored(side: str = "right") -> np.ndarray:
    """All 20 stored shape components (778, 3, 20) float64, as in the chumpy ``Ch.x``."""
    return _side_arrays(side)["shapedirs_full"].copy()


# ----------------------------------------------------------------------------- pickling
class _ChStandIn:
    """Pickled as ``chumpy.ch.Ch``; restored by the loader's stub via ``__setstate__``."""


class _SelectStandIn:
    """Pickled as ``chumpy.reordering.Select``."""


def _build_chumpy_shapedirs(x):
    ch = _ChStandIn()
    # a plausible subset of a real Ch state; 'x' is what matters
    ch.__dict__.update({"x": x, "_dirty_vars": set(), "_itr": None, "_parents": {},
                        "_cache": {"r": None, "drs": {}}})
    sel = _SelectStandIn()
    n = x.shape[0] * x.shape[1]
    idxs = (np.arange(n)[:, None] * x.shape[2] + np.arange(10)[None, :]).ravel().astype(np.int64)
    sel.__dict__.update({"a": ch, "idxs": idxs, "preferred_shape": (x.shape[0], x.shape[1], 10),
                         "_dirty_vars": set(), "_itr": None, "_parents": {},
                         "_cache": {"r": None, "drs": {}}})
    return sel


def _reconstruct_function():
    return np.ndarray.__reduce__(np.zeros(1))[0]


_GLOBAL_NAMES = {
    id(_ChStandIn): ("chumpy.ch", "Ch"),
    id(_SelectStandIn): ("chumpy.reordering", "Select"),
    id(sp.csc_matrix): ("scipy.sparse.csc", "csc_matrix"),
    id(_reconstruct_function()): ("numpy.core.multiarray", "_reconstruct"),
}


class _Py2StylePickler(pickle._Pickler):
    """Protocol-2 pickler writing like Python 2 did for the real MANO files: str and
    bytes as (SHORT_)BINSTRING, and class paths renamed to the real files' ones."""

    dispatch = pickle._Pickler.dispatch.copy()

    def _save_binstring(self, data: bytes):
        n = len(data)
        if n < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([n]) + data)
        else:
            self.write(pickle.BINSTRING + n.to_bytes(4, "little") + data)

    def save_bytes(self, obj):
        self._save_binstring(obj)
        self.memoize(obj)

    def save_str(self, obj):
        try:
            data = obj.encode("ascii")
        except UnicodeEncodeError:
            return pickle._Pickler.save_str(self, obj)
        self._save_binstring(data)
        self.memoize(obj)

    dispatch[bytes] = save_bytes
    dispatch[str] = save_str

    def save_global(self, obj, name=None):
        target = _GLOBAL_NAMES.get(id(obj))
        if target is None:
            return super().save_global(obj, name)
        module, qual = target
        self.write(pickle.GLOBAL + module.encode() + b"\n" + qual.encode() + b"\n")
        self.memoize(obj)


def synthetic_pickle_bytes(side: str = "right", chumpy_format: bool = True) -> bytes:
    """The bytes of the synthetic ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``.

    With ``chumpy_format=True`` the file is written like the real one (see module doc);
    otherwise it is a "cleaned" file: a protocol-4 pickle of plain numpy arrays (and the
    csc ``J_regressor``), loadable by smplx or any pickle user without chumpy.
    """
    d = make_synthetic_mano(side)
    if not chumpy_format:
        return pickle.dumps(d, protocol=4)
    d["shapedirs"] = _build_chumpy_shapedirs(synthetic_shapedirs_stored(side))
    buf = io.BytesIO()
    _Py2StylePickler(buf, protocol=2).dump(d)
    return buf.getvalue()


def write_synthetic_mano(folder, chumpy_format: bool = True) -> tuple[Path, Path]:
    """Write ``MANO_RIGHT.pkl`` and ``MANO_LEFT.pkl`` of the synthetic model into `folder`.

    Parameters
    ----------
    folder : str or os.PathLike
        Created if missing.
    chumpy_format : bool
        True: pickled like the real files (chumpy classes referenced, Python-2 strings;
        needs ``encoding='latin1'`` and a chumpy-free loader such as
        :func:`sdfprep.mano.load_mano`). False: plain arrays (what smplx's ``clean_ch``
        produces), loadable with ``pickle.load(f, encoding='latin1')``.

    Returns
    -------
    (Path, Path)
        The right and left file paths.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for side in ("right", "left"):
        path = folder / f"MANO_{side.upper()}.pkl"
        atomic_write(path, synthetic_pickle_bytes(side, chumpy_format))
        out.append(path)
    logger.debug("wrote synthetic MANO files to %s (chumpy_format=%s)", folder, chumpy_format)
    return out[0], out[1]


@functools.cache
def _posed_mesh(side):
    from ..mano.forward import mano_forward
    from ..mano.model import model_from_dict
    from ..mano.topology import close_wrist

    model = model_from_dict(make_synthetic_mano(side), source=f"<synthetic {side}>", side=side)
    out = mano_forward(model, np.zeros(48), pose_format="axisang", flat_hand_mean=False)
    verts = out.vertices
    faces = close_wrist(model.faces)
    verts.setflags(write=False)
    faces.setflags(write=False)
    return verts, faces


def synthetic_hand_mesh(side: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """The synthetic hand in its mean (gently flexed) pose, closed at the wrist.

    Returns
    -------
    vertices : (778, 3) float64, metres, MANO frame (no global rotation or translation)
    faces : (1552, 3) int64, closed, outward oriented; first 1538 = the model's faces
    """
    v, f = _posed_mesh(side)
    return v.copy(), f.copy()


__all__ = [
    "make_synthetic_mano",
    "synthetic_shapedirs_stored",
    "synthetic_pickle_bytes",
    "write_synthetic_mano",
    "synthetic_hand_mesh",
    "SYNTHETIC_STORED_SHAPE_COMPS",
]
