"""DexYCB reader: the official layout and splits -> :class:`HandObjectSample` records.

What is read, per sample (``<root>/<subject>/<sequence>/<serial>/..._<frame:06d>``):

* ``labels_%06d.npz``: ``pose_m`` (1, 51) = 3 global axis-angle + 45 MANO PCA coefficients
  (``flat_hand_mean=False``) + 3 translation (m); ``pose_y`` (num_objs, 3, 4) model ->
  camera ``[R|t]`` (m), one row per ``meta['ycb_ids']`` entry; ``joint_3d`` (1, 21, 3) m;
  ``joint_2d`` (1, 21, 2) px. All in the camera frame (OpenCV axes).
* the sequence's ``meta.yml`` (side, calibration name, objects, grasped index),
* ``calibration/mano_<mano_calib>/mano.yml`` (``betas``, 10 floats),
* ``calibration/intrinsics/<serial>_640x480.yml`` (``color``: fx, fy, ppx, ppy),
* ``models/<name>/textured_simple.obj`` of the grasped object (metres, model frame),
* ``color_%06d.jpg`` for the training crop: 480 x 480 centred on the projected wrist,
  black outside the image, resized to 256 x 256.

The hand is ``sdfprep.mano.mano_forward(model[side], pose_m[0, :48], betas,
trans=pose_m[0, 48:51], pose_format="pca", flat_hand_mean=False)``: the manopth recipe
DexYCB's labels were made with (in metres instead of mm).

Sample ids are the toolkit's dataset indices as 8-digit strings (see
:mod:`sdfprep.datasets.dexycb_splits`), so they match published id lists.

:func:`count_filters` is the dry run: split size, then the right-hand (configurable),
invalid-frame and contact filters, each counted, with per-sample status and both contact
distances; :func:`export_id_list` writes kept ids as AlignSDF/gSDF JSON lists.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import threading
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DatasetError, MeshError, SdfprepError
from .base import HandObjectSample
from .dexycb_splits import (
    YCB_CLASSES,
    SampleRef,
    SplitIndex,
    build_split_index,
    load_yaml,
    normalise_setup,
)

logger = logging.getLogger(__name__)

#: Side of the square crop taken from the 640 x 480 colour image (pixels).
CROP_SIZE = 480
#: Side of the resized training crop (pixels).
OUT_SIZE = 256
JPEG_QUALITY = 95
#: Default contact threshold (metres): hand and object at most 5 mm apart.
CONTACT_THRESHOLD = 0.005
CONTACT_RULES = ("mesh", "vertex")
_SIDES = ("right", "left")


def _as_path_str(value, name) -> str:
    if isinstance(value, (str, os.PathLike)) and os.fspath(value):
        return os.fspath(value)
    raise ConfigError(f"DexYCBConfig.{name} must be a non-empty path, got {value!r}")


@dataclass(frozen=True)
class DexYCBConfig:
    """Options of a :class:`DexYCBReader`.

    Attributes
    ----------
    dexycb_root : str
        ``$DEX_YCB_DIR`` (subjects, ``calibration/``, ``models/``).
    mano_root : str
        Folder (or file) with ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (see :func:`load_mano`).
    setup : {"s0", "s1", "s2", "s3"}
        Official setup; "S0" etc. accepted and stored lower-case.
    subset : {"train", "val", "test"}
    sides : tuple of str
        Hand sides kept by the side filter of :func:`count_filters` (default right only,
        as AlignSDF/gSDF). :meth:`DexYCBReader.sample_ids` is never filtered.
    strict : bool
        Require the official layout (10 subjects x 100 sequences) so indices are the
        toolkit's; False reads partial copies (indices then differ from published lists).
    """

    dexycb_root: str
    mano_root: str
    setup: str = "s0"
    subset: str = "train"
    sides: tuple[str, ...] = ("right",)
    strict: bool = True

    def __post_init__(self):
        object.__setattr__(self, "dexycb_root", _as_path_str(self.dexycb_root, "dexycb_root"))
        object.__setattr__(self, "mano_root", _as_path_str(self.mano_root, "mano_root"))
        setup, subset = normalise_setup(self.setup, self.subset)
        object.__setattr__(self, "setup", setup)
        object.__setattr__(self, "subset", subset)
        sides = (self.sides,) if isinstance(self.sides, str) else self.sides
        try:
            sides = tuple(str(s).lower() for s in sides)
        except TypeError:
            raise ConfigError(f"DexYCBConfig.sides must be a tuple of 'right'/'left', "
                              f"got {self.sides!r}") from None
        if not sides or any(s not in _SIDES for s in sides) or len(set(sides)) != len(sides):
            raise ConfigError(f"DexYCBConfig.sides must be a non-empty subset of "
                              f"('right', 'left') without repeats, got {self.sides!r}")
        object.__setattr__(self, "sides", sides)
        if not isinstance(self.strict, bool):
            raise ConfigError(f"DexYCBConfig.strict must be a bool, got {self.strict!r}")

    @property
    def split(self) -> str:
        return f"{self.setup}_{self.subset}"


# ----------------------------------------------------------------------------- crop
def crop_geometry(K, wrist_xyz, crop_size: int = CROP_SIZE, out_size: int = OUT_SIZE):
    """Crop box centred on the projected wrist and the crop's intrinsics.

    Parameters
    ----------
    K : (3, 3) float
        Full-image pixel intrinsics (OpenCV convention: pixel centres at integers).
    wrist_xyz : (3,) float
        Wrist joint in the camera frame, metres.

    Returns
    -------
    origin : (2,) float64
        Full-image pixel coordinates ``(x0, y0)`` of the crop's pixel (0, 0) before resizing;
        crop pixel ``(u, v)`` of the resized image samples full-image point
        ``(x0 + u * crop_size / out_size, y0 + v * crop_size / out_size)``.
    K_crop : (3, 3) float64
        ``diag(s, s, 1) @ [[1, 0, -x0], [0, 1, -y0], [0, 0, 1]] @ K`` with
        ``s = out_size / crop_size``: the wrist projects to ``(out_size/2, out_size/2)``.
    centred : bool
        False when the wrist is not in front of the camera (z <= 1 mm or not finite); the
        crop is then centred on the image centre ``(K[0, 2], K[1, 2])``.
    """
    K = np.asarray(K, dtype=np.float64)
    w = np.asarray(wrist_xyz, dtype=np.float64)
    if np.all(np.isfinite(w)) and w[2] > 1e-3:
        p = K @ w
        centre = p[:2] / p[2]
        centred = True
    else:
        centre = K[:2, 2].copy()
        centred = False
    origin = centre - 0.5 * crop_size
    s = out_size / crop_size
    shift = np.array([[1.0, 0.0, -origin[0]], [0.0, 1.0, -origin[1]], [0.0, 0.0, 1.0]])
    K_crop = np.diag([s, s, 1.0]) @ shift @ K
    return origin, K_crop, centred


def render_crop(image, origin, crop_size: int = CROP_SIZE, out_size: int = OUT_SIZE):
    """Resample the crop (bilinear, black outside the image), exactly matching
    :func:`crop_geometry`'s intrinsics.

    Parameters
    ----------
    image : PIL.Image.Image
        RGB full image.
    origin : (2,) float
        From :func:`crop_geometry`.

    Returns
    -------
    PIL.Image.Image
        ``out_size`` x ``out_size`` RGB.
    """
    from PIL import Image

    a = crop_size / out_size
    # PIL samples input corner coordinate a * (j + 0.5) + c for output pixel j; we want the
    # input pixel-centre coordinate x0 + a * j, i.e. corner coordinate x0 + a * j + 0.5.
    cx = float(origin[0]) + 0.5 - 0.5 * a
    cy = float(origin[1]) + 0.5 - 0.5 * a
    resample = getattr(Image, "Resampling", Image).BILINEAR
    affine = getattr(Image, "Transform", Image).AFFINE
    return image.transform((out_size, out_size), affine, (a, 0.0, cx, 0.0, a, cy),
                           resample=resample, fillcolor=(0, 0, 0))


# ----------------------------------------------------------------------------- reader
@dataclass(frozen=True)
class _Labels:
    pose_m: np.ndarray  # (51,) float64
    pose_y: np.ndarray  # (num_objs, 3, 4) float64
    joint_3d: np.ndarray  # (21, 3) float32 as stored
    joint_2d: np.ndarray | None  # (21, 2) or None
    path: str


class DexYCBReader:
    """Reads DexYCB samples of one official split (see the module doc).

    Picklable: only the config travels; MANO models (per side), YCB models, intrinsics,
    betas and the split index are cached lazily per process.

    Attributes
    ----------
    dataset : str
        ``"dexycb"``.
    split : str
        ``f"{setup}_{subset}"``, e.g. ``"s0_train"``.
    """

    dataset = "dexycb"

    def __init__(self, config: DexYCBConfig):
        if not isinstance(config, DexYCBConfig):
            raise ConfigError(f"DexYCBReader needs a DexYCBConfig, got {type(config).__name__}")
        self.config = config
        self._init_caches()

    def _init_caches(self):
        self._lock = threading.RLock()
        self._index: SplitIndex | None = None
        self._mano: dict[str, tuple] = {}
        self._ycb: dict[int, tuple[np.ndarray, np.ndarray, str]] = {}
        self._intr: dict[str, np.ndarray] = {}
        self._betas: dict[str, np.ndarray] = {}

    def __getstate__(self):
        return {"config": self.config}

    def __setstate__(self, state):
        self.config = state["config"]
        self._init_caches()

    def __repr__(self):
        return f"DexYCBReader({self.config.dexycb_root!r}, split={self.split!r})"

    @property
    def split(self) -> str:
        return self.config.split

    @property
    def root(self) -> Path:
        return Path(self.config.dexycb_root)

    # ------------------------------------------------------------------ index
    def index(self) -> SplitIndex:
        """The split's toolkit index (built on first use: reads every selected meta.yml)."""
        with self._lock:
            if self._index is None:
                self._index = build_split_index(self.config.dexycb_root, self.config.setup,
                                                self.config.subset, self.config.strict)
            return self._index

    def __len__(self) -> int:
        return len(self.index())

    def sample_ids(self) -> list[str]:
        """All sample ids of the split in toolkit order, before any filtering:
        ``f"{index:08d}"`` for index 0 .. N-1."""
        return [f"{i:08d}" for i in range(len(self.index()))]

    def ref(self, sample_id) -> SampleRef:
        """Where a sample's files are (subject, sequence, serial, frame) and its metadata.

        Raises
        ------
        DatasetError
            The id is not an index of this split.
        """
        try:
            i = int(sample_id)
        except (TypeError, ValueError):
            raise DatasetError(f"DexYCB {self.split}: {sample_id!r} is not a sample id "
                               f"(8-digit toolkit index expected)") from None
        n = len(self.index())
        if not 0 <= i < n or (isinstance(sample_id, str) and not sample_id.strip().isdigit()):
            raise DatasetError(f"DexYCB {self.split}: sample {sample_id!r} is not in the split "
                               f"({n} samples)")
        return self.index().ref(i)

    def _as_ref(self, sample) -> SampleRef:
        return sample if isinstance(sample, SampleRef) else self.ref(sample)

    # ------------------------------------------------------------------ shared resources
    def mano_resources(self, side: str):
        """(model, closed faces (1552, 3) int64, face labels (1552, 2) int8) for a side."""
        with self._lock:
            hit = self._mano.get(side)
            if hit is None:
                from ..mano import close_wrist, hand_part_labels, load_mano

                model = load_mano(self.config.mano_root, side=side)
                faces = close_wrist(model.faces)
                labels = hand_part_labels(model)
                faces.setflags(write=False)
                labels.setflags(write=False)
                hit = self._mano[side] = (model, faces, labels)
            return hit

    def betas(self, mano_calib: str) -> np.ndarray:
        """(10,) float64 betas from ``calibration/mano_<mano_calib>/mano.yml``."""
        with self._lock:
            hit = self._betas.get(mano_calib)
        if hit is not None:
            return hit
        path = self.root / "calibration" / f"mano_{mano_calib}" / "mano.yml"
        data = load_yaml(path, "MANO calibration")
        try:
            b = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
        except (TypeError, KeyError, ValueError) as exc:
            raise DatasetError(f"{path}: MANO calibration needs 'betas' (10 floats) "
                               f"({type(exc).__name__}: {exc})") from None
        if b.shape != (10,) or not np.all(np.isfinite(b)):
            raise DatasetError(f"{path}: 'betas' must be 10 finite floats, got shape {b.shape}")
        b.setflags(write=False)
        with self._lock:
            self._betas[mano_calib] = b
        return b

    def intrinsics(self, serial: str) -> np.ndarray:
        """(3, 3) float64 colour intrinsics of a camera (640 x 480), pixels."""
        with self._lock:
            hit = self._intr.get(serial)
        if hit is not None:
            return hit
        path = self.root / "calibration" / "intrinsics" / f"{serial}_640x480.yml"
        data = load_yaml(path, "camera intrinsics")
        try:
            c = data["color"]
            fx, fy, ppx, ppy = (float(c[k]) for k in ("fx", "fy", "ppx", "ppy"))
        except (TypeError, KeyError, ValueError) as exc:
            raise DatasetError(f"{path}: intrinsics need 'color': {{fx, fy, ppx, ppy}} "
                               f"({type(exc).__name__}: {exc})") from None
        K = np.array([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]])
        if not np.all(np.isfinite(K)) or fx <= 0 or fy <= 0:
            raise DatasetError(f"{path}: invalid intrinsics {K.tolist()}")
        K.setflags(write=False)
        with self._lock:
            self._intr[serial] = K
        return K

    def ycb_model(self, ycb_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The YCB model of a class id in its model frame, loaded once per process.

        Returns
        -------
        vertices : (V, 3) float64, read-only, metres (the OBJ's ``v`` lines in file order,
            seam duplicates kept)
        faces : (F, 3) int64, read-only
        """
        return self._ycb_entry(ycb_id)[:2]

    def _ycb_entry(self, ycb_id: int):
        with self._lock:
            hit = self._ycb.get(ycb_id)
        if hit is not None:
            return hit
        from .shapenet import parse_obj

        name = YCB_CLASSES[ycb_id]
        path = self.root / "models" / name / "textured_simple.obj"
        if not path.is_file():
            raise DatasetError(f"{path}: YCB model {name} not found")
        v, f = parse_obj(str(path), f"YCB model {name}")
        v.setflags(write=False)
        f.setflags(write=False)
        entry = (v, f, str(path))
        with self._lock:
            self._ycb[ycb_id] = entry
        return entry

    # ------------------------------------------------------------------ per sample
    def labels_path(self, sample) -> Path:
        return self.root / self._as_ref(sample).labels_relpath

    def _read_labels(self, ref: SampleRef) -> _Labels:
        path = self.root / ref.labels_relpath
        what = ref.describe()
        if not path.is_file():
            raise DatasetError(f"{what}: labels file {path} not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                keys = set(z.files)
                missing = [k for k in ("pose_m", "pose_y", "joint_3d") if k not in keys]
                if missing:
                    raise DatasetError(f"{what}: labels file {path} lacks {', '.join(missing)}")
                pose_m = np.asarray(z["pose_m"], dtype=np.float64)
                pose_y = np.asarray(z["pose_y"], dtype=np.float64)
                joint_3d = np.asarray(z["joint_3d"])
                joint_2d = np.asarray(z["joint_2d"]) if "joint_2d" in keys else None
        except DatasetError:
            raise
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            raise DatasetError(f"{what}: labels file {path} is truncated or corrupt "
                               f"({type(exc).__name__}: {exc})") from exc
        n_obj = len(ref.ycb_ids)
        if pose_m.size != 51:
            raise DatasetError(f"{what}: {path}: pose_m must be (1, 51), got {pose_m.shape}")
        if pose_y.shape != (n_obj, 3, 4):
            raise DatasetError(f"{what}: {path}: pose_y must be ({n_obj}, 3, 4) for ycb_ids "
                               f"{list(ref.ycb_ids)}, got {pose_y.shape}")
        if joint_3d.size != 63:
            raise DatasetError(f"{what}: {path}: joint_3d must be (1, 21, 3), got {joint_3d.shape}")
        if joint_2d is not None and joint_2d.size != 42:
            raise DatasetError(f"{what}: {path}: joint_2d must be (1, 21, 2), got {joint_2d.shape}")
        pose_m = pose_m.reshape(51)
        if not (np.all(np.isfinite(pose_m)) and np.all(np.isfinite(pose_y))):
            raise DatasetError(f"{what}: {path}: pose_m / pose_y contain NaN or inf")
        return _Labels(pose_m, pose_y, joint_3d.reshape(21, 3),
                       None if joint_2d is None else joint_2d.reshape(21, 2), str(path))

    @staticmethod
    def _validity(ref: SampleRef, lab: _Labels) -> tuple[bool, str]:
        if np.all(lab.joint_3d == -1):
            return False, "joint_3d all -1 (no hand annotation)"
        if np.all(lab.pose_m == 0):
            return False, "pose_m all 0 (no MANO fit)"
        if np.all(lab.pose_y[ref.ycb_grasp_ind] == 0):
            return False, "pose_y of the grasped object all 0 (no object pose)"
        return True, "ok"

    def frame_validity(self, sample_id) -> tuple[bool, str]:
        """Whether a frame has a hand annotation (reads the labels file only).

        Invalid when ``joint_3d`` is all -1 or ``pose_m`` is all 0 (no hand), or when the
        grasped object's ``pose_y`` is all 0 (no object pose).

        Returns
        -------
        (valid, reason) : (bool, str)
            reason is ``"ok"`` for valid frames.
        """
        ref = self._as_ref(sample_id)
        return self._validity(ref, self._read_labels(ref))

    def prefilter(self, sample_id) -> str | None:
        """The cheap filters a build applies before loading meshes (meta.yml and labels).

        Returns None for a sample to build, else the rejection reason, whose key (before
        the colon) names the filter: ``"side: ..."`` or ``"invalid_frame: ..."``.
        """
        ref = self._as_ref(sample_id)
        if ref.mano_side not in self.config.sides:
            return f"side: {ref.mano_side} hand (building {'+'.join(self.config.sides)})"
        valid, reason = self.frame_validity(ref)
        return None if valid else f"invalid_frame: {reason}"

    def describe(self) -> dict:
        """Paths and options, for build.json."""
        c = self.config
        return {"dexycb_root": str(c.dexycb_root), "mano_root": str(c.mano_root),
                "setup": c.setup, "subset": c.subset, "sides": list(c.sides), "strict": c.strict}

    def _hand(self, ref: SampleRef, lab: _Labels):
        from ..mano import mano_forward

        try:
            model, faces, labels = self.mano_resources(ref.mano_side)
        except SdfprepError as exc:
            raise type(exc)(f"{ref.describe()}: {exc}") from exc
        try:
            betas = self.betas(ref.mano_calib)
        except DatasetError as exc:
            raise DatasetError(f"{ref.describe()}: {exc}") from exc
        out = mano_forward(model, lab.pose_m[:48], betas, trans=lab.pose_m[48:51],
                           pose_format="pca", flat_hand_mean=False)
        return out, faces, labels, betas

    def _object(self, ref: SampleRef, lab: _Labels):
        try:
            v_rest, faces, _ = self._ycb_entry(ref.grasp_ycb_id)
        except (DatasetError, MeshError) as exc:
            raise type(exc)(f"{ref.describe()}: {exc}") from exc
        T = np.eye(4)
        T[:3, :] = lab.pose_y[ref.ycb_grasp_ind]
        v_cam = v_rest @ T[:3, :3].T + T[:3, 3]
        return T, v_cam, v_rest, faces

    def hand_object_distances(self, sample_id) -> dict:
        """Hand-object distances of a frame without reading its image (metres).

        Returns
        -------
        dict
            ``mesh_distance`` (python-fcl triangle-mesh distance, 0 when intersecting),
            ``vertex_distance`` (KD-tree, hand vertices vs object vertices),
            ``intersecting`` (bool).
        """
        ref = self._as_ref(sample_id)
        return self._distances(ref, self._read_labels(ref))

    def _distances(self, ref: SampleRef, lab: _Labels) -> dict:
        from ..geometry.contact import mesh_mesh_distance, vertex_vertex_distance

        hand, hfaces, _, _ = self._hand(ref, lab)
        _, ov, _, of = self._object(ref, lab)
        try:
            md, inter = mesh_mesh_distance(hand.vertices, hfaces, ov, of)
        except MeshError as exc:
            raise MeshError(f"{ref.describe()}: {exc}") from exc
        vd = vertex_vertex_distance(hand.vertices, ov)
        return {"mesh_distance": float(md), "vertex_distance": float(vd),
                "intersecting": bool(inter)}

    def load(self, sample_id, with_image: bool = True) -> HandObjectSample:
        """Read one sample (camera frame, OpenCV axes, metres).

        Parameters
        ----------
        sample_id : str
            8-digit toolkit index (from :meth:`sample_ids`).
        with_image : bool
            Also read the colour image and make the 256 x 256 training crop (JPEG bytes).

        Returns
        -------
        HandObjectSample
            ``camera_intrinsics`` are the crop's (also when ``with_image`` is False);
            ``extra`` holds subject, sequence, serial, frame, index, mano_side, mano_calib,
            ycb_id, ycb_name, ycb_ids, ycb_grasp_ind, joint_3d (21, 3) and joint_2d (21, 2)
            from the labels, intrinsics_full (3, 3), crop_origin (2,), crop_size,
            crop_centred, valid, invalid_reason.

        Raises
        ------
        DatasetError
            Missing/corrupt labels, calibration, model or image (naming the sample and file).
        MeshError
            Unusable object mesh.
        ModelFileError
            Unusable MANO model file.
        """
        ref = self._as_ref(sample_id)
        what = ref.describe()
        lab = self._read_labels(ref)
        valid, reason = self._validity(ref, lab)
        hand, hfaces, hlabels, betas = self._hand(ref, lab)
        T, ov, v_rest, of = self._object(ref, lab)
        try:
            K_full = self.intrinsics(ref.serial)
        except DatasetError as exc:
            raise DatasetError(f"{what}: {exc}") from exc
        origin, K_crop, centred = crop_geometry(K_full, hand.joints[0])
        if not centred:
            logger.debug("%s: wrist not in front of the camera; crop centred on the image", what)
        image = None
        if with_image:
            image = self._crop_bytes(ref, origin)
        name = ref.grasp_ycb_name
        extra = {
            "subject": ref.subject, "sequence": ref.sequence, "serial": ref.serial,
            "frame": ref.frame, "index": ref.index, "mano_side": ref.mano_side,
            "mano_calib": ref.mano_calib, "ycb_id": ref.grasp_ycb_id, "ycb_name": name,
            "ycb_ids": list(ref.ycb_ids), "ycb_grasp_ind": ref.ycb_grasp_ind,
            "joint_3d": lab.joint_3d.astype(np.float32),
            "joint_2d": (lab.joint_2d.astype(np.float32) if lab.joint_2d is not None
                         else np.full((21, 2), -1.0, np.float32)),
            "intrinsics_full": np.array(K_full), "crop_origin": origin.astype(np.float64),
            "crop_size": CROP_SIZE, "crop_out_size": OUT_SIZE, "crop_centred": bool(centred),
            "valid": bool(valid), "invalid_reason": "" if valid else reason,
        }
        return HandObjectSample(
            sample_id=ref.sample_id, dataset=self.dataset, split=self.split,
            hand_vertices=np.ascontiguousarray(hand.vertices, dtype=np.float64),
            hand_faces=np.array(hfaces, dtype=np.int64),
            hand_joints=np.ascontiguousarray(hand.joints, dtype=np.float64),
            hand_side=ref.mano_side,
            hand_face_labels=np.array(hlabels, dtype=np.int8),
            mano_pose=np.asarray(hand.full_pose, dtype=np.float64).copy(),
            mano_betas=np.array(betas, dtype=np.float64),
            mano_fit_error=0.0,
            object_vertices=np.ascontiguousarray(ov, dtype=np.float64),
            object_faces=np.array(of, dtype=np.int64),
            object_rest_vertices=np.array(v_rest, dtype=np.float64),
            object_transform=T,
            object_model_id=f"ycb/{name}",
            camera_intrinsics=K_crop,
            image=image,
            image_path=ref.color_relpath,
            extra=extra,
        )

    def _crop_bytes(self, ref: SampleRef, origin) -> bytes:
        from PIL import Image, UnidentifiedImageError

        path = self.root / ref.color_relpath
        if not path.is_file():
            raise DatasetError(f"{ref.describe()}: colour image {path} not found")
        try:
            with Image.open(path) as im:
                im = im.convert("RGB")
                im.load()
        except (OSError, UnidentifiedImageError, ValueError) as exc:
            raise DatasetError(f"{ref.describe()}: colour image {path} is unreadable "
                               f"({type(exc).__name__}: {exc})") from exc
        crop = render_crop(im, origin)
        buf = io.BytesIO()
        crop.save(buf, format="JPEG", quality=JPEG_QUALITY)
        return buf.getvalue()

    # ------------------------------------------------------------------ dry run
    def evaluate(self, sample_id, contact_rule: str = "mesh",
                 threshold: float = CONTACT_THRESHOLD) -> SampleStatus:
        """The filter chain for one sample (side, validity, contact) without its image."""
        ref = self._as_ref(sample_id)
        if ref.mano_side not in self.config.sides:
            return SampleStatus(ref.sample_id, "side", f"{ref.mano_side} hand", ref.mano_side)
        lab = self._read_labels(ref)
        valid, reason = self._validity(ref, lab)
        if not valid:
            return SampleStatus(ref.sample_id, "invalid", reason, ref.mano_side)
        d = self._distances(ref, lab)
        measure = d["mesh_distance"] if contact_rule == "mesh" else d["vertex_distance"]
        ok = measure <= threshold
        return SampleStatus(ref.sample_id, "kept" if ok else "no_contact",
                            "ok" if ok else f"{contact_rule} distance {measure * 1000:.2f} mm "
                            f"> {threshold * 1000:.2f} mm", ref.mano_side,
                            d["mesh_distance"], d["vertex_distance"])


# ----------------------------------------------------------------------------- filters
@dataclass
class SampleStatus:
    """Outcome of the filter chain for one sample.

    status : {"kept", "side", "invalid", "no_contact", "error"}
        The first filter that removed it ("kept" if none did).
    mesh_distance, vertex_distance : float
        Metres; NaN when the sample was removed before the contact test.
    """

    sample_id: str
    status: str
    reason: str
    mano_side: str = ""
    mesh_distance: float = math.nan
    vertex_distance: float = math.nan


@dataclass
class FilterCounts:
    """The chain of counts of a dry run (see :func:`count_filters`).

    Attributes
    ----------
    split : str
    contact_rule : str
    threshold : float, metres
    sides : tuple of str
    raw : int
        Samples in the official split.
    after_side : int
        ... whose hand side is in ``sides``.
    after_valid : int
        ... that are also valid frames (hand annotated).
    after_contact : int
        ... whose hand-object distance (by ``contact_rule``) is <= ``threshold``.
    errors : int
        Samples whose files could not be read (status "error"; not kept).
    samples : list of SampleStatus
        One per sample, in toolkit order.
    """

    split: str
    contact_rule: str
    threshold: float
    sides: tuple[str, ...]
    raw: int = 0
    after_side: int = 0
    after_valid: int = 0
    after_contact: int = 0
    errors: int = 0
    samples: list[SampleStatus] = field(default_factory=list)

    @property
    def kept_ids(self) -> list[str]:
        return [s.sample_id for s in self.samples if s.status == "kept"]

    def chain(self) -> list[tuple[str, int]]:
        """``[(step, count), ...]`` in filter order, for printing."""
        sides = "+".join(self.sides)
        return [("split", self.raw), (f"{sides} hand", self.after_side),
                ("valid frame", self.after_valid),
                (f"contact ({self.contact_rule} <= {self.threshold * 1000:g} mm)",
                 self.after_contact)]

    def kept_ids_under(self, contact_rule: str, threshold: float | None = None) -> list[str]:
        """Ids kept under another rule/threshold, from the recorded distances (no recompute)."""
        if contact_rule not in CONTACT_RULES:
            raise ConfigError(f"contact_rule must be one of {CONTACT_RULES}, got {contact_rule!r}")
        thr = self.threshold if threshold is None else float(threshold)
        key = "mesh_distance" if contact_rule == "mesh" else "vertex_distance"
        return [s.sample_id for s in self.samples
                if s.status in ("kept", "no_contact") and getattr(s, key) <= thr]

    def as_dict(self, with_samples: bool = False) -> dict:
        d = {"split": self.split, "contact_rule": self.contact_rule,
             "threshold": self.threshold, "sides": list(self.sides), "raw": self.raw,
             "after_side": self.after_side, "after_valid": self.after_valid,
             "after_contact": self.after_contact, "errors": self.errors}
        if with_samples:
            d["samples"] = [asdict(s) for s in self.samples]
        return d


def _evaluate_chunk(reader: DexYCBReader, ids: Sequence[str], rule: str, threshold: float,
                    on_error: str) -> list[SampleStatus]:
    out = []
    for sid in ids:
        try:
            out.append(reader.evaluate(sid, rule, threshold))
        except SdfprepError as exc:
            if on_error == "raise":
                raise
            logger.warning("dry run: %s", exc)
            out.append(SampleStatus(f"{int(sid):08d}", "error", str(exc)))
    return out


def _worker_init():
    from ..threads import pin_threads

    pin_threads(1)


def count_filters(reader: DexYCBReader, contact_rule: str = "mesh",
                  threshold: float = CONTACT_THRESHOLD, workers: int = 1,
                  sample_ids: Iterable[str] | None = None, on_error: str = "record",
                  chunk_size: int = 256) -> FilterCounts:
    """Dry run: the split's size and the count after each filter, without sampling.

    Filters in order: hand side in ``reader.config.sides`` (from ``meta.yml``); valid frame
    (:meth:`DexYCBReader.frame_validity`); contact: keep when the hand-object distance is
    ``<= threshold`` metres, by ``contact_rule`` ``"mesh"`` (python-fcl mesh-to-mesh, the
    paper's definition; default) or ``"vertex"`` (KD-tree vertex-to-vertex, what the
    released id lists used). Both distances are recorded for every sample that reaches the
    contact test, whatever the rule.

    Parameters
    ----------
    reader : DexYCBReader
    contact_rule : {"mesh", "vertex"}
    threshold : float
        Metres (default 0.005).
    workers : int
        Processes (>1 uses a spawn pool; each loads the shared MANO/YCB models once).
    sample_ids : iterable of str, optional
        Restrict to these ids (default: the whole split).
    on_error : {"record", "raise"}
        A sample whose files are missing/corrupt is recorded with status "error" (and a
        warning logged), or the error is raised.
    chunk_size : int
        Samples per task for workers > 1.

    Returns
    -------
    FilterCounts
    """
    if contact_rule not in CONTACT_RULES:
        raise ConfigError(f"contact_rule must be one of {CONTACT_RULES}, got {contact_rule!r}")
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ConfigError(
            f"contact threshold must be a number (metres), got {threshold!r}") from None
    if not (threshold >= 0 and math.isfinite(threshold)):
        raise ConfigError(f"contact threshold must be a finite distance >= 0 m, got {threshold}")
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if on_error not in ("record", "raise"):
        raise ConfigError(f"on_error must be 'record' or 'raise', got {on_error!r}")
    ids = reader.sample_ids() if sample_ids is None else [str(s) for s in sample_ids]
    if workers == 1 or len(ids) <= chunk_size:
        statuses = _evaluate_chunk(reader, ids, contact_rule, threshold, on_error)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        chunks = [ids[i:i + chunk_size] for i in range(0, len(ids), chunk_size)]
        statuses = []
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                 initializer=_worker_init) as pool:
            futs = [pool.submit(_evaluate_chunk, reader, c, contact_rule, threshold, on_error)
                    for c in chunks]
            for fu in futs:
                statuses.extend(fu.result())
    fc = FilterCounts(reader.split, contact_rule, threshold, tuple(reader.config.sides),
                      samples=statuses)
    fc.raw = len(statuses)
    by = {}
    for s in statuses:
        by[s.status] = by.get(s.status, 0) + 1
    fc.errors = by.get("error", 0)
    fc.after_side = fc.raw - by.get("side", 0)
    fc.after_valid = fc.after_side - by.get("invalid", 0) - fc.errors
    fc.after_contact = by.get("kept", 0)
    logger.info("DexYCB %s dry run: %s", reader.split,
                ", ".join(f"{k} {v}" for k, v in fc.chain()))
    return fc


def export_id_list(ids: Iterable, path: str | os.PathLike) -> Path:
    """Write sample ids as a JSON list of 8-digit zero-padded toolkit indices
    (``["00000000", "00000005", ...]``, the AlignSDF/gSDF split-file format).

    Parameters
    ----------
    ids : iterable of str or int
        Toolkit indices (``"12"``, ``12`` and ``"00000012"`` are the same sample). Order is
        kept; duplicates are an error.

    Returns
    -------
    Path
        The written file (written atomically).
    """
    out = []
    for x in ids:
        try:
            i = int(x)
        except (TypeError, ValueError):
            raise ConfigError(f"not a DexYCB sample id: {x!r}") from None
        if i < 0 or i > 99_999_999:
            raise ConfigError(f"DexYCB sample index out of range: {x!r}")
        out.append(f"{i:08d}")
    if len(set(out)) != len(out):
        raise ConfigError("id list has duplicates")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(out), encoding="utf-8")
    os.replace(tmp, path)
    return path


__all__ = [
    "DexYCBConfig", "DexYCBReader", "FilterCounts", "SampleStatus", "count_filters",
    "export_id_list", "crop_geometry", "render_crop", "CROP_SIZE", "OUT_SIZE",
    "CONTACT_THRESHOLD", "CONTACT_RULES",
]
