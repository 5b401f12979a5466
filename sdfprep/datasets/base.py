"""What a dataset reader hands to the build pipeline: one hand-object sample record.

Data flows one way: a reader (ObMan, DexYCB) turns the dataset's files into
:class:`HandObjectSample` records; the pipeline moves them to the wrist frame, filters, samples
and writes shards. Readers are small picklable objects (paths and options only), so a worker
process receives the reader and a list of sample ids, never meshes.

Frames and units of every array in a record: **camera frame, OpenCV convention** (x right,
y down, z forward), **metres** (ObMan's Blender frame is converted by the reader).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class HandObjectSample:
    """One hand-object sample, posed in the camera frame (OpenCV axes, metres).

    Attributes
    ----------
    sample_id : str
        The dataset's id for the sample (ObMan: 8-digit frame stem; DexYCB: 8-digit toolkit
        index), unique within (dataset, split).
    dataset, split : str
    hand_vertices : (778, 3) float64
        MANO-topology hand vertices, camera frame, metres.
    hand_faces : (1552, 3) int64
        MANO faces (first 1538, in the model's order) plus the 14-triangle wrist cap.
    hand_joints : (21, 3) float64
        Joints in the datasets' order (0 wrist, thumb MCP..tip, index, middle, ring, little),
        camera frame, metres. Joint 0 defines the wrist frame.
    hand_side : str
        "right" or "left".
    hand_face_labels : (1552, 2) int8
        Per-face part labels [coarse 0-5, fine 0-15] (see :func:`sdfprep.mano.hand_part_labels`).
    mano_pose : (48,) float64
        Axis-angle: global rotation in the camera frame, then 15 joints (absolute, mean
        included), radians.
    mano_betas : (10,) float64
        Shape coefficients.
    mano_fit_error : float
        RMS vertex residual (metres) when the pose was recovered by fitting (ObMan); 0 when
        the pose is the dataset's own (DexYCB).
    object_vertices : (V, 3) float64
        Object mesh posed in the camera frame, metres.
    object_faces : (F, 3) int64
    object_rest_vertices : (V, 3) float64
        The same mesh in its model frame (as stored in the dataset's model file): content-
        identical across samples that share the model, so per-model work (the double-sided
        test) is cached on it.
    object_transform : (4, 4) float64
        Model frame -> camera frame (may include scale): ``v_cam = T @ [v_rest; 1]``.
    object_model_id : str
        Stable id of the object model ("shapenet/<synset>/<model>", "ycb/<name>").
    camera_intrinsics : (3, 3) float64
        Pixel intrinsics of ``image``.
    image : bytes or None
        Encoded image (JPEG/PNG bytes as stored, or the crop training uses).
    image_path : str
        Where the image came from (relative to the dataset root).
    extra : dict
        Dataset-specific scalars and small arrays kept as metadata (JSON-serialisable values
        or numpy arrays).
    wrist_discrepancy : float
        Metres: distance between the dataset's own wrist joint and the wrist of the MANO
        hand the same annotation describes (ObMan: ``coords_3d[0]`` vs the MANO fit of
        ``verts_3d``; DexYCB: ``joint_3d[0]`` vs the forward pass of ``pose_m``). The
        pipeline rejects a sample above ``tolerances.WRIST_DISCREPANCY_MAX_M``.
    warnings : tuple of str
        First-run insurance: ``"<key>: <what>"`` for each oddity of the sample's files that
        does not stop it from being built (ObMan: ``object_scale_mismatch``, the affine
        transform's scale against ``obj_scale``); recorded in the manifest and tallied by
        ``sdfprep stats``.
    """

    sample_id: str
    dataset: str
    split: str
    hand_vertices: np.ndarray
    hand_faces: np.ndarray
    hand_joints: np.ndarray
    hand_side: str
    hand_face_labels: np.ndarray
    mano_pose: np.ndarray
    mano_betas: np.ndarray
    mano_fit_error: float
    object_vertices: np.ndarray
    object_faces: np.ndarray
    object_rest_vertices: np.ndarray
    object_transform: np.ndarray
    object_model_id: str
    camera_intrinsics: np.ndarray
    image: bytes | None = None
    image_path: str = ""
    extra: dict = field(default_factory=dict)
    wrist_discrepancy: float = 0.0
    warnings: tuple = ()


class SampleReader(Protocol):
    """What the build pipeline needs from a dataset reader (picklable: paths and options)."""

    dataset: str
    split: str

    def sample_ids(self) -> Sequence[str]:
        """All sample ids of the split, in the dataset's canonical order."""

    def load(self, sample_id: str, with_image: bool = True) -> HandObjectSample:
        """Read one sample. Raises :class:`~sdfprep.errors.DatasetError` (naming the sample
        and the file) for missing/corrupt inputs, :class:`~sdfprep.errors.MeshError` for an
        unusable mesh."""

    def prefilter(self, sample_id: str) -> str | None:
        """The dataset's cheap filters, before any mesh is loaded: None to build the sample,
        else the rejection reason ``"<filter key>: <why>"`` (DexYCB: hand side, invalid
        frames). A reader without such filters returns None."""

    def input_files(self, sample_id: str) -> list[str]:
        """The dataset files a sample is read from (optional; named in the failure of a
        sample whose process crashed)."""

    def output_options(self) -> dict:
        """The reader settings that change what is built (JSON-ready, no paths): hashed with
        the build configuration, so a rerun with other settings refuses to mix outputs."""

    def describe(self) -> dict:
        """Paths and options, written to ``build.json`` (not hashed)."""


def check_hand_options(config, name: str) -> None:
    """Validate a reader config's ``wrist_cap`` and ``hand_labels`` (every reader has both:
    how the MANO hand is closed and labelled), in a frozen dataclass's ``__post_init__``."""
    import os

    from ..errors import ConfigError
    from ..mano import WRIST_CAPS

    if config.wrist_cap not in WRIST_CAPS:
        raise ConfigError(f"{name}.wrist_cap must be one of {WRIST_CAPS}, got "
                          f"{config.wrist_cap!r}")
    labels = config.hand_labels
    if labels is not None:
        if not isinstance(labels, (str, os.PathLike)) or not os.fspath(labels):
            raise ConfigError(f"{name}.hand_labels must be a non-empty path, got {labels!r}")
        object.__setattr__(config, "hand_labels", os.fspath(labels))
