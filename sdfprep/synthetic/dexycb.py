"""A synthetic, licence-free DexYCB tree with the official structure (tests, demos).

:func:`write_synthetic_dexycb` writes what the toolkit and
:class:`~sdfprep.datasets.DexYCBReader` read:

* the 10 real subject directories, each with 100 ``YYYYMMDD_HHMMSS`` sequence directories
  (fewer with ``subjects=`` / ``sequences=``, which breaks the official index on purpose);
* per sequence ``meta.yml`` with the real keys (``serials``, ``num_frames``, ``extrinsics``,
  ``ycb_ids``, ``ycb_grasp_ind``, ``mano_sides``, ``mano_calib``) and the 8 real serial
  directories with ``color_%06d.jpg`` (640 x 480), ``aligned_depth_to_color_%06d.png``
  (uint16 mm) and ``labels_%06d.npz`` (``seg``, ``pose_y``, ``pose_m``, ``joint_3d``,
  ``joint_2d``) for ``range(num_frames)``;
* ``calibration/intrinsics/<serial>_640x480.yml``, ``calibration/extrinsics_<id>/
  extrinsics.yml`` (with ``!!python/tuple`` tags, as the real file), and
  ``calibration/mano_<name>/mano.yml`` (betas; one per subject and side, same betas);
* ``models/<name>/textured_simple.obj`` + ``.mtl`` + ``texture_map.png``: convex prisms of a
  YCB object's rough size (boxes, 32-gon cylinders), metres, vertices duplicated along the
  texture seams (each cap and the side's first/last column) like the real files;
* the synthetic MANO model in ``<root>/mano`` (:func:`sdfprep.synthetic.mano.write_synthetic_mano`).

Each frame has a ground-truth *kind*:

``contact``
    hand built from ``pose_m`` (sdfprep MANO, ``flat_hand_mean=False``), object placed with
    one of its vertices 1-3 mm from a hand vertex (mesh and vertex distance = that gap);
``mesh_only``
    a face centre of the object 2-4 mm from the hand but every object vertex > 5 mm away:
    within 5 mm by the mesh-to-mesh rule, out of contact by the vertex rule;
``far``
    object 8-40 mm from the hand (both distances = the gap);
``invalid``
    ``pose_m`` all 0, ``joint_3d`` and ``joint_2d`` all -1.

The object always sits beyond a supporting plane of one of its faces that passes ``gap``
beyond the hand's extreme vertex in a random direction, so the distances are known exactly
without a distance query (:attr:`SyntheticDexYCB.pool` records them).

To stay small and fast (the full tree is 10 x 100 x 8 x 2 = 16,000 frames), one JPEG and
one PNG are written and hard-linked everywhere (copied if links fail), and label files are
shared (hard links) within a (subject, 5-trial block, side, kind).
"""

from __future__ import annotations

import io
import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..datasets.dexycb.splits import SERIALS, SUBJECTS, YCB_CLASSES

logger = logging.getLogger(__name__)

KINDS = ("contact", "mesh_only", "far", "invalid")
DEFAULT_KIND_PROBS = {"contact": 0.55, "mesh_only": 0.15, "far": 0.15, "invalid": 0.15}
_EXTRINSICS_ID = "20200702_151821"

#: Rough YCB object sizes (metres): ("box", (x, y, z)) or ("cyl", (radius, height)).
YCB_SHAPES: dict[str, tuple[str, tuple[float, ...]]] = {
    "002_master_chef_can": ("cyl", (0.051, 0.140)),
    "003_cracker_box": ("box", (0.060, 0.158, 0.210)),
    "004_sugar_box": ("box", (0.038, 0.089, 0.175)),
    "005_tomato_soup_can": ("cyl", (0.033, 0.101)),
    "006_mustard_bottle": ("box", (0.058, 0.095, 0.190)),
    "007_tuna_fish_can": ("cyl", (0.043, 0.033)),
    "008_pudding_box": ("box", (0.035, 0.110, 0.089)),
    "009_gelatin_box": ("box", (0.028, 0.085, 0.073)),
    "010_potted_meat_can": ("box", (0.050, 0.097, 0.082)),
    "011_banana": ("cyl", (0.018, 0.190)),
    "019_pitcher_base": ("cyl", (0.070, 0.240)),
    "021_bleach_cleanser": ("box", (0.065, 0.098, 0.250)),
    "024_bowl": ("cyl", (0.080, 0.055)),
    "025_mug": ("cyl", (0.040, 0.080)),
    "035_power_drill": ("box", (0.050, 0.180, 0.200)),
    "036_wood_block": ("box", (0.085, 0.085, 0.200)),
    "037_scissors": ("box", (0.012, 0.090, 0.200)),
    "040_large_marker": ("cyl", (0.009, 0.120)),
    "051_large_clamp": ("box", (0.030, 0.100, 0.170)),
    "052_extra_large_clamp": ("box", (0.035, 0.160, 0.200)),
    "061_foam_brick": ("box", (0.050, 0.075, 0.050)),
}
_CYL_SEGMENTS = 32


# ----------------------------------------------------------------------------- objects
@dataclass(frozen=True)
class PrismModel:
    """A convex prism (polygon in xy extruded along z), as written to textured_simple.obj.

    vertices : (V, 3) float64, metres, in the OBJ's ``v`` order (seam duplicates included)
    faces : (F, 3) int64, outward oriented
    uvs : (V, 2) float64
    polygon : (n, 2) float64, counter-clockwise
    height : float
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    polygon: np.ndarray
    height: float

    def side_face(self, k: int):
        """Outward normal (3,), centre (3,) and a corner vertex (3,) of side quad k
        (between polygon vertices k and k+1), model frame."""
        n = len(self.polygon)
        a, b = self.polygon[k], self.polygon[(k + 1) % n]
        e = b - a
        normal = np.array([e[1], -e[0], 0.0]) / np.linalg.norm(e)
        centre = np.array([(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, 0.0])
        corner = np.array([a[0], a[1], self.height / 2])
        return normal, centre, corner


def make_prism_model(name: str) -> PrismModel:
    """The YCB-like stand-in for ``name`` (see :data:`YCB_SHAPES`)."""
    kind, dims = YCB_SHAPES[name]
    if kind == "box":
        hx, hy, h = dims[0] / 2, dims[1] / 2, dims[2]
        poly = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    else:
        r, h = dims
        ang = 2 * np.pi * np.arange(_CYL_SEGMENTS) / _CYL_SEGMENTS
        poly = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    # positions exactly as the OBJ text stores them (8 decimals), so readers see these values
    poly = np.array([[float(f"{c:.8f}") for c in p] for p in poly])
    h = 2 * float(f"{h / 2:.8f}")
    n = len(poly)
    z0, z1 = -h / 2, h / 2
    verts, uvs, faces = [], [], []
    # side: two rows of n + 1 columns; column n repeats column 0's position (texture seam)
    for row, z in enumerate((z0, z1)):
        for c in range(n + 1):
            x, y = poly[c % n]
            verts.append((x, y, z))
            uvs.append((c / n, 0.5 + 0.5 * row))
    for c in range(n):
        b0, b1, t0, t1 = c, c + 1, n + 1 + c, n + 2 + c
        faces += [(b0, b1, t1), (b0, t1, t0)]
    # caps: their own copies of the ring vertices (seams), fan from the first vertex
    for z, up in ((z1, True), (z0, False)):
        base = len(verts)
        for c in range(n):
            x, y = poly[c]
            verts.append((x, y, z))
            uvs.append((0.25 + 0.2 * x / max(np.abs(poly).max(), 1e-9), 0.25 * (1 if up else 0)
                        + 0.2 * y / max(np.abs(poly).max(), 1e-9) + 0.25))
        for k in range(1, n - 1):
            faces.append((base, base + k, base + k + 1) if up else (base, base + k + 1, base + k))
    return PrismModel(name, np.array(verts, np.float64), np.array(faces, np.int64),
                      np.array(uvs, np.float64), poly, float(h))


def _obj_text(model: PrismModel) -> str:
    lines = ["# synthetic YCB-like model (sdfprep), metres", "mtllib textured_simple.obj.mtl"]
    lines += [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in model.vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in model.uvs]
    v = model.vertices
    normals = []
    for f in model.faces:
        nrm = np.cross(v[f[1]] - v[f[0]], v[f[2]] - v[f[0]])
        normals.append(nrm / np.linalg.norm(nrm))
    lines += [f"vn {a:.6f} {b:.6f} {c:.6f}" for a, b, c in normals]
    lines.append("usemtl material_0")
    for k, f in enumerate(model.faces):
        lines.append("f " + " ".join(f"{i + 1}/{i + 1}/{k + 1}" for i in f))
    return "\n".join(lines) + "\n"


_MTL = ("newmtl material_0\nKa 0.2 0.2 0.2\nKd 0.8 0.8 0.8\nKs 0.0 0.0 0.0\nNs 1.0\n"
        "map_Kd texture_map.png\n")


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True)
class SyntheticSequence:
    subject: str
    sequence: str
    seq_index: int
    block: int
    side: str
    num_frames: int
    ycb_ids: tuple[int, ...]
    ycb_grasp_ind: int
    mano_calib: str


@dataclass(frozen=True)
class PoolEntry:
    """One distinct label file and its ground truth (metres; NaN for invalid frames)."""

    kind: str
    mesh_distance: float
    vertex_distance: float
    path: str  # the first file written; the others are hard links/copies


@dataclass
class SyntheticDexYCB:
    """What :func:`write_synthetic_dexycb` wrote, with per-frame ground truth.

    Attributes
    ----------
    root : Path
        The DexYCB root.
    mano_root : Path
        ``root / "mano"`` with MANO_RIGHT.pkl / MANO_LEFT.pkl (synthetic).
    subjects : tuple of str
        Subject directories written.
    sequences : dict subject -> list of str
        Sorted sequence directory names.
    seq_info : dict (subject, sequence) -> SyntheticSequence
    frame_pool : dict (subject, sequence, serial, frame) -> pool key
    pool : dict pool key -> PoolEntry
    betas : dict subject -> (10,) float64
    full : bool
        True when the official structure (10 x 100) was written.
    """

    root: Path
    mano_root: Path
    subjects: tuple[str, ...]
    sequences: dict[str, list[str]]
    seq_info: dict[tuple[str, str], SyntheticSequence]
    frame_pool: dict[tuple[str, str, str, int], tuple]
    pool: dict[tuple, PoolEntry]
    betas: dict[str, np.ndarray]
    full: bool
    models: dict[str, PrismModel] = field(default_factory=dict)

    def entry(self, subject: str, sequence: str, serial: str, frame: int) -> PoolEntry:
        return self.pool[self.frame_pool[(subject, sequence, serial, int(frame))]]

    def kind(self, subject: str, sequence: str, serial: str, frame: int) -> str:
        return self.entry(subject, sequence, serial, frame).kind

    def expected_counts(self, keys, sides=("right",), contact_rule="mesh",
                        threshold: float = 0.005) -> dict:
        """Ground-truth filter chain for samples ``keys`` = iterable of
        (subject, sequence, serial, frame): raw, after_side, after_valid, after_contact."""
        raw = side = valid = contact = 0
        for key in keys:
            raw += 1
            if self.seq_info[(key[0], key[1])].side not in sides:
                continue
            side += 1
            e = self.entry(*key)
            if e.kind == "invalid":
                continue
            valid += 1
            d = e.mesh_distance if contact_rule == "mesh" else e.vertex_distance
            if d <= threshold:
                contact += 1
        return {"raw": raw, "after_side": side, "after_valid": valid, "after_contact": contact}


# ----------------------------------------------------------------------------- helpers
def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def _place_object(rng, hand_v: np.ndarray, model: PrismModel, kind: str):
    """(R, t, mesh_distance, vertex_distance) placing the object by a supporting plane."""
    from scipy.spatial import cKDTree

    tree = cKDTree(hand_v)
    n_sides = len(model.polygon)
    for _ in range(200):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = hand_v[int(np.argmax(hand_v @ d))]
        k = int(rng.integers(n_sides))
        normal, centre, corner = model.side_face(k)
        # the shortest rotation taking the face normal to -d (align_vectors with one pair),
        # then a random spin about d
        spin = Rotation.from_rotvec(rng.uniform(0, 2 * np.pi) * d)
        taking = Rotation.align_vectors([-d], [normal])[0]
        R = (spin * taking).as_matrix()
        if kind == "contact":
            gap, anchor = rng.uniform(0.001, 0.003), corner
        elif kind == "mesh_only":
            gap, anchor = rng.uniform(0.002, 0.004), centre
        else:
            gap, anchor = rng.uniform(0.008, 0.040), corner
        t = p + gap * d - R @ anchor
        ov = model.vertices @ R.T + t
        # plane separation holds by construction (the face is a supporting plane)
        assert np.all((ov - p) @ d >= gap - 1e-9)
        vd = float(tree.query(ov)[0].min())
        if kind == "mesh_only":
            if vd <= 0.0065:  # keep a margin from the 5 mm threshold
                continue
            return R, t, float(gap), vd
        if abs(vd - gap) > 1e-9:
            raise RuntimeError("synthetic DexYCB: vertex distance differs from the gap")
        return R, t, float(gap), float(gap)
    raise RuntimeError(f"synthetic DexYCB: could not place {model.name} ({kind})")


def _color_jpeg() -> bytes:
    from PIL import Image

    x = np.linspace(0, 255, 640)
    y = np.linspace(0, 255, 480)
    img = np.empty((480, 640, 3), np.uint8)
    img[..., 0] = np.round(x)[None, :]
    img[..., 1] = np.round(y)[:, None]
    img[..., 2] = 128
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=95)
    return buf.getvalue()


def _depth_png() -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((480, 640), 700, np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


def _intrinsics(k: int) -> dict:
    return {"color": {"fx": 613.0762 + 2.5 * k, "fy": 611.999 + 2.1 * k,
                      "ppx": 313.028 + 1.7 * k, "ppy": 245.0087 - 1.3 * k},
            "depth": {"fx": 385.5 + k, "fy": 385.5 + k, "ppx": 320.1, "ppy": 239.8}}


def _resolve_subjects(subjects) -> list[str]:
    if subjects is None:
        return list(SUBJECTS)
    if isinstance(subjects, int):
        if not 1 <= subjects <= len(SUBJECTS):
            raise ValueError(f"subjects must be 1..{len(SUBJECTS)}, got {subjects}")
        return list(SUBJECTS[:subjects])
    out = []
    for s in subjects:
        out.append(SUBJECTS[s] if isinstance(s, (int, np.integer)) else str(s))
        if out[-1] not in SUBJECTS:
            raise ValueError(f"unknown DexYCB subject {s!r}")
    return out


# ----------------------------------------------------------------------------- writer
def write_synthetic_dexycb(root, frames_per_sequence: int = 2, seed: int = 0, *,
                           subjects: int | Sequence | None = None, sequences: int = 100,
                           extra_frames: int = 0, left_fraction: float = 0.2,
                           kind_probs: dict | None = None) -> SyntheticDexYCB:
    """Write a synthetic DexYCB tree (see the module doc).

    Parameters
    ----------
    root : path
        Created if missing; must not already hold a DexYCB tree.
    frames_per_sequence : int
        Frames of each sequence (>= 1).
    seed : int
        Everything is deterministic given the arguments.
    subjects : int or sequence, optional
        Only the first n subjects, or these names / indices (default all 10).
    sequences : int
        Sequence directories per subject (default 100, the official count).
    extra_frames : int
        Each sequence gets ``frames_per_sequence + U{0..extra_frames}`` frames (different
        lengths exercise the index arithmetic).
    left_fraction : float
        Probability that a 5-trial block is recorded with the left hand.
    kind_probs : dict, optional
        Probabilities of the frame kinds (default :data:`DEFAULT_KIND_PROBS`).

    Returns
    -------
    SyntheticDexYCB
    """
    import yaml

    from ..mano import load_mano, mano_forward
    from .mano import write_synthetic_mano

    if frames_per_sequence < 1 or extra_frames < 0:
        raise ValueError("frames_per_sequence must be >= 1 and extra_frames >= 0")
    if not 1 <= sequences <= 100:
        raise ValueError(f"sequences must be 1..100, got {sequences}")
    probs = dict(DEFAULT_KIND_PROBS if kind_probs is None else kind_probs)
    pk = np.array([probs.get(k, 0.0) for k in KINDS], np.float64)
    pk /= pk.sum()
    rng = np.random.default_rng(seed)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    subj_list = _resolve_subjects(subjects)

    # --- MANO, calibration, shared image files
    mano_root = root / "mano"
    write_synthetic_mano(mano_root)
    mano = {s: load_mano(mano_root, s) for s in ("right", "left")}
    calib = root / "calibration"
    (calib / "intrinsics").mkdir(parents=True, exist_ok=True)
    for k, serial in enumerate(SERIALS):
        (calib / "intrinsics" / f"{serial}_640x480.yml").write_text(
            yaml.safe_dump(_intrinsics(k), default_flow_style=False))
    extr_dir = calib / f"extrinsics_{_EXTRINSICS_ID}"
    extr_dir.mkdir(parents=True, exist_ok=True)
    lines = ["extrinsics:"]
    for k, serial in enumerate(SERIALS + ("apriltag",)):
        vals = [1.0, 0.0, 0.0, 0.1 * k, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        lines.append(f"  '{serial}': !!python/tuple [{', '.join(repr(v) for v in vals)}]")
    lines.append(f"master: '{SERIALS[-1]}'")
    (extr_dir / "extrinsics.yml").write_text("\n".join(lines) + "\n")
    blobs = root / ".synthetic"
    blobs.mkdir(exist_ok=True)
    color_src = str(blobs / "color.jpg")
    depth_src = str(blobs / "depth.png")
    Path(color_src).write_bytes(_color_jpeg())
    Path(depth_src).write_bytes(_depth_png())

    # --- models (all 21; the grasp plan below references most of them)
    models = {name: make_prism_model(name) for name in YCB_CLASSES.values()}
    from PIL import Image

    tex = io.BytesIO()
    Image.fromarray(np.full((4, 4, 3), 180, np.uint8)).save(tex, format="PNG")
    for name, model in models.items():
        d = root / "models" / name
        d.mkdir(parents=True, exist_ok=True)
        (d / "textured_simple.obj").write_text(_obj_text(model))
        (d / "textured_simple.obj.mtl").write_text(_MTL)
        (d / "texture_map.png").write_bytes(tex.getvalue())

    seq_info: dict = {}
    seq_names: dict = {}
    frame_pool: dict = {}
    pool: dict = {}
    betas_by_subject: dict = {}
    seg = np.zeros((480, 640), np.uint8)
    far_place = [np.array([0.25, 0.20, 1.1]), np.array([-0.25, 0.22, 1.2])]

    for s_name in subj_list:
        s_idx = SUBJECTS.index(s_name)
        date = s_name.split("-")[0]
        tag = f"subject-{s_name.rsplit('-', 1)[1]}"
        betas = rng.normal(0.0, 0.6, 10)
        betas_by_subject[s_name] = betas
        calib_names = {side: f"{date}_135042_{tag}_{side}" for side in ("right", "left")}
        for _side, cname in calib_names.items():
            cd = calib / f"mano_{cname}"
            cd.mkdir(parents=True, exist_ok=True)
            (cd / "mano.yml").write_text(yaml.safe_dump({"betas": [float(b) for b in betas]},
                                                        default_flow_style=False))
        excluded = 1 + (2 * s_idx) % 21
        grasp_ids = [i for i in range(1, 22) if i != excluded]
        grasp_ids = [grasp_ids[j] for j in rng.permutation(len(grasp_ids))]
        block_side = ["left" if rng.random() < left_fraction else "right" for _ in range(20)]
        names = []
        for q in range(sequences):
            secs = 14 * 3600 + 67 * q + int(rng.integers(0, 20))
            names.append(f"{date}_{secs // 3600:02d}{secs // 60 % 60:02d}{secs % 60:02d}")
        names.sort()
        seq_names[s_name] = names
        for q, seq in enumerate(names):
            block = q // 5
            g = grasp_ids[block]
            others = sorted({1 + (g + 6) % 21, 1 + (g + 12) % 21} - {g})
            ycb_ids = tuple(sorted([g] + others))
            gi = ycb_ids.index(g)
            side = block_side[block]
            nf = frames_per_sequence + (int(rng.integers(0, extra_frames + 1))
                                        if extra_frames else 0)
            info = SyntheticSequence(s_name, seq, q, block, side, nf, ycb_ids, gi,
                                     calib_names[side])
            seq_info[(s_name, seq)] = info
            sd = root / s_name / seq
            sd.mkdir(parents=True, exist_ok=True)
            meta = {"serials": list(SERIALS), "num_frames": nf, "extrinsics": _EXTRINSICS_ID,
                    "ycb_ids": list(ycb_ids), "ycb_grasp_ind": gi, "mano_sides": [side],
                    "mano_calib": [calib_names[side]]}
            (sd / "meta.yml").write_text(yaml.safe_dump(meta, default_flow_style=False))
            for serial in SERIALS:
                cam = sd / serial
                cam.mkdir(exist_ok=True)
                for f in range(nf):
                    kind = KINDS[int(rng.choice(len(KINDS), p=pk))]
                    key = (s_name, block, side, kind)
                    lab = str(cam / f"labels_{f:06d}.npz")
                    if key not in pool:
                        pool[key] = _write_labels(rng, lab, kind, mano[side], betas,
                                                  models[YCB_CLASSES[g]], ycb_ids, gi,
                                                  far_place, seg, mano_forward)
                    else:
                        _link_or_copy(pool[key].path, lab)
                    frame_pool[(s_name, seq, serial, f)] = key
                    _link_or_copy(color_src, str(cam / f"color_{f:06d}.jpg"))
                    _link_or_copy(depth_src, str(cam / f"aligned_depth_to_color_{f:06d}.png"))
    full = len(subj_list) == len(SUBJECTS) and sequences == 100
    logger.debug("synthetic DexYCB in %s: %d subjects x %d sequences, %d label files",
                 root, len(subj_list), sequences, len(pool))
    return SyntheticDexYCB(root, mano_root, tuple(subj_list), seq_names, seq_info, frame_pool,
                           pool, betas_by_subject, full, models)


def _write_labels(rng, path, kind, model, betas, gmodel, ycb_ids, gi, far_place, seg,
                  mano_forward) -> PoolEntry:
    pose_y = np.zeros((len(ycb_ids), 3, 4), np.float32)
    for j in range(len(ycb_ids)):  # the other objects stand somewhere on the table
        pose_y[j, :, :3] = np.eye(3)
        pose_y[j, :, 3] = far_place[j % 2] + np.array([0.0, 0.0, 0.15 * j])
    # the hand: random wrist orientation, mild articulation, wrist 0.5-0.8 m in front
    pca = np.zeros(45)
    pca[:10] = rng.normal(0.0, 0.5, 10)
    rot = rng.normal(size=3)
    rot *= rng.uniform(0.2, np.pi) / np.linalg.norm(rot)
    pose = np.concatenate([rot, pca])
    wrist = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.08, 0.08), rng.uniform(0.5, 0.8)])
    out0 = mano_forward(model, pose, betas, pose_format="pca", flat_hand_mean=False)
    trans = wrist - out0.joints[0]
    pose_m = np.concatenate([pose, trans]).astype(np.float32)[None]
    # the stored float32 values are what the reader sees: rebuild the hand from them
    out = mano_forward(model, pose_m[0, :48].astype(np.float64), betas,
                       trans=pose_m[0, 48:].astype(np.float64), pose_format="pca",
                       flat_hand_mean=False)
    place_kind = "far" if kind == "invalid" else kind
    R, t, md, vd = _place_object(rng, out.vertices, gmodel, place_kind)
    pose_y[gi, :, :3] = R
    pose_y[gi, :, 3] = t
    # float32 storage moves the object by < 1e-7 m: recompute the vertex distance exactly
    if kind != "invalid":
        from scipy.spatial import cKDTree

        Rf, tf = pose_y[gi, :, :3].astype(np.float64), pose_y[gi, :, 3].astype(np.float64)
        vd = float(cKDTree(out.vertices).query(gmodel.vertices @ Rf.T + tf)[0].min())
    joint_3d = out.joints.astype(np.float32)[None]
    K = np.array([[613.0762, 0, 313.028], [0, 611.999, 245.0087], [0, 0, 1]])
    uv = out.joints @ K.T
    joint_2d = (uv[:, :2] / uv[:, 2:]).astype(np.float32)[None]
    if kind == "invalid":
        pose_m = np.zeros((1, 51), np.float32)
        joint_3d = np.full((1, 21, 3), -1.0, np.float32)
        joint_2d = np.full((1, 21, 2), -1.0, np.float32)
        md = vd = float("nan")
    np.savez_compressed(path, seg=seg, pose_y=pose_y, pose_m=pose_m, joint_3d=joint_3d,
                        joint_2d=joint_2d)
    return PoolEntry(kind, float(md), float(vd), path)


__all__ = ["write_synthetic_dexycb", "SyntheticDexYCB", "SyntheticSequence", "PoolEntry",
           "PrismModel", "make_prism_model", "YCB_SHAPES", "KINDS", "DEFAULT_KIND_PROBS"]
