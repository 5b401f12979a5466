"""ObMan reader: the released ``obman/{train,val,test}`` layout -> :class:`HandObjectSample`.

On-disk layout (of the released dataset, as hassony2/obman's reader expects it)::

    <obman_root>/<split>/rgb/<id>.jpg         256 x 256 JPEG (hand + object)
    <obman_root>/<split>/meta/<id>.pkl        pickle dict (protocol 3)
    <shapenet_root>/<synset>/<model>/models/model_normalized.obj  (+ optional .pkl cache)

Frames. The meta stores everything in the Blender camera frame (x right, y up, camera at
the origin looking along -z), metres. The reader converts to the OpenCV camera frame
(x right, y down, z forward) with ``cam_extr = diag(1, -1, -1)``:

* ``hand_vertices = verts_3d @ cam_extr.T``, ``hand_joints = coords_3d @ cam_extr.T``;
* ``object_transform = cam_extr4 @ affine_transform`` (``affine_transform`` maps the ShapeNet
  model frame to the Blender frame and already contains the object scale: it is NOT
  multiplied by ``obj_scale`` again);
* the global MANO rotation is not stored: it is recovered by Procrustes between the
  canonical hand (``pca_pose``, ``flat_hand_mean=True``, zero betas) and the camera-frame
  vertices (:func:`sdfprep.mano.recover_global_rotation`).

The stored ``obj_path`` (``/sequoia/...`` prefix of the authors' machine) is never used; the
model path is rebuilt from ``class_id`` / ``sample_id`` under ``shapenet_root``.

Errors: :class:`~sdfprep.errors.DatasetError` for missing/corrupt/inconsistent files,
:class:`~sdfprep.errors.MeshError` for unusable meshes; messages name the sample and file.
"""

from __future__ import annotations

import logging
import os
import re
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .._pickle import short_repr
from ..errors import ConfigError, DatasetError, error_context
from .base import HandObjectSample
from .shapenet import load_shapenet_model, read_bytes, restricted_load

logger = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")

#: Blender camera frame -> OpenCV camera frame (rotation, its own inverse).
CAM_EXTR = np.diag([1.0, -1.0, -1.0])
CAM_EXTR4 = np.diag([1.0, -1.0, -1.0, 1.0])
#: ObMan's fixed pinhole camera (60 mm lens, 32 mm sensor, 256 x 256 px), pixels.
OBMAN_INTRINSICS = np.array([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
#: Prefix of ``obj_path`` in the released meta files (the authors' machine).
STORED_SHAPENET_PREFIX = "/sequoia/data2/dataset/shapenet/ShapeNetCore.v2"

_ID_RE = re.compile(r"^\d{8}$")

#: key -> (expected shape or None for a scalar/str, kind) of the meta keys the reader needs.
_REQUIRED_ARRAYS = {
    "coords_3d": (21, 3),
    "verts_3d": (778, 3),
    "affine_transform": (4, 4),
    "pca_pose": (45,),
}
_REQUIRED_STR = ("side", "class_id", "sample_id")
_OPTIONAL_FLOATS = ("grasp_quality", "grasp_epsilon", "grasp_volume", "z",
                    "obj_visibility_ratio")
#: Above this RMS (metres) the fitted MANO pose is logged as suspicious.
FIT_RMS_WARN = 5e-3


@dataclass(frozen=True)
class ObManConfig:
    """Where an ObMan copy lives and which split to read.

    Parameters
    ----------
    obman_root : str or os.PathLike
        Folder holding ``train/``, ``val/``, ``test/``.
    shapenet_root : str or os.PathLike
        ShapeNetCore.v2 root: ``<synset>/<model>/models/model_normalized.obj``.
    mano_root : str or os.PathLike
        Folder or file accepted by :func:`sdfprep.mano.load_mano` (right hand).
    split : {"train", "val", "test"}
    wrist_cap : {"reference", "single_fan"}
        How the hand's wrist is closed (:func:`sdfprep.mano.close_wrist`): the reference's two
        fans from loop vertices 122 and 215 (default), or sdfprep's earlier one-apex fan.
    hand_labels : str, optional
        The user's ``face2label_sealed.npy`` (the reference's face labels); default: labels
        derived from MANO's skinning weights.

    Raises
    ------
    ConfigError
        An empty path or an unknown split. Existence of the folders is checked when they are
        read (DatasetError), so a config can be built on a machine without the data.
    """

    obman_root: str
    shapenet_root: str
    mano_root: str
    split: str = "train"
    wrist_cap: str = "reference"
    hand_labels: str | None = None

    def __post_init__(self):
        for name in ("obman_root", "shapenet_root", "mano_root"):
            value = getattr(self, name)
            try:
                value = os.fspath(value)
            except TypeError:
                raise ConfigError(f"ObManConfig.{name} must be a path, got {value!r}") from None
            if not isinstance(value, str) or not value:
                raise ConfigError(f"ObManConfig.{name} must be a non-empty path, got {value!r}")
            object.__setattr__(self, name, value)
        if self.split not in SPLITS:
            raise ConfigError(f"ObManConfig.split must be one of {SPLITS}, got {self.split!r}")
        from .base import check_hand_options

        check_hand_options(self, "ObManConfig")

    @property
    def split_dir(self) -> str:
        return os.path.join(self.obman_root, self.split)


class ObManReader:
    """Reads ObMan samples of one split (implements :class:`~sdfprep.datasets.SampleReader`).

    Picklable: only the config travels; the MANO model, hand faces/labels and the object
    LRU cache are rebuilt lazily in each process.

    Parameters
    ----------
    config : ObManConfig
    """

    dataset = "obman"
    #: Object models kept per process (ShapeNet models are shared by many samples).
    OBJECT_CACHE_SIZE = 32

    def __init__(self, config: ObManConfig):
        if not isinstance(config, ObManConfig):
            raise ConfigError(f"ObManReader needs an ObManConfig, got {type(config).__name__}")
        self.config = config
        self._init_caches()

    def _init_caches(self):
        self._lock = threading.Lock()
        self._hand = None  # (model, faces, labels)
        self._objects: OrderedDict = OrderedDict()

    def __getstate__(self):
        return {"config": self.config}

    def __setstate__(self, state):
        self.config = state["config"]
        self._init_caches()

    def __repr__(self):
        c = self.config
        return f"ObManReader(split={c.split!r}, obman_root={c.obman_root!r})"

    @property
    def split(self) -> str:
        return self.config.split

    def prefilter(self, sample_id: str) -> str | None:
        """ObMan has no filter cheaper than loading the sample."""
        return None

    def input_files(self, sample_id: str) -> list[str]:
        """The dataset files a sample is read from (named when building it crashed)."""
        return [self._meta_path(sample_id)]

    def output_options(self) -> dict:
        """The settings that change what is built (hashed; paths are not): the wrist cap
        and, when given, the face-label file's content digest."""
        from ..mano import labels_digest

        opts = {"wrist_cap": self.config.wrist_cap}
        if self.config.hand_labels is not None:
            opts["hand_labels_sha256"] = labels_digest(self.config.hand_labels)
        return opts

    def describe(self) -> dict:
        """Paths and options, for ``build.json`` (not hashed): enough to recreate the reader
        (``sdfprep show`` draws rejected samples from the input tree); paths made absolute."""
        c = self.config
        return {"obman_root": os.path.abspath(c.obman_root),
                "shapenet_root": os.path.abspath(c.shapenet_root),
                "mano_root": os.path.abspath(c.mano_root), "split": c.split,
                "wrist_cap": c.wrist_cap,
                "hand_labels": None if c.hand_labels is None else os.path.abspath(c.hand_labels)}

    # ------------------------------------------------------------------ ids
    def sample_ids(self) -> list[str]:
        """Sorted 8-digit stems of ``<split>/meta/*.pkl`` (ids have gaps in ObMan).

        Raises
        ------
        DatasetError
            The meta folder is missing.
        """
        meta = os.path.join(self.config.split_dir, "meta")
        try:
            names = os.listdir(meta)
        except FileNotFoundError:
            raise DatasetError(f"ObMan {self.split}: meta folder not found: {meta}") from None
        except OSError as exc:
            raise DatasetError(f"ObMan {self.split}: cannot list {meta} ({exc})") from exc
        ids = []
        skipped = 0
        for name in sorted(names):
            stem, ext = os.path.splitext(name)
            if ext == ".pkl" and _ID_RE.match(stem):
                ids.append(stem)
            else:
                skipped += 1
        if skipped:
            logger.debug("ObMan %s: ignored %d entries of %s that are not <8 digits>.pkl",
                         self.split, skipped, meta)
        return ids

    # ------------------------------------------------------------------ cached resources
    def _hand_resources(self):
        with self._lock:
            if self._hand is None:
                from ..mano import closed_hand

                self._hand = closed_hand(self.config.mano_root, "right",
                                         wrist_cap=self.config.wrist_cap,
                                         hand_labels=self.config.hand_labels)
            return self._hand

    def object_model(self, class_id: str, model_id: str) -> tuple[np.ndarray, np.ndarray]:
        """The ShapeNet model ``class_id/model_id`` in its model frame (LRU-cached).

        ``model_normalized.pkl`` is read when present, else ``model_normalized.obj``.

        Returns
        -------
        vertices : (V, 3) float64, read-only, model frame (unit-diagonal box, unitless)
        faces : (F, 3) int64, read-only

        Raises
        ------
        DatasetError
            Model files missing or corrupt.
        MeshError
            Unusable mesh (bad indices, NaN, no triangles).
        """
        return self._object_model(class_id, model_id, f"ShapeNet {class_id}/{model_id}")[:2]

    def _object_model(self, class_id, model_id, what):
        key = (class_id, model_id)
        with self._lock:
            hit = self._objects.get(key)
            if hit is not None:
                self._objects.move_to_end(key)
                return hit
        with error_context(what):
            v, f, path = load_shapenet_model(self.config.shapenet_root, class_id, model_id)
        v.setflags(write=False)
        f.setflags(write=False)
        entry = (v, f, path)
        with self._lock:
            self._objects[key] = entry
            self._objects.move_to_end(key)
            while len(self._objects) > self.OBJECT_CACHE_SIZE:
                self._objects.popitem(last=False)
        return entry

    # ------------------------------------------------------------------ one sample
    def _meta_path(self, sample_id: str) -> str:
        return os.path.join(self.config.split_dir, "meta", f"{sample_id}.pkl")

    def read_meta(self, sample_id: str) -> dict:
        """The raw meta dict of a sample (restricted unpickling, no checks of its content)."""
        with error_context(self._what(sample_id)):
            if not isinstance(sample_id, str) or not _ID_RE.match(sample_id):
                raise DatasetError("not an ObMan sample id (8 digits expected)")
            meta = restricted_load(self._meta_path(sample_id))
            if not isinstance(meta, dict):
                raise DatasetError(f"{self._meta_path(sample_id)}: meta is a "
                                   f"{type(meta).__name__}, not a dict")
            return meta

    def _what(self, sample_id) -> str:
        return f"ObMan sample {sample_id} ({self.split})"

    def load(self, sample_id: str, with_image: bool = True) -> HandObjectSample:
        """Read one sample and convert it to the OpenCV camera frame (metres).

        Parameters
        ----------
        sample_id : str
            8-digit stem (from :meth:`sample_ids`).
        with_image : bool
            Read ``rgb/<id>.jpg`` into ``image`` (bytes).

        Returns
        -------
        HandObjectSample
            hand_vertices (778, 3) float64, hand_joints (21, 3) float64, hand_faces
            (1552, 3) int64 (MANO + wrist cap), hand_face_labels (1552, 2) int8, mano_pose
            (48,) float64 (camera-frame global rotation + absolute articulation), mano_betas
            zeros (10,), mano_fit_error (m), object_vertices / object_rest_vertices (V, 3)
            float64, object_faces (F, 3) int64, object_transform (4, 4) float64,
            camera_intrinsics (3, 3) float64. Shared arrays (hand faces/labels, object rest
            vertices/faces) are read-only.

        Raises
        ------
        DatasetError
            Missing/corrupt meta or image, missing keys, wrong shapes, NaN/inf, left hand,
            missing ShapeNet model.
        MeshError
            Unusable object mesh.
        """
        # every error below names the sample once; the functions it calls name their file
        with error_context(self._what(sample_id)):
            return self._load(sample_id, with_image)

    def _load(self, sample_id: str, with_image: bool) -> HandObjectSample:
        what = self._what(sample_id)  # for log messages
        meta_path = self._meta_path(sample_id)
        meta = self.read_meta(sample_id)
        arrays = self._check_meta(meta, meta_path)

        side = meta["side"]
        if side != "right":
            raise DatasetError(f"{meta_path}: side is {side!r}, ObMan hands are right")

        # ---- hand
        model, hand_faces, hand_labels = self._hand_resources()
        hand_vertices = arrays["verts_3d"] @ CAM_EXTR.T
        hand_joints = arrays["coords_3d"] @ CAM_EXTR.T
        pca = arrays["pca_pose"]
        from ..mano import pca_to_axisang, recover_global_rotation

        fit = recover_global_rotation(model, hand_vertices, pca, pose_format="pca",
                                      flat_hand_mean=True)
        articulation = pca_to_axisang(model, np.concatenate([np.zeros(3), pca]),
                                      flat_hand_mean=True)[3:]
        mano_pose = np.concatenate([fit.global_rot, articulation]).astype(np.float64)
        from ..mano import mano_forward

        # plausibility: the dataset's wrist joint against the wrist of the fitted MANO hand
        mano_wrist = mano_forward(model, mano_pose, None, trans=fit.trans, pose_format="axisang",
                                  flat_hand_mean=True).joints[0]
        wrist_discrepancy = float(np.linalg.norm(hand_joints[0] - mano_wrist))
        if fit.rms > FIT_RMS_WARN:
            logger.warning("%s: MANO fit residual %.4f m (max %.4f m) is large: articulation "
                           "or model does not match verts_3d", what, fit.rms, fit.max_error)

        # ---- object
        class_id, model_id = meta["class_id"], meta["sample_id"]
        stored = meta.get("obj_path")
        if stored is not None:
            logger.debug("%s: stored obj_path %r ignored (rebuilt under shapenet_root)",
                         what, stored)
        rest_v, obj_faces, obj_file = self._object_model(class_id, model_id, what)
        affine = arrays["affine_transform"]
        transform = CAM_EXTR4 @ affine
        obj_vertices = rest_v @ transform[:3, :3].T + transform[:3, 3]

        det = float(np.linalg.det(affine[:3, :3]))
        affine_scale = float(np.cbrt(det))
        obj_scale = float(meta["obj_scale"])
        scale_mismatch = not np.isclose(affine_scale, obj_scale, rtol=0.05)
        if scale_mismatch:
            # first-run insurance: the object is posed with the affine transform; obj_scale
            # is only cross-checked (stats tallies these samples)
            logger.warning("%s: cbrt(det(affine[:3,:3])) = %.5f differs from obj_scale %.5f "
                           "by more than 5 %%; posing with the affine transform", what,
                           affine_scale, obj_scale)

        # ---- image
        image = None
        image_rel = f"{self.split}/rgb/{sample_id}.jpg"
        if with_image:
            image_file = os.path.join(self.config.obman_root, image_rel)
            image = read_bytes(image_file, kind="image")

        extra = {
            "class_id": class_id,
            "shapenet_model_id": model_id,
            "obj_scale": obj_scale,
            "affine_scale": affine_scale,
            "object_scale_mismatch": bool(scale_mismatch),
            "side": side,
            "mano_fit_rms": fit.rms,
            "mano_fit_max_error": fit.max_error,
            "mano_trans": np.asarray(fit.trans, dtype=np.float64),
            "affine_transform": affine.astype(np.float32),
            "object_file": os.path.relpath(obj_file, self.config.shapenet_root),
        }
        for key in _OPTIONAL_FLOATS:
            if key in meta:
                extra[key] = self._float(meta[key], key, meta_path)
        if "coords_2d" in meta:
            c2 = np.asarray(meta["coords_2d"])
            if c2.shape == (21, 2):
                extra["coords_2d"] = c2.astype(np.float32)

        return HandObjectSample(
            sample_id=sample_id,
            dataset=self.dataset,
            split=self.split,
            hand_vertices=hand_vertices,
            hand_faces=hand_faces,
            hand_joints=hand_joints,
            hand_side="right",
            hand_face_labels=hand_labels,
            mano_pose=mano_pose,
            mano_betas=np.zeros(10),
            mano_fit_error=fit.rms,
            object_vertices=obj_vertices,
            object_faces=obj_faces,
            object_rest_vertices=rest_v,
            object_transform=transform,
            object_model_id=f"shapenet/{class_id}/{model_id}",
            camera_intrinsics=OBMAN_INTRINSICS.copy(),
            image=image,
            image_path=image_rel,
            extra=extra,
            wrist_discrepancy=wrist_discrepancy,
            warnings=((f"object_scale_mismatch: cbrt(det(affine)) {affine_scale:.5f} vs "
                       f"obj_scale {obj_scale:.5f}",) if scale_mismatch else ()),
        )

    # ------------------------------------------------------------------ checks
    @staticmethod
    def _float(value, key, path) -> float:
        try:
            out = float(value)
        except (TypeError, ValueError, OverflowError):  # OverflowError: float(10**400)
            raise DatasetError(f"{path}: {key} is not a number ({short_repr(value)})") from None
        if not np.isfinite(out):
            raise DatasetError(f"{path}: {key} is {out}")
        return out

    def _check_meta(self, meta: dict, path: str) -> dict:
        missing = [k for k in (*_REQUIRED_ARRAYS, *_REQUIRED_STR, "obj_scale") if k not in meta]
        if missing:
            raise DatasetError(f"{path}: missing meta keys {missing}")
        for key in _REQUIRED_STR:
            if not isinstance(meta[key], str):
                raise DatasetError(f"{path}: {key} must be a str, got "
                                   f"{type(meta[key]).__name__}")
        out = {}
        for key, shape in _REQUIRED_ARRAYS.items():
            try:
                a = np.asarray(meta[key], dtype=np.float64)
            except (TypeError, ValueError, OverflowError):  # OverflowError: [10**400]
                raise DatasetError(f"{path}: {key} is not numeric") from None
            if a.shape != shape:
                raise DatasetError(f"{path}: {key} has shape {a.shape}, expected {shape}")
            if not np.isfinite(a).all():
                bad = int((~np.isfinite(a)).sum())
                raise DatasetError(f"{path}: {key} has {bad} NaN/inf values")
            out[key] = a
        affine = out["affine_transform"]
        if not np.allclose(affine[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
            raise DatasetError(f"{path}: affine_transform's last row is {affine[3]}, "
                               "not [0, 0, 0, 1]")
        if np.linalg.det(affine[:3, :3]) <= 0:
            raise DatasetError(f"{path}: affine_transform is singular or mirrors")
        self._float(meta["obj_scale"], "obj_scale", path)
        return out


__all__ = ["ObManConfig", "ObManReader", "CAM_EXTR", "CAM_EXTR4", "OBMAN_INTRINSICS", "SPLITS"]
