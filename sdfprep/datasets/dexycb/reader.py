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
:mod:`sdfprep.datasets.dexycb.splits`), so they match published id lists.

:meth:`DexYCBReader.hand_object_distances` measures a frame for the contact filter without
its image, with the build's own rule (:func:`sdfprep.geometry.contact.contact_distances`, in
the build's wrist frame); :mod:`sdfprep.datasets.dexycb.dryrun` counts the filters with it.
"""

from __future__ import annotations

import io
import logging
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..._files import plain_name
from ..._npz import read_npz_member
from ...errors import ConfigError, DatasetError, MeshError, SdfprepError, error_context
from ...filters import Rejection
from ...geometry.contact import ContactDistances, contact_distances
from ..base import HandObjectSample
from .config import CROP_SIZE, JPEG_QUALITY, OUT_SIZE, DexYCBConfig
from .crop import crop_geometry, render_crop
from .splits import YCB_CLASSES, SampleRef, SplitIndex, build_split_index, load_yaml

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameLabels:
    """One frame's ``labels_%06d.npz``, checked (camera frame, OpenCV axes).

    Attributes
    ----------
    pose_m : (51,) float64
        3 global axis-angle + 45 MANO PCA coefficients + 3 translation (metres).
    pose_y : (num_objs, 3, 4) float64
        Model -> camera ``[R|t]`` of each object of ``meta['ycb_ids']`` (metres).
    joint_3d : (21, 3)
        Metres, dtype as stored (float32); all -1 when the hand is not annotated.
    joint_2d : (21, 2) or None
        Pixels, dtype as stored; None when the file has none.
    path : str
        The labels file.
    """

    pose_m: np.ndarray
    pose_y: np.ndarray
    joint_3d: np.ndarray
    joint_2d: np.ndarray | None
    path: str


#: Elements an annotation array of a labels file may hold (pose_y of 10 objects: 120): the
#: declared shape is checked before anything is allocated or inflated.
LABEL_MAX_ELEMENTS = 4096


def _small_npz_member(z: zipfile.ZipFile, key: str, path) -> np.ndarray:
    """One small numeric array of an npz, read with its declared size checked first.

    ``np.load`` allocates the declared shape (and inflates the member) before any check, so
    a 1 kB file could ask for gigabytes. Here the ``.npy`` header is read from the member
    stream, its dtype must be numeric and its shape at most :data:`LABEL_MAX_ELEMENTS`
    elements; only then is the data read (:func:`sdfprep._npz.read_npz_member`).
    """
    return read_npz_member(z, key, path, max_elements=LABEL_MAX_ELEMENTS, error=DatasetError,
                           rule=f"a DexYCB label array is numeric with at most "
                                f"{LABEL_MAX_ELEMENTS} elements")


def _plain_name(value, what: str) -> str:
    """``value`` if it can be one path component (:func:`sdfprep._files.plain_name`): names
    that come from ``meta.yml`` (``mano_calib``, camera serials) become file paths."""
    return plain_name(value, what, DatasetError)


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
        """Samples of the split, every frame (``frame_step`` not applied)."""
        return len(self.index())

    def sample_ids(self) -> list[str]:
        """The split's sample ids in toolkit order, before any filtering: ``f"{index:08d}"``
        for index 0 .. N-1, keeping only frames whose index within their sequence is a
        multiple of ``config.frame_step``.

        gSDF's ``s0`` lists keep every 5th frame this way: zerchen/gSDF@05101b5
        ``preprocess/cocoify_dexycb.py``, ``preprocess()``, skips a sample when
        ``frame_idx % 5 != 0``, ``frame_idx`` being the number of its ``color_%06d.jpg``
        (the frame within the sequence, from 0), and keeps the toolkit index as the id.
        """
        return [f"{i:08d}" for i in self.index().sample_indices(self.config.frame_step)]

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
                from ...mano import closed_hand

                hit = self._mano[side] = closed_hand(self.config.mano_root, side,
                                                     wrist_cap=self.config.wrist_cap,
                                                     hand_labels=self.config.hand_labels)
            return hit

    def _cached(self, cache: dict, key, load):
        """``cache[key]``, computed by ``load(key)`` on first use (outside the lock, so one
        slow file does not block other threads; two threads may load it both, harmlessly)."""
        with self._lock:
            hit = cache.get(key)
        if hit is None:
            hit = load(key)
            with self._lock:
                cache[key] = hit
        return hit

    def betas(self, mano_calib: str) -> np.ndarray:
        """(10,) float64 betas from ``calibration/mano_<mano_calib>/mano.yml``."""
        return self._cached(self._betas, mano_calib, self._load_betas)

    def _load_betas(self, mano_calib: str) -> np.ndarray:
        name = _plain_name(mano_calib, "DexYCB mano_calib")
        path = self.root / "calibration" / f"mano_{name}" / "mano.yml"
        data = load_yaml(path, "MANO calibration")
        try:
            b = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
        except (TypeError, KeyError, ValueError, OverflowError) as exc:  # Overflow: 10**400
            raise DatasetError(f"{path}: MANO calibration needs 'betas' (10 floats) "
                               f"({type(exc).__name__}: {exc})") from None
        if b.shape != (10,) or not np.all(np.isfinite(b)):
            raise DatasetError(f"{path}: 'betas' must be 10 finite floats, got shape {b.shape}")
        b.setflags(write=False)
        return b

    def intrinsics(self, serial: str) -> np.ndarray:
        """(3, 3) float64 colour intrinsics of a camera (640 x 480), pixels."""
        return self._cached(self._intr, serial, self._load_intrinsics)

    def _load_intrinsics(self, serial: str) -> np.ndarray:
        name = _plain_name(serial, "DexYCB camera serial")
        path = self.root / "calibration" / "intrinsics" / f"{name}_640x480.yml"
        data = load_yaml(path, "camera intrinsics")
        try:
            c = data["color"]
            fx, fy, ppx, ppy = (float(c[k]) for k in ("fx", "fy", "ppx", "ppy"))
        except (TypeError, KeyError, ValueError, OverflowError) as exc:  # Overflow: 10**400
            raise DatasetError(f"{path}: intrinsics need 'color': {{fx, fy, ppx, ppy}} "
                               f"({type(exc).__name__}: {exc})") from None
        K = np.array([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]])
        if not np.all(np.isfinite(K)) or fx <= 0 or fy <= 0:
            raise DatasetError(f"{path}: invalid intrinsics {K.tolist()}")
        K.setflags(write=False)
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
        return self._cached(self._ycb, ycb_id, self._load_ycb)

    def _load_ycb(self, ycb_id: int):
        from ..shapenet import parse_obj

        name = YCB_CLASSES[ycb_id]
        path = self.root / "models" / name / "textured_simple.obj"
        if not path.is_file():
            raise DatasetError(f"{path}: YCB model {name} not found")
        with error_context(f"YCB model {name}"):
            v, f = parse_obj(str(path))
        v.setflags(write=False)
        f.setflags(write=False)
        return (v, f, str(path))

    # ------------------------------------------------------------------ per sample
    def labels_path(self, sample) -> Path:
        return self.root / self._as_ref(sample).labels_relpath

    def read_labels(self, sample) -> FrameLabels:
        """Read and check a frame's labels file.

        Parameters
        ----------
        sample : str or SampleRef
            Sample id of this split (or its :meth:`ref`).

        Raises
        ------
        DatasetError
            Missing, truncated or corrupt file, or arrays of the wrong shape or not finite.
        """
        ref = self._as_ref(sample)
        path = self.root / ref.labels_relpath
        what = ref.describe()
        if not path.is_file():
            raise DatasetError(f"{what}: labels file {path} not found")
        try:
            with zipfile.ZipFile(path) as z:
                keys = {n[:-4] for n in z.namelist() if n.endswith(".npy")}
                missing = [k for k in ("pose_m", "pose_y", "joint_3d") if k not in keys]
                if missing:
                    raise DatasetError(f"{what}: labels file {path} lacks {', '.join(missing)}")
                pose_m = _small_npz_member(z, "pose_m", path).astype(np.float64)
                pose_y = _small_npz_member(z, "pose_y", path).astype(np.float64)
                joint_3d = _small_npz_member(z, "joint_3d", path)
                joint_2d = _small_npz_member(z, "joint_2d", path) if "joint_2d" in keys \
                    else None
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
        return FrameLabels(pose_m, pose_y, joint_3d.reshape(21, 3),
                           None if joint_2d is None else joint_2d.reshape(21, 2), str(path))

    def frame_validity(self, sample_id, labels: FrameLabels | None = None) -> tuple[bool, str]:
        """Whether a frame has a hand annotation (reads the labels file only).

        Invalid when ``joint_3d`` is all -1 or ``pose_m`` is all 0 (no hand), or when the
        grasped object's ``pose_y`` is all 0 (no object pose).

        Parameters
        ----------
        sample_id : str or SampleRef
        labels : FrameLabels, optional
            The frame's labels if already read (:meth:`read_labels`).

        Returns
        -------
        (valid, reason) : (bool, str)
            reason is ``"ok"`` for valid frames.
        """
        ref = self._as_ref(sample_id)
        lab = self.read_labels(ref) if labels is None else labels
        if np.all(lab.joint_3d == -1):
            return False, "joint_3d all -1 (no hand annotation)"
        if np.all(lab.pose_m == 0):
            return False, "pose_m all 0 (no MANO fit)"
        if np.all(lab.pose_y[ref.ycb_grasp_ind] == 0):
            return False, "pose_y of the grasped object all 0 (no object pose)"
        return True, "ok"

    def prefilter(self, sample_id) -> str | None:
        """The cheap filters a build applies before loading meshes (meta.yml and labels).

        Returns None for a sample to build, else the rejection reason, whose key (before
        the colon) names the filter: ``"side: ..."`` or ``"invalid_frame: ..."``.
        """
        ref = self._as_ref(sample_id)
        if ref.mano_side not in self.config.sides:
            return Rejection.SIDE.reason(
                f"{ref.mano_side} hand (building {'+'.join(self.config.sides)})")
        valid, reason = self.frame_validity(ref)
        return None if valid else Rejection.INVALID_FRAME.reason(reason)

    def describe(self) -> dict:
        """Paths and options, for build.json."""
        c = self.config
        return {"dexycb_root": str(c.dexycb_root), "mano_root": str(c.mano_root),
                "setup": c.setup, "subset": c.subset, **self.output_options(),
                "frame_step": c.frame_step}

    def input_files(self, sample_id) -> list[str]:
        """The dataset files a sample is read from (named when building it crashed)."""
        return [str(self.labels_path(sample_id))]

    def output_options(self) -> dict:
        """The settings that change what is built (JSON-ready, no paths), hashed into the
        build config by :func:`sdfprep.pipeline.run.run_build`.

        Returns
        -------
        dict
            ``{"sides": [str, ...], "strict": bool}`` (what ``build-dexycb`` hashes today),
            plus ``"frame_step": int`` when it is not 1, so builds of every frame keep the
            configuration hash they had before the option existed.
        """
        from ...mano import labels_digest

        c = self.config
        opts = {"sides": list(c.sides), "strict": c.strict, "wrist_cap": c.wrist_cap}
        if c.frame_step != 1:
            opts["frame_step"] = c.frame_step
        if c.hand_labels is not None:
            opts["hand_labels_sha256"] = labels_digest(c.hand_labels)
        return opts

    def _hand(self, ref: SampleRef, lab: FrameLabels):
        from ...mano import mano_forward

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

    def _object(self, ref: SampleRef, lab: FrameLabels):
        try:
            v_rest, faces, _ = self._ycb_entry(ref.grasp_ycb_id)
        except (DatasetError, MeshError) as exc:
            raise type(exc)(f"{ref.describe()}: {exc}") from exc
        T = np.eye(4)
        T[:3, :] = lab.pose_y[ref.ycb_grasp_ind]
        v_cam = v_rest @ T[:3, :3].T + T[:3, 3]
        return T, v_cam, v_rest, faces

    def wrist_discrepancy(self, sample_id, labels: FrameLabels | None = None) -> float:
        """Metres: the label's ``joint_3d[0]`` against the wrist of the ``pose_m`` forward
        pass (what :meth:`load` puts in ``HandObjectSample.wrist_discrepancy``)."""
        ref = self._as_ref(sample_id)
        lab = self.read_labels(ref) if labels is None else labels
        hand = self._hand(ref, lab)[0]
        return float(np.linalg.norm(hand.joints[0] - lab.joint_3d[0]))

    def hand_object_distances(self, sample_id,
                              labels: FrameLabels | None = None) -> ContactDistances:
        """What the contact filter decides on, without the frame's image (metres).

        The build's own measurement (:func:`sdfprep.geometry.contact.contact_distances`) of
        the meshes :meth:`load` gives, moved to the build's wrist frame (origin at MANO
        joint 0, camera axes) exactly as ``sdfprep.pipeline.sample.process_sample`` moves
        them, so ``.in_contact(rule, threshold)`` is the build's contact decision.

        Parameters
        ----------
        sample_id : str or SampleRef
        labels : FrameLabels, optional
            The frame's labels if already read (:meth:`read_labels`).

        Returns
        -------
        ContactDistances
            ``mesh_distance`` (python-fcl triangle-mesh distance, 0 when the surfaces
            intersect or one solid contains the other), ``vertex_distance`` (KD-tree, hand
            vertices vs object vertices), and how the solids meet.
        """
        ref = self._as_ref(sample_id)
        lab = self.read_labels(ref) if labels is None else labels
        hand, hfaces, _, _ = self._hand(ref, lab)
        _, ov, _, of = self._object(ref, lab)
        wrist = np.asarray(hand.joints[0], np.float64)
        try:
            return contact_distances(np.asarray(hand.vertices, np.float64) - wrist, hfaces,
                                     np.asarray(ov, np.float64) - wrist, of)
        except MeshError as exc:
            raise MeshError(f"{ref.describe()}: {exc}") from exc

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
        lab = self.read_labels(ref)
        valid, reason = self.frame_validity(ref, lab)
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
            # plausibility: the label's wrist against the wrist of the pose_m forward pass
            wrist_discrepancy=float(np.linalg.norm(hand.joints[0] - lab.joint_3d[0])),
        )

    def _crop_bytes(self, ref: SampleRef, origin) -> bytes:
        from ..._images import decode_image

        path = self.root / ref.color_relpath
        if not path.is_file():
            raise DatasetError(f"{ref.describe()}: colour image {path} not found")
        im = decode_image(path, ref.describe(), what=f"colour image {path}")
        crop = render_crop(im, origin)
        buf = io.BytesIO()
        crop.save(buf, format="JPEG", quality=JPEG_QUALITY)
        return buf.getvalue()


__all__ = ["DexYCBReader", "FrameLabels"]
