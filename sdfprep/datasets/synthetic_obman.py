"""A synthetic, licence-free ObMan tree (plus ShapeNet-like models and a MANO stand-in).

Used by the tests, the demo and benchmarks. :func:`write_synthetic_obman` writes::

    <root>/mano/MANO_{RIGHT,LEFT}.pkl                   sdfprep.mano.synthetic (chumpy format)
    <root>/shapenet/<synset>/<model>/models/model_normalized.{obj,mtl}[,pkl]
    <root>/obman/<split>/{rgb,rgb_hand,rgb_obj}/<id>.jpg  256 x 256 JPEG
    <root>/obman/<split>/{segm,depth}/<id>.png          3-channel, cv2 channel order
    <root>/obman/<split>/meta/<id>.pkl                  pickle protocol 3, real key set/types

Objects (ShapeNet-like OBJ text: ``mtllib``, ``o``/``g`` groups, ``usemtl``, ``v``, ``vt``,
``vn``, ``f a/b/c`` tokens, some quads; normalised to a unit-diagonal box at the origin):

========  ==========  ==================================================================
name      synset      what it exercises
========  ==========  ==================================================================
can       02946921    closed single part (revolved cylinder, quads); with the pkl cache
mug       03797390    closed multi-part: body + a torus handle piercing the body wall
bowl      02880940    OPEN zero-thickness hemisphere shell: the double-sided test rejects
bottle    02876657    revolved profile, every triangle with its own 3 vertices: > 32,767
                      vertices (the int16 pitfall of ObMan's official reader)
remote    04074963    closed box written as quads; with the pkl cache
========  ==========  ==================================================================

Hands: the synthetic right MANO model posed with a random small ``pca_pose``
(``flat_hand_mean=True``) and a random global rotation, its middle-finger MCP (joint 9)
placed ``z`` in [0.5, 0.8] m in front of the camera (as ObMan centres SMPL+H joint 40),
stored in the Blender frame (``diag(1, -1, -1)`` of the OpenCV frame) as float32.
Objects are scaled to ``obj_scale`` m diagonal, randomly rotated and slid along the palm
normal until the hand-object gap (signed distances both ways) is 0-3 mm.

Deterministic given the seed (same bytes of every meta pickle).
"""

from __future__ import annotations

import functools
import hashlib
import io
import logging
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._synthetic import random_rotation
from .obman import CAM_EXTR, CAM_EXTR4, OBMAN_INTRINSICS, STORED_SHAPENET_PREFIX, ObManConfig
from .shapenet import OBMAN_SYNSETS, parse_obj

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
    n_vertices: int  # as parsed from the OBJ (= the pkl cache's, when written)
    n_faces: int  # triangles
    closed: bool
    has_cache: bool
    expected_rejected: bool  # by the double-sided (non-watertight) test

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


# ============================================================================ geometry
def _revolve(profile, n_seg):
    """Surface of revolution about +y. profile: (r, y) pairs bottom -> top; r == 0 is a pole.

    Returns vertices (V, 3) and polygons (quads between rings, triangles at poles), with
    a consistent orientation (outward for a profile running bottom -> top on the +r side).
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
    for a, b in zip(rings[:-1], rings[1:]):
        for j in range(n_seg):
            j1 = (j + 1) % n_seg
            if len(a) == 1:
                polys.append((a[0], b[j], b[j1]))
            elif len(b) == 1:
                polys.append((a[j], b[0], a[j1]))
            else:
                polys.append((a[j], b[j], b[j1], a[j1]))
    return np.array(verts, dtype=np.float64), polys


def _torus(major, minor, n_u, n_v, centre):
    """Closed torus in the x-y plane (axis z) about `centre`, quads."""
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


def _box(extents):
    hx, hy, hz = np.asarray(extents) / 2.0
    verts = np.array([[sx * hx, sy * hy, sz * hz]
                      for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    # corner index = 4*(sx>0) + 2*(sy>0) + (sz>0); quads with outward normals
    polys = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return verts, polys


def _triangulate(polys):
    tris = []
    for p in polys:
        if len(p) == 3:
            tris.append(p)
        else:
            tris.append((p[0], p[1], p[2]))
            tris.append((p[2], p[3], p[0]))
    return np.array(tris, dtype=np.int64)


def _signed_volume(v, tris):
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _orient(v, polys):
    """Flip all polygons if the (closed) part has negative volume."""
    if _signed_volume(v, _triangulate(polys)) < 0:
        return [tuple(reversed(p)) for p in polys]
    return polys


def _model_parts(name):
    """Parts [(group name, vertices, polygons)] of a named model, before normalisation."""
    if name == "can":
        v, p = _revolve([(0.0, -0.6), (0.33, -0.6), (0.33, -0.2), (0.33, 0.2), (0.33, 0.6),
                         (0.0, 0.6)], 32)
        return [("can", v, _orient(v, p))]
    if name == "mug":
        bv, bp = _revolve([(0.0, -0.5), (0.4, -0.5), (0.4, 0.0), (0.4, 0.5), (0.0, 0.5)], 32)
        hv, hp = _torus(0.27, 0.06, 24, 10, centre=(0.52, 0.0, 0.0))
        return [("body", bv, _orient(bv, bp)), ("handle", hv, _orient(hv, hp))]
    if name == "bowl":
        k = 8  # rings from the bottom pole to the rim
        th = np.linspace(0.0, np.pi / 2, k + 1)
        prof = [(float(np.sin(t)), float(-np.cos(t))) for t in th]
        prof[0] = (0.0, -1.0)
        v, p = _revolve(prof, 32)  # open at the rim (y = 0): zero thickness
        return [("bowl", v, p)]
    if name == "bottle":
        t = np.linspace(0.0, 1.0, 58)
        y = -0.5 + t
        r = np.where(y < 0.15, 0.18, 0.18 - 0.11 * np.clip((y - 0.15) / 0.15, 0, 1))
        r = r * (1.0 - 0.05 * np.cos(12 * np.pi * t))
        prof = [(0.0, -0.5)] + [(float(a), float(b)) for a, b in zip(r, y)] + [(0.0, 0.5)]
        v, p = _revolve(prof, 96)
        p = _orient(v, p)
        tris = _triangulate(p)  # every triangle with its own 3 vertices
        return [("bottle", v[tris.reshape(-1)], [tuple(range(3 * i, 3 * i + 3))
                                                  for i in range(len(tris))])]
    if name == "remote":
        v, p = _box((0.2, 0.08, 1.0))
        return [("remote", v, _orient(v, p))]
    raise KeyError(name)


#: name -> (synset name, pkl cache?, closed?)
_MODELS = {
    "can": ("can", True, True),
    "mug": ("mug", False, True),
    "bowl": ("bowl", False, False),
    "bottle": ("bottle", False, True),
    "remote": ("remote", True, True),
}
MODEL_NAMES = tuple(_MODELS)


def _model_id(name: str) -> str:
    return hashlib.md5(f"sdfprep-synthetic-shapenet-{name}".encode()).hexdigest()


def _fmt(x: float) -> str:
    s = f"{x:.6f}"
    return "0.000000" if s == "-0.000000" else s


def shapenet_obj_text(name: str) -> str:
    """OBJ text of a named synthetic model, written like ShapeNetCore.v2's files."""
    parts = _model_parts(name)
    allv = np.concatenate([p[1] for p in parts])
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    lines = ["# synthetic ShapeNet-like model (sdfprep, licence-free)",
             "mtllib model_normalized.mtl"]
    offset = 0
    for k, (group, v, polys) in enumerate(parts):
        vn = (v - centre) / diag
        nrm = vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
        lines += [f"o {group}", f"g {group}", f"usemtl material_{k}"]
        lines += [f"v {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in vn]
        lines += [f"vt {_fmt(0.5 + a)} {_fmt(0.5 + b)}" for a, b, _ in vn]
        lines += [f"vn {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in nrm]
        for p in polys:
            lines.append("f " + " ".join(f"{i + 1 + offset}/{i + 1 + offset}/{i + 1 + offset}"
                                         for i in p))
        offset += len(v)
    return "\n".join(lines) + "\n"


_MTL = "newmtl material_0\nKd 0.6 0.6 0.6\nnewmtl material_1\nKd 0.4 0.4 0.7\n"


def _write_models(shapenet_root: Path) -> dict[str, tuple[SyntheticModel, np.ndarray, np.ndarray]]:
    out = {}
    for name, (synset_name, cache, closed) in _MODELS.items():
        class_id = OBMAN_SYNSETS[synset_name]
        mid = _model_id(name)
        folder = shapenet_root / class_id / mid / "models"
        folder.mkdir(parents=True, exist_ok=True)
        obj = folder / "model_normalized.obj"
        _atomic_write(obj, shapenet_obj_text(name).encode())
        _atomic_write(folder / "model_normalized.mtl", _MTL.encode())
        v, f = parse_obj(str(obj), f"synthetic {name}")
        if cache:  # what ObMan's shapenet_cache.py stores: float32 vertices, int faces
            blob = pickle.dumps({"vertices": v.astype(np.float32), "faces": f.astype(np.int64)},
                                protocol=3)
            _atomic_write(folder / "model_normalized.pkl", blob)
            v = v.astype(np.float32).astype(np.float64)
        else:
            stale = folder / "model_normalized.pkl"
            if stale.exists():
                stale.unlink()
        m = SyntheticModel(name, class_id, mid, len(v), len(f), closed, cache, not closed)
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


def _atomic_write(path: Path, data: bytes):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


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
    ok = (ui[:, 0] >= 0) & (ui[:, 0] < IMAGE_SIZE) & (ui[:, 1] >= 0) & (ui[:, 1] < IMAGE_SIZE) & (z > 0)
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
def _object_sdf(key, v_bytes, f_bytes):
    from ..geometry.signed import MeshSDF

    v = np.frombuffer(v_bytes, np.float64).reshape(-1, 3)
    f = np.frombuffer(f_bytes, np.int64).reshape(-1, 3)
    return MeshSDF(v, f, name=f"synthetic object {key}")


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
        from ..mano.synthetic import write_synthetic_mano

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
        R_g = random_rotation(srng)
        grot = rotmat_to_axisang(R_g)
        out = mano_forward(model, np.concatenate([grot, pca]), flat_hand_mean=True)
        z = float(srng.uniform(0.5, 0.8))
        t_cv = np.array([0.0, 0.0, z]) - out.joints[9]
        hand_v = out.vertices + t_cv
        hand_j = out.joints + t_cv

        # ---- object
        s = float(srng.uniform(0.08, 0.2))
        R_o = random_rotation(srng)
        p0 = hand_j[[0, 5, 9, 13, 17]].mean(axis=0)
        n = rodrigues(grot) @ np.array([0.0, -1.0, 0.0])  # palm normal (back of hand is +y)
        hand_sdf = MeshSDF(hand_v, hand_faces, name="synthetic hand")
        obj_sdf = _object_sdf(mname, np.ascontiguousarray(rest_v).tobytes(),
                              np.ascontiguousarray(rest_f).tobytes())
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
                _atomic_write(split_dir / sub / f"{sid}.jpg", data)
            _atomic_write(split_dir / "segm" / f"{sid}.png",
                          _png_cv2_order([full_l, hand_l, obj_l]))
            _atomic_write(split_dir / "depth" / f"{sid}.png",
                          _png_cv2_order([d_full, d_hand, d_obj]))
        else:
            zs = np.concatenate([hand_v[:, 2], obj_v[:, 2]])
            meta_depth = {"depth_min": float(zs.max()), "depth_max": float(zs.min()),
                          "hand_depth_min": float(hand_v[:, 2].max()),
                          "hand_depth_max": float(hand_v[:, 2].min()),
                          "obj_depth_min": float(obj_v[:, 2].max()),
                          "obj_depth_max": float(obj_v[:, 2].min())}

        # ---- meta (Blender frame, real key set and types)
        coords_2d = (hand_j[:, :2] / hand_j[:, 2:]) * OBMAN_INTRINSICS[0, 0] + OBMAN_INTRINSICS[:2, 2]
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
            "obj_path": f"{STORED_SHAPENET_PREFIX}/{class_id}/{model_id}/models/model_normalized.obj",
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
        _atomic_write(split_dir / "meta" / f"{sid}.pkl", meta_pickle_bytes(meta))
        result.ids.append(sid)
        result.samples[sid] = SyntheticSample(sid, mname, class_id, model_id,
                                              minfo.expected_rejected, s, g)
        logger.debug("synthetic ObMan %s/%s: %s, scale %.3f m, gap %.2f mm", split, sid,
                     mname, s, g * 1e3)
    return result


__all__ = ["write_synthetic_obman", "SyntheticObMan", "SyntheticSample", "SyntheticModel",
           "MODEL_NAMES", "shapenet_obj_text", "meta_pickle_bytes"]
