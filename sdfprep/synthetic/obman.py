"""A synthetic, licence-free ObMan tree (plus ShapeNet-like models and a MANO stand-in).

Used by the tests, the demo and benchmarks. :func:`write_synthetic_obman` writes::

    <root>/mano/MANO_{RIGHT,LEFT}.pkl                   sdfprep.synthetic.mano (chumpy format)
    <root>/shapenet/<synset>/<model>/models/model_normalized.{obj,mtl}[,pkl]
    <root>/obman/<split>/{rgb,rgb_hand,rgb_obj}/<id>.jpg  256 x 256 JPEG
    <root>/obman/<split>/{segm,depth}/<id>.png          3-channel, cv2 channel order
    <root>/obman/<split>/meta/<id>.pkl                  pickle protocol 3, real key set/types

Objects: ShapeNet-like OBJ text (``mtllib``, ``o``/``g`` groups, ``usemtl``, ``v``, ``vt``,
``vn``, ``f a/b/c`` tokens, some quads), normalised to a unit-diagonal box at the origin, and
messy like the real ShapeNetCore.v2 ``model_normalized.obj`` files: most store every triangle
twice, the second copy ("twin") with the opposite winding; twins often reference a second
``v`` line at the same position (positions duplicated per ``v/vt/vn`` token, the twin's ``vn``
negated); some faces are flipped; models have loose overlapping parts, holes and non-manifold
edges. :func:`reference_mesh` gives each model's ground-truth single-sided mesh.

========  ========  ======  ======  =====  ======  ======  ================================
name      synset    faces   twins   parts  closed  reject  what it exercises
========  ========  ======  ======  =====  ======  ======  ================================
can       02946921  512     256     1      yes     no      revolved cylinder (quads), every
                                                           face line immediately followed
                                                           by its reversed twin on the SAME
                                                           v indices; with the pkl cache
mug       03797390  1344    672     2      yes     no      body + torus handle piercing the
                                                           body (overlapping closed parts);
                                                           inward copy first, outward LAST;
                                                           the twins on a duplicate block
                                                           of v lines (same coordinates)
bowl      02880940  480     0       1      no      yes     OPEN zero-thickness hemisphere
                                                           shell, single-sided
bottle    02876657  22272   11136   1      yes     no      every face line owns its 3 v
                                                           lines (66,816 vertices: the
                                                           int16 pitfall of ObMan's reader);
                                                           twin order random per triangle
remote    04074963  12      0       1      yes     no      single-sided box of quads, the
                                                           -z end cap FLIPPED (2 triangles);
                                                           with the pkl cache
jar       03593526  2767    943     4      yes     no      body, lid, knob and a band ring,
                                                           all overlapping; ~half of the
                                                           polygons doubled, random order
knife     03624134  1440    720     2      no      yes     thin curved blade SHEET stored
                                                           twice (both windings) dominating
                                                           a small closed doubled handle
camera    02942699  29050   8733    196    no      no      messy open model: boxes,
                                                           cylinders, spheres, tori of many
                                                           sizes, mostly overlapping; a
                                                           third two-sided (first / last /
                                                           mixed / partial, twins on the
                                                           same, duplicated or per-face
                                                           positions), 24 flipped
                                                           triangles, 6 holes, 4 fins
                                                           (non-manifold edges)
========  ========  ======  ======  =====  ======  ======  ================================

faces: triangles as stored (twins included); closed: once twins are reduced to their outward
copy and flips undone (:func:`model_names_closed`); reject: the double-sided test's verdict
(default configuration; wrong-observation / bad-triangle ratios measured: can 0 / 0, mug
0.0035 / 0.0007, bowl 0.81 / 1.0, bottle 0 / 0, remote 0 / 0, jar 0.0003 / 0.0004, knife
0.24 / 0.64, camera 0.0005 / 0.0008). :func:`messy_open_model` and :func:`doubled` build
such meshes for benchmarks. :func:`write_synthetic_obman` cycles through :data:`MODEL_NAMES`
in table order, so a tree of at most 7 samples has no camera.

Hands: the synthetic right MANO model posed with a random small ``pca_pose``
(``flat_hand_mean=True``) and a random global rotation, its middle-finger MCP (joint 9)
placed ``z`` in [0.5, 0.8] m in front of the camera (as ObMan centres SMPL+H joint 40),
stored in the Blender frame (``diag(1, -1, -1)`` of the OpenCV frame) as float32.
Objects are scaled to ``obj_scale`` m diagonal, randomly rotated and slid along the palm
normal until the hand-object gap (signed distances both ways; the object's from its
single-sided :func:`reference_mesh`) is 0-3 mm.

Deterministic given the seed (same bytes of every meta pickle).
"""

from __future__ import annotations

import functools
import hashlib
import io
import logging
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from .._files import atomic_write
from ..datasets.obman import (
    CAM_EXTR,
    CAM_EXTR4,
    OBMAN_INTRINSICS,
    STORED_SHAPENET_PREFIX,
    ObManConfig,
)
from ..datasets.shapenet import OBMAN_SYNSETS
from .shapes import (
    box,
    cylinder,
    doubled,
    grid_box,
    merge_positions,
    orient_outward,
    reversed_polygon,
    revolve,
    sphere,
    torus,
    triangulate,
)

logger = logging.getLogger(__name__)

IMAGE_SIZE = 256
SEGM_HAND_BASE, SEGM_HAND_FINGERS, SEGM_OBJECT = 22, 24, 100
#: Target hand-object gap (metres) and its accepted window.
CONTACT_TARGET = 1.5e-3
CONTACT_WINDOW = (0.0, 3.0e-3)


# ============================================================================ dataclasses
@dataclass(frozen=True)
class SyntheticModel:
    """One ShapeNet-like model written by the generator."""

    name: str
    class_id: str
    model_id: str
    n_vertices: int  # as the reader loads it (the pkl cache when written, else the OBJ)
    n_faces: int  # triangles as stored (twins included)
    closed: bool  # closed once twins are reduced and flips undone (= reference_mesh closed)
    has_cache: bool
    expected_rejected: bool  # by the double-sided (non-watertight) test
    #: "none", "outward_first", "outward_last", "mixed" (order random per triangle) or
    #: "partial" (only some triangles doubled)
    doubling: str = "none"
    twin_faces: int = 0  # triangles that are the reversed twin copy of another
    flipped_faces: int = 0  # single-sided triangles stored with the wrong winding
    parts: int = 1  # loose parts (edge-connected components of reference_mesh)
    reference_closed: bool = True  # reference_mesh is closed (the camera's: before damage)

    @property
    def model_key(self) -> str:
        return f"shapenet/{self.class_id}/{self.model_id}"


@dataclass(frozen=True)
class SyntheticSample:
    """Ground truth of one written sample."""

    sample_id: str
    model: str  # SyntheticModel.name
    class_id: str
    model_id: str
    expected_rejected: bool
    obj_scale: float  # metres, bounding-box diagonal of the posed object
    contact_gap: float  # metres, min signed hand-object distance achieved (float64 pose)


@dataclass
class SyntheticObMan:
    """Paths and ground truth of a tree written by :func:`write_synthetic_obman`."""

    root: Path
    obman_root: Path
    shapenet_root: Path
    mano_root: Path
    split: str
    ids: list[str]
    samples: dict[str, SyntheticSample] = field(default_factory=dict)
    models: dict[str, SyntheticModel] = field(default_factory=dict)

    def config(self) -> ObManConfig:
        """An :class:`ObManConfig` pointing at this tree."""
        return ObManConfig(str(self.obman_root), str(self.shapenet_root), str(self.mano_root),
                           self.split)

    def model_dir(self, name: str) -> Path:
        m = self.models[name]
        return self.shapenet_root / m.class_id / m.model_id / "models"


# ============================================================================ models
@dataclass
class _Part:
    """One loose part of a model and how the generator writes it.

    ``polys`` are the part's true (outward, single-sided) polygons; everything else says how
    the OBJ damages them, like real ShapeNetCore.v2 files do.
    """

    group: str  # o/g group (several consecutive parts may share one)
    vertices: np.ndarray  # (n, 3) float64, model units before normalisation
    polys: list  # outward polygons (tuples of local vertex indices)
    doubled: np.ndarray | None = None  # (P,) bool: polygon written twice (both windings)
    outward_first: np.ndarray | None = None  # (P,) bool: outward copy written before its twin
    twin_vertices: str = "same"  # twins use the same v lines | "duplicate" block | "per_face"
    flipped: frozenset = frozenset()  # polygons written once, reversed
    removed: frozenset = frozenset()  # polygons not written (holes); kept in the reference
    extra_vertices: np.ndarray | None = None  # (k, 3) written after `vertices` (fins)
    extra_polys: list = field(default_factory=list)  # written, not in the reference (fins)

    def set_doubling(self, mode: str, rng: np.random.Generator | None = None,
                     fraction: float = 0.5):
        """mode: none | first | last | mixed | partial (``fraction`` of the polygons, mixed
        order); rng seeds mixed/partial."""
        n = len(self.polys)
        if mode == "none":
            self.doubled, self.outward_first = np.zeros(n, bool), np.ones(n, bool)
        elif mode in ("first", "last"):
            self.doubled, self.outward_first = np.ones(n, bool), np.full(n, mode == "first")
        elif mode == "mixed":
            self.doubled, self.outward_first = np.ones(n, bool), rng.random(n) < 0.5
        elif mode == "partial":
            self.doubled, self.outward_first = rng.random(n) < fraction, rng.random(n) < 0.5
        else:
            raise ValueError(mode)
        return self


def _part(group, v, polys, doubling="none", rng=None, twin_vertices="same", **kw) -> _Part:
    """A closed part with outward polygons and the given doubling."""
    return _Part(group, v, orient_outward(v, polys), twin_vertices=twin_vertices,
                 **kw).set_doubling(doubling, rng)


def _placed(v, R=None, t=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0)):
    """Vertices scaled per axis, then rotated by R, then translated by t."""
    v = np.asarray(v, np.float64) * np.asarray(scale, np.float64)
    if R is not None:
        v = v @ np.asarray(R).T
    return v + np.asarray(t, np.float64)


def _model_parts(name: str) -> list[_Part]:
    """The parts of a named model (model units, before normalisation), fixed seed."""
    rng = np.random.default_rng(int(hashlib.md5(name.encode()).hexdigest()[:8], 16))
    if name == "can":
        v, p = revolve([(0.0, -0.6), (0.33, -0.6), (0.33, -0.2), (0.33, 0.2), (0.33, 0.6),
                        (0.0, 0.6)], 32)
        return [_part("can", v, p, "first")]
    if name == "mug":
        bv, bp = revolve([(0.0, -0.5), (0.4, -0.5), (0.4, 0.0), (0.4, 0.5), (0.0, 0.5)], 32)
        hv, hp = torus(0.27, 0.06, 24, 10, centre=(0.52, 0.0, 0.0))
        return [_part("body", bv, bp, "last", twin_vertices="duplicate"),
                _part("handle", hv, hp, "last", twin_vertices="duplicate")]
    if name == "bowl":
        th = np.linspace(0.0, np.pi / 2, 9)  # 8 rings from the bottom pole to the rim
        prof = [(0.0, -1.0)] + [(float(np.sin(t)), float(-np.cos(t))) for t in th[1:]]
        v, p = revolve(prof, 32)  # open at the rim (y = 0): zero thickness
        return [_Part("bowl", v, p).set_doubling("none")]
    if name == "bottle":
        t = np.linspace(0.0, 1.0, 58)
        y = -0.5 + t
        r = np.where(y < 0.15, 0.18, 0.18 - 0.11 * np.clip((y - 0.15) / 0.15, 0, 1))
        r = r * (1.0 - 0.05 * np.cos(12 * np.pi * t))
        prof = ([(0.0, -0.5)] + [(float(a), float(b)) for a, b in zip(r, y, strict=True)]
                + [(0.0, 0.5)])
        v, p = revolve(prof, 96)
        tris = [tuple(t) for t in triangulate(orient_outward(v, p))]
        return [_part("bottle", v, tris, "mixed", rng, twin_vertices="per_face")]
    if name == "remote":
        v, p = box((0.2, 0.08, 1.0))
        return [_part("remote", v, p, flipped=frozenset({4}))]  # the -z end cap, 2 triangles
    if name == "jar":
        body = revolve([(0.0, -0.5), (0.30, -0.5), (0.34, -0.46), (0.36, -0.32), (0.36, -0.1),
                        (0.36, 0.1), (0.32, 0.22), (0.24, 0.28), (0.22, 0.30), (0.22, 0.36),
                        (0.0, 0.36)], 40)
        lid = cylinder(0.25, 0.10, 40, bands=2)
        knob = sphere(0.06, 16, 8)
        band = torus(0.36, 0.02, 40, 8)
        return [
            _part("body", *body, "partial", rng, twin_vertices="duplicate"),
            _part("lid", _placed(lid[0], t=(0.0, 0.37, 0.0)), lid[1], "partial", rng),
            _part("lid", _placed(knob[0], t=(0.0, 0.44, 0.0)), knob[1], "partial", rng),
            _part("band", _placed(band[0], Rotation.from_euler("x", np.pi / 2).as_matrix(),
                                  (0.0, -0.1, 0.0)), band[1], "partial", rng),
        ]
    if name == "knife":
        nx, ny = 40, 6
        x = np.linspace(-0.5, 0.15, nx + 1)
        s = np.sqrt(np.clip((x + 0.5) / 0.65, 0.05, 1.0))  # narrow tip at x = -0.5
        u = np.linspace(0.0, 1.0, ny + 1)
        yy = 0.05 - 0.11 * s[:, None] * u[None, :]
        zz = 0.15 * (yy - 0.05) ** 2 + 0.02 * ((x[:, None] - 0.15) / 0.65) ** 2
        xx = np.broadcast_to(x[:, None], yy.shape)
        sheet_v = np.stack([xx, yy, zz], axis=-1).reshape(-1, 3)
        idx = np.arange(sheet_v.shape[0]).reshape(nx + 1, ny + 1)
        sheet_p = [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1])
                   for i in range(nx) for j in range(ny)]
        sheet = _Part("blade", sheet_v, sheet_p, twin_vertices="duplicate").set_doubling("first")
        hv, hp = cylinder(0.035, 0.4, 24, bands=4)
        handle = _part("handle", _placed(hv, Rotation.from_euler("z", -np.pi / 2).as_matrix(),
                                         (0.3, 0.0, 0.0)), hp, "first")
        return [sheet, handle]
    if name == "camera":
        return _camera_parts(_camera_rng(0))
    raise KeyError(name)


def _camera_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), 0x5CA3])


def _camera_parts(rng: np.random.Generator) -> list[_Part]:
    """196 loose, overlapping closed parts (x right, y up, lens along +z), then damage:
    partial doubling, positions duplicated per token, flipped faces, holes, fins."""
    W, H, D = 1.0, 0.62, 0.36  # body
    parts: list[_Part] = []

    def add(group, vp, R=None, t=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0)):
        parts.append(_Part(group, _placed(vp[0], R, t, scale), list(vp[1])))

    def on_face(axis, sign, margin):
        """A random point on the body face normal to ``axis`` (outward ``sign``)."""
        p = (rng.random(3) - 0.5) * (np.array([W, H, D]) - 2 * margin)
        p[axis] = sign * [W, H, D][axis] / 2
        return p

    rz = Rotation.from_euler("x", np.pi / 2).as_matrix()  # revolve axis +y -> +z
    add("body", grid_box((W, H, D), (24, 14, 8)))
    add("body", grid_box((0.16, 0.56, 0.14), (4, 12, 4)), t=(0.40, -0.01, 0.20))  # grip
    add("body", grid_box((0.30, 0.12, 0.25), (6, 3, 5)), t=(0.0, 0.34, -0.01))  # viewfinder
    add("body", box((0.10, 0.02, 0.08)), t=(0.0, 0.405, -0.01))  # hot shoe
    add("body", box((0.5, 0.32, 0.012)), t=(-0.12, 0.03, -0.181))  # screen
    for x in (-0.5, 0.5):  # strap lugs through the side walls
        add("body", torus(0.04, 0.012, 16, 8), Rotation.from_euler("y", np.pi / 2).as_matrix(),
            (x, 0.22, 0.0))
    for r, z0, z1 in ((0.20, 0.10, 0.30), (0.18, 0.26, 0.43), (0.16, 0.41, 0.53)):
        add("lens", cylinder(r, z1 - z0, 64, bands=3), rz, (0.0, -0.02, 0.5 * (z0 + z1)))
    add("lens", sphere(0.14, 64, 16), rz, (0.0, -0.02, 0.53), (1.0, 0.3, 1.0))  # glass
    for z in (0.2, 0.35):  # focus rings
        add("lens", torus(0.19 if z < 0.3 else 0.175, 0.012, 48, 8), None, (0.0, -0.02, z))
    add("controls", cylinder(0.08, 0.05, 48, bands=3), None, (-0.3, 0.335, 0.0))  # mode dial
    add("controls", cylinder(0.04, 0.04, 16, bands=2), None, (0.35, 0.325, 0.05))  # shutter
    add("controls", box((0.07, 0.03, 0.03)), None, (0.22, 0.315, 0.08))  # power lever
    for _ in range(40):  # back buttons, half sunk into the back
        r = float(rng.uniform(0.015, 0.03))
        add("buttons", cylinder(r, 0.03, 16), rz, on_face(2, -1, 0.04))
    for _ in range(20):  # top buttons
        r = float(rng.uniform(0.012, 0.025))
        add("buttons", cylinder(r, 0.03, 16), None, on_face(1, 1, 0.04))
    for _ in range(40):  # screws on the bottom
        r = float(rng.uniform(0.006, 0.012))
        add("details", cylinder(r, 0.016, 8, bands=2), None, on_face(1, -1, 0.03))
    for _ in range(40):  # bumps anywhere on the body, some overlapping each other
        axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
        add("details", sphere(float(rng.uniform(0.008, 0.03)), 12, 6), None,
            on_face(axis, sign, 0.03))
    for _ in range(40):  # small boxes (ports, grills, labels), randomly rotated
        axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
        add("details", box(rng.uniform(0.02, 0.06, 3)), Rotation.random(rng=rng).as_matrix(),
            on_face(axis, sign, 0.04))
    for p in parts:
        p.polys = orient_outward(p.vertices, p.polys)

    # ---- damage
    # Two-sided parts, in random order until ~8,700 twin triangles (so ~29,000-31,000 faces
    # are stored whatever the seed); the body first, as in most real files.
    n = len(parts)
    twins = 0
    single = []
    for k in [0] + list(1 + rng.permutation(n - 1)):
        p = parts[k]
        if twins >= 8700:
            p.set_doubling("none")
            single.append(k)
            continue
        mode = "partial" if k and rng.random() < 0.25 else str(
            rng.choice(["first", "last", "mixed"]))
        p.set_doubling(mode, rng)
        p.twin_vertices = str(rng.choice(["same", "duplicate", "per_face"]))
        twins += sum(len(q) - 2 for q, d in zip(p.polys, p.doubled, strict=True) if d)
    single.sort()
    chosen = rng.choice(single, size=18, replace=False)
    for k in chosen[:8]:  # flipped faces
        p = parts[k]
        p.flipped = frozenset(int(i) for i in rng.choice(len(p.polys), size=2, replace=False))
    for k in chosen[8:14]:  # holes: one polygon removed
        p = parts[k]
        p.removed = frozenset({int(rng.integers(len(p.polys)))})
    for k in chosen[14:]:  # a fin quad along an existing edge: 3 faces share that edge
        p = parts[k]
        poly = p.polys[int(rng.integers(len(p.polys)))]
        a, b = poly[0], poly[1]
        va, vb = p.vertices[a], p.vertices[b]
        nrm = np.cross(p.vertices[poly[1]] - va, p.vertices[poly[2]] - va)
        out = 0.02 * nrm / np.linalg.norm(nrm)
        m = len(p.vertices)
        p.extra_vertices = np.array([vb + out, va + out])
        p.extra_polys = [(a, b, m, m + 1)]
    return parts


class _Spec(NamedTuple):
    synset: str  # key of OBMAN_SYNSETS
    cache: bool  # write ObMan's model_normalized.pkl
    doubling: str  # SyntheticModel.doubling
    closed: bool  # closed once twins are reduced and flips undone
    reference_closed: bool  # reference_mesh is closed
    expected_rejected: bool  # by the double-sided test (measured, see the module docstring)


#: The models, in MODEL_NAMES order (the expensive camera last).
_MODELS = {
    "can": _Spec("can", True, "outward_first", True, True, False),
    "mug": _Spec("mug", False, "outward_last", True, True, False),
    "bowl": _Spec("bowl", False, "none", False, False, True),
    "bottle": _Spec("bottle", False, "mixed", True, True, False),
    "remote": _Spec("remote", True, "none", True, True, False),
    "jar": _Spec("jar", False, "partial", True, True, False),
    "knife": _Spec("knife", False, "outward_first", False, False, True),
    "camera": _Spec("camera", False, "partial", False, True, False),
}
MODEL_NAMES = tuple(_MODELS)


def model_names_closed() -> tuple[str, ...]:
    """Names of the models whose surface is closed once twins are reduced to their outward
    copy and flipped faces un-flipped (their :func:`reference_mesh` is exactly that
    surface: a closed, outward mesh)."""
    return tuple(n for n, spec in _MODELS.items() if spec.closed)


def _model_id(name: str) -> str:
    return hashlib.md5(f"sdfprep-synthetic-shapenet-{name}".encode()).hexdigest()


def _format_rows(prefix: str, rows: np.ndarray) -> list[str]:
    """OBJ lines ``prefix x y [z]`` with 6 decimals (never ``-0.000000``)."""
    if not len(rows):
        return []
    fmt = prefix + " ".join(["%.6f"] * rows.shape[1])
    text = "\n".join(fmt % tuple(r) for r in rows.tolist())
    return (" " + text).replace(" -0.000000", " 0.000000")[1:].split("\n")


@dataclass(frozen=True)
class _Built:
    """A model as written: OBJ text, the parsed mesh, the reference and the counts."""

    text: str
    vertices: np.ndarray  # (V, 3) float64, = parse_obj of `text`
    faces: np.ndarray  # (F, 3) int64, = parse_obj of `text`
    ref_vertices: np.ndarray  # (R, 3) float64
    ref_faces: np.ndarray  # (G, 3) int64
    twin_faces: int
    flipped_faces: int
    parts: int


def _build_obj(parts: list[_Part]) -> _Built:
    """Normalise the parts to a unit-diagonal box at the origin and write them."""
    allv = np.concatenate([p.vertices for p in parts]
                          + [p.extra_vertices for p in parts if p.extra_vertices is not None])
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    lines = ["# synthetic ShapeNet-like model (sdfprep, licence-free)",
             "mtllib model_normalized.mtl"]
    file_v, file_f, ref_v, ref_f = [], [], [], []
    n_file = n_ref = 0
    twins = flips = 0
    group = None
    n_groups = 0
    for part in parts:
        own = part.vertices if part.extra_vertices is None else np.concatenate(
            [part.vertices, part.extra_vertices])
        pos = (own - centre) / diag
        v_lines = _format_rows("v ", pos)
        v_vals = np.array([[float(x) for x in ln.split()[1:]] for ln in v_lines])  # as parsed
        vt_lines = _format_rows("vt ", 0.5 + pos[:, :2])
        nrm = pos / np.maximum(np.linalg.norm(pos, axis=1, keepdims=True), 1e-12)
        vn_lines, vn_neg = _format_rows("vn ", nrm), _format_rows("vn ", -nrm)  # twins: -n

        # face lines as (local polygon, twin?) in file order
        seq = []
        for k, poly in enumerate(part.polys):
            if k in part.removed:
                continue
            rev = reversed_polygon(poly)
            if part.doubled[k]:
                pair = [(poly, False), (rev, True)]
                seq += pair if part.outward_first[k] else pair[::-1]
                twins += len(poly) - 2
            elif k in part.flipped:
                seq.append((rev, False))
                flips += len(poly) - 2
            else:
                seq.append((poly, False))
        seq += [(tuple(p), False) for p in part.extra_polys]

        # vertex lines and the global (0-based) indices of every face line
        m = len(own)
        if part.twin_vertices == "per_face":  # every face line owns its vertices
            rows = np.array([i for poly, _ in seq for i in poly], np.int64)
            neg = np.array([tw for poly, tw in seq for _ in poly], bool)
            polys_global, start = [], n_file
            for poly, _ in seq:
                polys_global.append(tuple(range(start, start + len(poly))))
                start += len(poly)
        elif part.twin_vertices == "duplicate":  # twins use a second block of v lines
            rows = np.r_[np.arange(m), np.arange(m)]
            neg = np.r_[np.zeros(m, bool), np.ones(m, bool)]
            polys_global = [tuple(n_file + i + (m if tw else 0) for i in poly)
                            for poly, tw in seq]
        else:
            rows, neg = np.arange(m), np.zeros(m, bool)
            polys_global = [tuple(n_file + i for i in poly) for poly, _ in seq]

        if part.group != group:
            group = part.group
            lines += [f"o {group}", f"g {group}", f"usemtl material_{n_groups % 4}"]
            n_groups += 1
        lines += [v_lines[i] for i in rows]
        lines += [vt_lines[i] for i in rows]
        lines += [(vn_neg if ng else vn_lines)[i] for i, ng in zip(rows, neg, strict=True)]
        lines += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in poly)
                  for poly in polys_global]
        file_v.append(v_vals[rows])
        file_f.append(triangulate(polys_global))
        n_file += len(rows)
        ref_v.append(v_vals[:len(part.vertices)])
        ref_f.append(triangulate(part.polys) + n_ref)
        n_ref += len(part.vertices)

    rv, rf = merge_positions(np.concatenate(ref_v), np.concatenate(ref_f))
    used = np.zeros(len(rv), bool)
    used[rf.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    arrays = [np.concatenate(file_v), np.concatenate(file_f), rv[used], remap[rf]]
    for a in arrays:
        a.setflags(write=False)
    return _Built("\n".join(lines) + "\n", *arrays, twins, flips, len(parts))


@functools.cache
def _built(name: str) -> _Built:
    if name not in _MODELS:
        raise KeyError(f"unknown synthetic model {name!r}; choose from {MODEL_NAMES}")
    return _build_obj(_model_parts(name))


def shapenet_obj_text(name: str) -> str:
    """OBJ text of a named synthetic model, written like ShapeNetCore.v2's files."""
    return _built(name).text


def reference_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The ground-truth single-sided mesh of a synthetic model.

    In exactly the coordinates :func:`~sdfprep.datasets.shapenet.parse_obj` returns for the
    model's OBJ (the same formatted values, parsed the same way), with every twin pair
    reduced to its outward copy, flipped faces un-flipped and bit-identical positions merged
    (first-occurrence order, unreferenced vertices dropped). What it is, per model:

    * ``can``, ``mug``, ``bottle``, ``remote``, ``jar`` (:func:`model_names_closed`): the
      file's surface, closed and outward (overlapping parts stay overlapping: winding 2
      where a mug's handle pierces its body);
    * ``bowl``: the open shell as written (the file is single-sided already);
    * ``knife``: the blade sheet once (its +z-facing side; open) plus the closed handle;
    * ``camera``: the ~200 closed, outward, overlapping parts BEFORE damage: the polygons
      removed to make holes are present, the fins absent. Closed, but not the file's
      surface near the holes and fins.

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES`.

    Returns
    -------
    vertices : (V, 3) float64
        Model frame, unitless (unit-diagonal bounding box of the file around the origin).
    faces : (F, 3) int64
    """
    b = _built(name)
    return b.ref_vertices.copy(), b.ref_faces.copy()


def messy_open_model(seed: int = 0, single_sided: bool = False
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A camera-like messy ShapeNetCore.v2 model (the ``camera`` model for ``seed=0``).

    196 loose closed parts (boxes, cylinders, spheres, tori of many sizes; most
    overlapping), about a third of them stored two-sided (outward copy first, last or
    mixed, or only some polygons doubled; twins on the same, duplicated or per-face
    positions), 2 flipped polygons in each of 8 single-sided parts, 6 holes (one polygon
    removed from each of 6 single-sided parts) and 4 non-manifold fins (a quad hinged on an
    existing edge, which then has 3 faces): about 28,000-31,000 triangles as stored
    (29,050 for ``seed=0``). Not rejected by the double-sided test for ``seed=0``.

    Parameters
    ----------
    seed : int
        Seeds the placement of the small parts and every damage choice.
    single_sided : bool
        Return the undamaged single-sided ground truth instead (see :func:`reference_mesh`:
        closed, outward, overlapping parts).

    Returns
    -------
    vertices : (V, 3) float64
        Unitless, normalised to a unit-diagonal bounding box around the origin; exactly what
        ``parse_obj`` returns for the model's OBJ text (positions duplicated per token kept).
    faces : (F, 3) int64
    """
    if seed == 0:
        b = _built("camera")
    else:
        b = _build_obj(_camera_parts(_camera_rng(seed)))
    if single_sided:
        return b.ref_vertices.copy(), b.ref_faces.copy()
    return b.vertices.copy(), b.faces.copy()


_MTL = "".join(f"newmtl material_{k}\nKd {kd}\n" for k, kd in
               enumerate(("0.6 0.6 0.6", "0.4 0.4 0.7", "0.2 0.2 0.2", "0.7 0.5 0.3")))


def write_shapenet_models(shapenet_root, names: tuple[str, ...] | None = None
                          ) -> dict[str, SyntheticModel]:
    """Write the synthetic ShapeNet models (OBJ, MTL and, for some, ObMan's pkl cache).

    Layout: ``<shapenet_root>/<synset>/<model id>/models/model_normalized.{obj,mtl}[,pkl]``.
    The cache holds what ObMan's trimesh-based ``shapenet_cache.py`` stores:
    ``{'vertices': float32 (V, 3), 'faces': int64 (F, 3)}``, positions merged, twin faces
    kept.

    Parameters
    ----------
    shapenet_root : str or os.PathLike
    names : tuple of str, optional
        Default all of :data:`MODEL_NAMES`.

    Returns
    -------
    dict
        name -> :class:`SyntheticModel`.
    """
    return {k: v[0] for k, v in _write_models(Path(shapenet_root), names).items()}


def _write_models(shapenet_root: Path, names=None
                  ) -> dict[str, tuple[SyntheticModel, np.ndarray, np.ndarray]]:
    """Write the models; name -> (info, vertices, faces) as the reader will load them."""
    out = {}
    for name in names or MODEL_NAMES:
        spec = _MODELS[name]
        b = _built(name)
        class_id = OBMAN_SYNSETS[spec.synset]
        mid = _model_id(name)
        folder = shapenet_root / class_id / mid / "models"
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(folder / "model_normalized.obj", b.text.encode())
        atomic_write(folder / "model_normalized.mtl", _MTL.encode())
        v, f = b.vertices, b.faces
        if spec.cache:
            v, f = merge_positions(v, f)
            v = v.astype(np.float32)
            blob = pickle.dumps({"vertices": v, "faces": f}, protocol=3)
            atomic_write(folder / "model_normalized.pkl", blob)
            v = v.astype(np.float64)
        else:
            stale = folder / "model_normalized.pkl"
            if stale.exists():
                stale.unlink()
        m = SyntheticModel(name, class_id, mid, len(v), len(f), spec.closed, spec.cache,
                           spec.expected_rejected, doubling=spec.doubling,
                           twin_faces=b.twin_faces, flipped_faces=b.flipped_faces,
                           parts=b.parts, reference_closed=spec.reference_closed)
        out[name] = (m, v, f)
    return out


# ============================================================================ pickling
def _reconstruct_function():
    return np.ndarray.__reduce__(np.zeros(1))[0]


def _scalar_function():
    return np.float64(0).__reduce__()[0]


class _LegacyNumpyPickler(pickle._Pickler):
    """Pure-python pickler naming numpy's reconstruction functions like numpy 1.x did
    (``numpy.core.multiarray._reconstruct``), as in the released meta files."""

    _NAMES = {id(_reconstruct_function()): ("numpy.core.multiarray", "_reconstruct"),
              id(_scalar_function()): ("numpy.core.multiarray", "scalar")}

    def save_global(self, obj, name=None):
        target = self._NAMES.get(id(obj))
        if target is None:
            return super().save_global(obj, name)
        module, qual = target
        self.write(pickle.GLOBAL + module.encode() + b"\n" + qual.encode() + b"\n")
        self.memoize(obj)


def meta_pickle_bytes(meta: dict) -> bytes:
    """Pickle a meta dict like the released files (protocol 3, numpy 1.x global names)."""
    buf = io.BytesIO()
    _LegacyNumpyPickler(buf, protocol=3).dump(meta)
    return buf.getvalue()


# ============================================================================ rendering
def _project(points_cv):
    z = points_cv[:, 2]
    uv = points_cv[:, :2] / z[:, None] * OBMAN_INTRINSICS[0, 0] + OBMAN_INTRINSICS[:2, 2]
    return uv, z


def _splat(layers):
    """Z-buffered 2 x 2 dot rendering. layers: [(points_cv (N,3), label (N,) uint8)].

    Returns label image (H, W) uint8 (0 background) and depth (H, W) float64 (inf bg).
    """
    pts = np.concatenate([p for p, _ in layers])
    lab = np.concatenate([lb for _, lb in layers])
    uv, z = _project(pts)
    ui = np.floor(uv).astype(np.int64)
    offs = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
    ui = (ui[:, None, :] + offs[None]).reshape(-1, 2)
    z = np.repeat(z, 4)
    lab = np.repeat(lab, 4)
    ok = ((ui[:, 0] >= 0) & (ui[:, 0] < IMAGE_SIZE) & (ui[:, 1] >= 0) & (ui[:, 1] < IMAGE_SIZE)
          & (z > 0))
    pix = ui[ok, 1] * IMAGE_SIZE + ui[ok, 0]
    z, lab = z[ok], lab[ok]
    order = np.lexsort((z, pix))  # by pixel, nearest first
    pix, z, lab = pix[order], z[order], lab[order]
    first = np.ones(len(pix), bool)
    first[1:] = pix[1:] != pix[:-1]
    label = np.zeros(IMAGE_SIZE * IMAGE_SIZE, np.uint8)
    depth = np.full(IMAGE_SIZE * IMAGE_SIZE, np.inf)
    label[pix[first]] = lab[first]
    depth[pix[first]] = z[first]
    return label.reshape(IMAGE_SIZE, IMAGE_SIZE), depth.reshape(IMAGE_SIZE, IMAGE_SIZE)


def _encode_depth(depth):
    """ObMan's 8-bit depth: background 0, valid 1..255 near -> far; returns (img, min, max)."""
    valid = np.isfinite(depth)
    img = np.zeros(depth.shape, np.uint8)
    if not valid.any():
        return img, 0.0, 0.0
    dmin, dmax = float(depth[valid].min()), float(depth[valid].max())
    span = dmax - dmin if dmax > dmin else 1.0
    img[valid] = np.round(254.0 * (depth[valid] - dmin) / span + 1.0).astype(np.uint8)
    return img, dmin, dmax


_COLOURS = {0: (0, 0, 0), SEGM_HAND_BASE: (224, 172, 140), SEGM_HAND_FINGERS: (236, 188, 160),
            SEGM_OBJECT: (70, 110, 200)}


def _rgb(label, background):
    img = background.copy()
    for value, colour in _COLOURS.items():
        if value:
            img[label == value] = colour
    return img


def _jpeg(arr) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr, "RGB").save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def _png_cv2_order(channels) -> bytes:
    """3-channel PNG whose cv2 (BGR) channel order is `channels` (so PIL/RGB is reversed)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.stack(channels[::-1], axis=2), "RGB").save(buf, format="PNG")
    return buf.getvalue()


# ============================================================================ hands
@functools.lru_cache(maxsize=4)
def _hand_assets(mano_root: str):
    from ..mano import close_wrist, load_mano

    model = load_mano(mano_root, side="right")
    faces = close_wrist(model.faces)
    # vertex segm label: palm (skinned mostly to the wrist) 22, fingers 24
    vlabel = np.where(np.argmax(model.weights, axis=1) == 0, SEGM_HAND_BASE,
                      SEGM_HAND_FINGERS).astype(np.uint8)
    return model, faces, vlabel


@functools.lru_cache(maxsize=16)
def _object_sdf(name: str):
    """Ground-truth SDF of a model for placement: its single-sided :func:`reference_mesh`
    (a signing engine that is fooled by twin faces must not move the objects)."""
    from ..geometry.signed import MeshSDF

    return MeshSDF(*reference_mesh(name), name=f"synthetic object {name} (reference)")


def _place_object(hand_v, hand_sdf, obj_sdf, obj_v, s, R, p0, n, rng):
    """Slide the object (scale s, rotation R) along n from p0 until the gap is 0-3 mm.

    Returns (centre (3,), gap float in metres).
    """
    sub = obj_v if len(obj_v) <= 2000 else obj_v[rng.choice(len(obj_v), 2000, replace=False)]
    sub_posed = s * sub @ R.T

    def gap(d):
        c = p0 + d * n
        g_obj = s * obj_sdf.query(((hand_v - c) @ R) / s).distance.min()
        g_hand = hand_sdf.query(sub_posed + c).distance.min()
        return float(min(g_obj, g_hand))

    lo, hi = 0.0, s + 0.05
    g_lo = gap(lo)
    while g_lo > CONTACT_TARGET and lo > -2 * s:  # start must penetrate
        lo -= 0.25 * s
        g_lo = gap(lo)
    g = g_lo
    d = lo
    for _ in range(40):
        d = 0.5 * (lo + hi)
        g = gap(d)
        if CONTACT_WINDOW[0] < g < CONTACT_WINDOW[1] and abs(g - CONTACT_TARGET) < 0.75e-3:
            break
        if g < CONTACT_TARGET:
            lo = d
        else:
            hi = d
    return p0 + d * n, g


# ============================================================================ main
def write_synthetic_obman(root, n_samples: int = 20, split: str = "train", seed: int = 0,
                          mano_root=None, id_gap_every: int = 3, with_images: bool = True,
                          models: tuple[str, ...] | None = None) -> SyntheticObMan:
    """Write a small synthetic ObMan tree (see the module docstring for the layout).

    Parameters
    ----------
    root : str or os.PathLike
        Output folder (created); ``mano/``, ``shapenet/`` and ``obman/`` go under it.
    n_samples : int
        Number of samples written (ids have gaps, so the largest id is larger).
    split : {"train", "val", "test"}
    seed : int
        Seeds poses, objects, scales and lighting; the output is a function of it.
    mano_root : str or os.PathLike, optional
        Existing MANO folder/file to use; default: the synthetic stand-in written to
        ``root/mano``.
    id_gap_every : int
        Frame index ``k`` is skipped when ``(k + 1) % id_gap_every == 0`` (0 = no gaps),
        like frames ObMan's renderer rejected.
    with_images : bool
        Write rgb/rgb_hand/rgb_obj/segm/depth (False: meta only, faster).
    models : tuple of str, optional
        Subset of :data:`MODEL_NAMES` to cycle through (default all), in that order.

    Returns
    -------
    SyntheticObMan
    """
    from ..geometry.signed import MeshSDF
    from ..mano import mano_forward, pca_to_axisang, rodrigues, rotmat_to_axisang

    if split not in ("train", "val", "test"):
        raise ValueError(f"split must be train|val|test, got {split!r}")
    if n_samples < 0:
        raise ValueError("n_samples must be >= 0")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    if mano_root is None:
        from .mano import write_synthetic_mano

        mano_root = root / "mano"
        if not (mano_root / "MANO_RIGHT.pkl").is_file():
            write_synthetic_mano(mano_root, chumpy_format=True)
    mano_root = Path(mano_root)
    shapenet_root = root / "shapenet"
    obman_root = root / "obman"
    written = _write_models(shapenet_root)
    names = tuple(models) if models else MODEL_NAMES
    for nm in names:
        if nm not in written:
            raise ValueError(f"unknown synthetic model {nm!r}; choose from {MODEL_NAMES}")

    split_dir = obman_root / split
    subdirs = ("meta",) + (("rgb", "rgb_hand", "rgb_obj", "segm", "depth") if with_images else ())
    for sub in subdirs:
        (split_dir / sub).mkdir(parents=True, exist_ok=True)

    model, hand_faces, vlabel = _hand_assets(str(mano_root))
    result = SyntheticObMan(root, obman_root, shapenet_root, mano_root, split, [],
                            models={k: v[0] for k, v in written.items()})

    frame = 0
    for i in range(n_samples):
        if id_gap_every and id_gap_every > 0:
            while (frame + 1) % id_gap_every == 0:
                frame += 1
        sid = f"{frame:08d}"
        frame += 1
        mname = names[i % len(names)]
        minfo, rest_v, rest_f = written[mname]
        srng = np.random.Generator(np.random.PCG64([seed, int(sid)]))

        # ---- hand, OpenCV camera frame
        pca = srng.normal(0.0, 0.6, 45)
        R_g = Rotation.random(rng=srng).as_matrix()
        grot = rotmat_to_axisang(R_g)
        out = mano_forward(model, np.concatenate([grot, pca]), flat_hand_mean=True)
        z = float(srng.uniform(0.5, 0.8))
        t_cv = np.array([0.0, 0.0, z]) - out.joints[9]
        hand_v = out.vertices + t_cv
        hand_j = out.joints + t_cv

        # ---- object
        s = float(srng.uniform(0.08, 0.2))
        R_o = Rotation.random(rng=srng).as_matrix()
        p0 = hand_j[[0, 5, 9, 13, 17]].mean(axis=0)
        n = rodrigues(grot) @ np.array([0.0, -1.0, 0.0])  # palm normal (back of hand is +y)
        hand_sdf = MeshSDF(hand_v, hand_faces, name="synthetic hand")
        obj_sdf = _object_sdf(mname)
        c, g = _place_object(hand_v, hand_sdf, obj_sdf, rest_v, s, R_o, p0, n, srng)
        A_cv = np.eye(4)
        A_cv[:3, :3] = s * R_o
        A_cv[:3, 3] = c
        affine = (CAM_EXTR4 @ A_cv).astype(np.float32)
        obj_v = rest_v @ A_cv[:3, :3].T + c

        # ---- images
        meta_depth = {}
        vis_ratio = 1.0
        if with_images:
            from ..geometry.sampling import sample_surface

            hp, htri = sample_surface(hand_v, hand_faces, 3000, srng)
            hlab = vlabel[hand_faces[htri, 0]]
            op, _ = sample_surface(obj_v, rest_f, 3000, srng)
            olab = np.full(len(op), SEGM_OBJECT, np.uint8)
            hand_layer = (np.concatenate([hand_v, hp]), np.concatenate([vlabel, hlab]))
            obj_layer = (op, olab)
            full_l, full_d = _splat([hand_layer, obj_layer])
            hand_l, hand_d = _splat([hand_layer])
            obj_l, obj_d = _splat([obj_layer])
            yy = np.linspace(0, 1, IMAGE_SIZE)[:, None]
            base = srng.integers(40, 200, size=3)
            bg = np.clip(base[None, None, :] * (0.6 + 0.4 * yy[..., None]), 0, 255)
            bg = np.broadcast_to(bg, (IMAGE_SIZE, IMAGE_SIZE, 3)).astype(np.uint8)
            d_full, fmin, fmax = _encode_depth(full_d)
            d_hand, hmin, hmax = _encode_depth(hand_d)
            d_obj, omin, omax = _encode_depth(obj_d)
            n_obj = int((obj_l == SEGM_OBJECT).sum())
            vis_ratio = float((full_l == SEGM_OBJECT).sum() / n_obj) if n_obj else 0.0
            # ObMan's key swap: *_min holds the true max and *_max the true min
            meta_depth = {"depth_min": fmax, "depth_max": fmin, "hand_depth_min": hmax,
                          "hand_depth_max": hmin, "obj_depth_min": omax, "obj_depth_max": omin}
            files = {
                "rgb": _jpeg(_rgb(full_l, bg)),
                "rgb_hand": _jpeg(_rgb(hand_l, bg)),
                "rgb_obj": _jpeg(_rgb(obj_l, bg)),
            }
            for sub, data in files.items():
                atomic_write(split_dir / sub / f"{sid}.jpg", data)
            atomic_write(split_dir / "segm" / f"{sid}.png",
                          _png_cv2_order([full_l, hand_l, obj_l]))
            atomic_write(split_dir / "depth" / f"{sid}.png",
                          _png_cv2_order([d_full, d_hand, d_obj]))
        else:
            zs = np.concatenate([hand_v[:, 2], obj_v[:, 2]])
            meta_depth = {"depth_min": float(zs.max()), "depth_max": float(zs.min()),
                          "hand_depth_min": float(hand_v[:, 2].max()),
                          "hand_depth_max": float(hand_v[:, 2].min()),
                          "obj_depth_min": float(obj_v[:, 2].max()),
                          "obj_depth_max": float(obj_v[:, 2].min())}

        # ---- meta (Blender frame, real key set and types)
        coords_2d = ((hand_j[:, :2] / hand_j[:, 2:]) * OBMAN_INTRINSICS[0, 0]
                     + OBMAN_INTRINSICS[:2, 2])
        art = pca_to_axisang(model, np.concatenate([np.zeros(3), pca]), flat_hand_mean=True)[3:]
        R_obj_hand = R_o.T @ R_g  # [synthetic] "GraspIt" frame = the object's model frame
        hand_trans = R_o.T @ (t_cv - c) / s
        pose156 = np.zeros(156, np.float32)
        pose156[111:] = pca.astype(np.float32)
        class_id, model_id = minfo.class_id, minfo.model_id
        meta = {
            "side": "right",
            "coords_3d": (hand_j @ CAM_EXTR.T).astype(np.float32),
            "coords_2d": coords_2d.astype(np.float32),
            "verts_3d": (hand_v @ CAM_EXTR.T).astype(np.float32),
            "affine_transform": affine,
            "obj_path": (f"{STORED_SHAPENET_PREFIX}/{class_id}/{model_id}"
                         "/models/model_normalized.obj"),
            "obj_scale": s,
            "class_id": class_id,
            "sample_id": model_id,
            "pca_pose": pca.astype(np.float64),
            "hand_pose": [float(x) for x in np.concatenate([rotmat_to_axisang(R_obj_hand), art])],
            "hand_global_rot": [float(x) for x in rotmat_to_axisang(R_obj_hand)],
            "hand_trans": [float(x) for x in hand_trans],
            "grasp_quality": float(srng.uniform(0.0, 0.3)),
            "grasp_epsilon": float(srng.uniform(0.0, 0.2)),
            "grasp_volume": float(srng.uniform(0.0, 0.5)),
            "z": z,
            "trans": (CAM_EXTR @ t_cv).astype(np.float32),
            "pose": pose156,
            "shape": np.zeros(10, np.float32),
            "mano_pose": pca.astype(np.float32),
            **meta_depth,
            "bg_path": f"/sequoia/data2/dataset/lsun/synthetic/{int(sid) % 97:05d}.jpg",
            "sh_coeffs": srng.normal(0.0, 0.3, 9).astype(np.float64),
            "body_tex": f"/sequoia/data2/dataset/surreal/textures/synthetic_{int(sid) % 7}.jpg",
            "obj_visibility_ratio": vis_ratio,
        }
        if i % 2 == 1:
            meta["obj_texture"] = f"/sequoia/data2/dataset/textures/synthetic_{i % 5}.jpg"
        atomic_write(split_dir / "meta" / f"{sid}.pkl", meta_pickle_bytes(meta))
        result.ids.append(sid)
        result.samples[sid] = SyntheticSample(sid, mname, class_id, model_id,
                                              minfo.expected_rejected, s, g)
        logger.debug("synthetic ObMan %s/%s: %s, scale %.3f m, gap %.2f mm", split, sid,
                     mname, s, g * 1e3)
    return result


__all__ = ["write_synthetic_obman", "write_shapenet_models", "SyntheticObMan", "SyntheticSample",
           "SyntheticModel", "MODEL_NAMES", "model_names_closed", "shapenet_obj_text",
           "reference_mesh", "messy_open_model", "doubled", "meta_pickle_bytes"]
