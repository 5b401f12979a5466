"""Fixed conventions of the MANO hand model used throughout :mod:`sdfprep.mano`.

All indices are 0-based. "Native" order is the order of MANO's ``kintree_table``:
0 wrist; 1-3 index; 4-6 middle; 7-9 pinky (little); 10-12 ring; 13-15 thumb
(each chain listed proximal to distal).
"""

from __future__ import annotations

import numpy as np

#: Number of mesh vertices and open-mesh faces of MANO.
NUM_VERTS = 778
NUM_FACES = 1538
#: Number of kinematic joints (wrist + 15 finger joints).
NUM_JOINTS = 16
#: Length of the full axis-angle pose: global rotation (3) + 15 joints x 3.
FULL_POSE_DIM = 3 * NUM_JOINTS
#: Number of shape coefficients (betas) of MANO.
NUM_BETAS = 10
#: Number of PCA articulation components stored in the model files.
NUM_PCA_COMPS = 45
#: Number of vertices on the wrist opening of the open MANO mesh.
WRIST_LOOP_LEN = 16
#: The wrist opening of the real right model (0-based vertex ids), in the direction its
#: boundary half-edges run inside their faces (``loop[k] -> loop[k + 1]`` is an edge of a
#: face). The left model has the same ids in the opposite direction. Derived from the real
#: ``MANO_RIGHT.pkl`` faces (see docs/mano.md, section 4); the synthetic stand-in copies it.
REFERENCE_WRIST_LOOP = (78, 79, 108, 120, 119, 117, 118, 122, 38, 92, 234, 239, 279, 215,
                        214, 121)
#: The two fan apexes of the closed-hand topology of AlignSDF / gSDF / homan
#: (``closed_fmano.npy``): 122 fans over the short loop arc 122 ... 215, 215 over the rest.
REFERENCE_CAP_APEXES = (122, 215)

#: Parent of every native joint (-1 for the root/wrist).
PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], dtype=np.int64)
#: The root parent as stored in the real ``kintree_table`` (uint32 -1).
KINTREE_ROOT = 4294967295

#: Names of the native joints.
NATIVE_JOINT_NAMES = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)

#: Fingertip vertex ids (thumb, index, middle, ring, pinky) used by manopth, DexYCB,
#: gSDF/AlignSDF. The left model's middle tip differs (445 instead of 444).
TIP_VERTEX_IDS = {
    "right": (745, 317, 444, 556, 673),
    "left": (745, 317, 445, 556, 673),
}

#: Reorder of ``[16 native joints, 5 tips (thumb, index, middle, ring, pinky)]`` into the
#: 21-joint order of manopth / ObMan / DexYCB: wrist, then thumb, index, middle, ring,
#: little, each MCP (or CMC for the thumb) -> tip.
JOINT21_FROM_NATIVE = np.array(
    [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20], dtype=np.int64
)

#: Names of the 21 output joints, in output order.
JOINT21_NAMES = (
    "wrist",
    "thumb_mcp", "thumb_pip", "thumb_dip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)

#: Finger numbering used by the part labels: 0 thumb, 1 index, 2 middle, 3 ring, 4 little.
FINGER_NAMES = ("thumb", "index", "middle", "ring", "little")
#: Native joint -> (finger, segment), segment 0 = distal ... 2 = proximal; wrist -> None.
NATIVE_JOINT_PART = {
    1: (1, 2), 2: (1, 1), 3: (1, 0),
    4: (2, 2), 5: (2, 1), 6: (2, 0),
    7: (4, 2), 8: (4, 1), 9: (4, 0),
    10: (3, 2), 11: (3, 1), 12: (3, 0),
    13: (0, 2), 14: (0, 1), 15: (0, 0),
}
#: Coarse part names, by label value.
COARSE_PART_NAMES = ("palm", "thumb", "index", "middle", "ring", "little")
#: Per-joint mirror of an axis-angle vector between right and left hands: (x, -y, -z).
MIRROR_AXISANG = np.array([1.0, -1.0, -1.0])

#: Keys every MANO model file has (extra keys are ignored).
REQUIRED_KEYS = (
    "v_template", "f", "J_regressor", "weights", "kintree_table",
    "posedirs", "shapedirs", "hands_components", "hands_mean",
)
