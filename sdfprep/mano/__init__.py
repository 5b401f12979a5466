"""MANO hand model: chumpy-free loading, numpy forward pass, watertight closing, part labels.

Public API
----------
load_mano(path, side="right") -> ManoModel
convert_mano(src, dst, side=None) -> Path
mano_forward(model, pose, betas=None, trans=None, *, pose_format="pca", flat_hand_mean)
pca_to_axisang(model, pca_pose, *, flat_hand_mean)
recover_global_rotation(model, verts, hand_pose, betas=None, *, pose_format="pca",
                        flat_hand_mean=True)
find_boundary_loops(faces), close_wrist(faces, vertices=None, *, cap="reference"),
hand_part_labels(model)
load_face_labels(path, n_faces) (the reference's face2label_sealed.npy, user's copy),
point_part_labels(face_labels, nearest_triangle, source_triangle, from_hand)
synthetic stand-in (tests, demo): see :mod:`sdfprep.synthetic.mano`

Units are metres and radians everywhere; see docs/mano.md for conventions.
"""

from __future__ import annotations

from .constants import (
    COARSE_PART_NAMES,
    FINGER_NAMES,
    JOINT21_FROM_NATIVE,
    JOINT21_NAMES,
    NATIVE_JOINT_NAMES,
    PARENTS,
    TIP_VERTEX_IDS,
)
from .forward import (
    GlobalPoseFit,
    ManoOutput,
    kabsch,
    mano_forward,
    mirror_pose,
    pca_to_axisang,
    recover_global_rotation,
    rodrigues,
    rotmat_to_axisang,
)
from .labels import closed_hand, labels_digest, load_face_labels, point_part_labels
from .model import ManoModel, convert_mano, load_mano, model_from_dict
from .topology import WRIST_CAPS, close_wrist, find_boundary_loops, hand_part_labels

__all__ = [
    "ManoModel", "load_mano", "convert_mano", "model_from_dict",
    "ManoOutput", "mano_forward", "pca_to_axisang", "rodrigues", "mirror_pose",
    "GlobalPoseFit", "recover_global_rotation", "kabsch", "rotmat_to_axisang",
    "find_boundary_loops", "close_wrist", "hand_part_labels", "WRIST_CAPS",
    "load_face_labels", "point_part_labels", "closed_hand", "labels_digest",
    "COARSE_PART_NAMES", "FINGER_NAMES", "JOINT21_FROM_NATIVE", "JOINT21_NAMES",
    "NATIVE_JOINT_NAMES", "PARENTS", "TIP_VERTEX_IDS",
]
