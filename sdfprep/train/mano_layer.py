"""A differentiable MANO layer in PyTorch, equal to :func:`sdfprep.mano.mano_forward`.

The same semantics as the numpy forward pass (manopth's ``ManoLayer`` in metres, see
:mod:`sdfprep.mano.forward`): PCA or 48-value axis-angle poses, ``hands_mean`` added unless
``flat_hand_mean``, Rodrigues per joint, shape and pose blend shapes, the kinematic chain
``G_0 = [R_0 | J_0]``, ``G_i = G_parent [R_i | J_i - J_parent]``, linear blend skinning, then
the translation. Outputs are in METRES, in the MANO model frame (plus ``trans``); the 21
joints are in the datasets' order (wrist; thumb, index, middle, ring, little, MCP -> tip).

Tested equal to the numpy forward to <= 1e-6 m in float32 and ~1e-12 m in float64, for both
pose formats, and differentiable everywhere (the Rodrigues map uses its Taylor series near
zero angle, so a zero pose has finite gradients).

The model arrays are registered as (persistent) buffers: a saved ``state_dict`` carries them,
so a trained network loads without the MANO file. They are licensed MANO data when the
layer was built from the real model files: keep checkpoints as private as the files.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._optional import require
from ..mano.constants import (
    FULL_POSE_DIM,
    JOINT21_FROM_NATIVE,
    NUM_BETAS,
    NUM_JOINTS,
    NUM_PCA_COMPS,
    NUM_VERTS,
    PARENTS,
    TIP_VERTEX_IDS,
)

torch = require("torch")

#: Below this angle (radians) the Rodrigues coefficients use their Taylor series.
_SMALL_ANGLE = 1e-4


class ManoTorchOutput(NamedTuple):
    """Result of :meth:`ManoLayer.forward` (batch axis B; tensors of the layer's dtype).

    vertices : (B, 778, 3), metres, MANO frame + ``trans``
    joints : (B, 21, 3), metres, datasets' order (wrist first)
    full_pose : (B, 48), radians: global rotation then the 15 joints' absolute axis-angle
        (``hands_mean`` included unless ``flat_hand_mean``)
    hand_pose : (B, 45), radians: the articulation before ``hands_mean`` is added (PCA
        decoded); with ``flat_hand_mean=False`` it is relative to the mean pose (zero = the
        mean), what AlignSDF's pose regulariser pulls to zero
    native_joints : (B, 16, 3), metres, MANO native order
    global_rotation : (B, 3, 3), the rotation of the global pose (about ``rest_wrist``)
    rest_wrist : (B, 3), metres: the shaped wrist joint ``J_0`` (the pivot of the global
        rotation; equal to ``native_joints[:, 0]`` minus ``trans``)
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    full_pose: torch.Tensor
    hand_pose: torch.Tensor
    native_joints: torch.Tensor
    global_rotation: torch.Tensor
    rest_wrist: torch.Tensor


def batch_rodrigues(axisang: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from axis-angle vectors, differentiable at every angle.

    ``R = I + a [r]_x + b [r]_x^2`` with ``a = sin(t)/t``, ``b = (1 - cos(t))/t^2``,
    ``t = |r|``; below 1e-4 rad ``a`` and ``b`` are their Taylor series (error < 1e-17), so
    the map and its gradient are finite at ``r = 0``.

    Parameters
    ----------
    axisang : (..., 3) tensor
        Rotation vectors (axis times angle, radians).

    Returns
    -------
    (..., 3, 3) tensor, same dtype and device
    """
    t2 = (axisang * axisang).sum(-1, keepdim=True)
    small = t2 < _SMALL_ANGLE ** 2
    t2_safe = torch.where(small, torch.ones_like(t2), t2)
    t = torch.sqrt(t2_safe)
    a = torch.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - torch.cos(t)) / t2_safe)
    rx, ry, rz = axisang.unbind(-1)
    zero = torch.zeros_like(rx)
    K = torch.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], -1)
    K = K.reshape(axisang.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=axisang.dtype, device=axisang.device)
    return eye + a[..., None] * K + b[..., None] * (K @ K)


class ManoLayer(torch.nn.Module):
    """MANO as a differentiable torch module (metres), matching :func:`mano_forward`.

    Parameters
    ----------
    model : ManoModel or None
        The hand model (:func:`sdfprep.mano.load_mano`). None builds zero buffers of MANO's
        shapes, to be filled by ``load_state_dict`` (how :func:`sdfprep.train.load_run`
        restores a trained network without the model file).
    pose_format : {"pca", "axisang"}
        ``"pca"``: poses are (B, 3 + ncomps): global axis-angle then ``ncomps`` PCA
        coefficients (the first rows of ``hands_components``). ``"axisang"``: (B, 48).
    ncomps : int
        PCA components used (1..45; ignored for ``"axisang"``). AlignSDF: 15.
    flat_hand_mean : bool
        False adds ``hands_mean`` to the articulation (AlignSDF, DexYCB), True does not
        (ObMan's ``pca_pose``).
    side : {"right", "left"}
        Only used when ``model`` is None (the fingertip vertex ids); otherwise the model's.
    dtype : torch.dtype
        Dtype of the buffers (float32 for training; ``.double()`` converts them).
    """

    def __init__(self, model=None, *, pose_format: str = "pca", ncomps: int = 45,
                 flat_hand_mean: bool = False, side: str = "right",
                 dtype=torch.float32):
        super().__init__()
        if pose_format not in ("pca", "axisang"):
            raise ValueError(f"pose_format must be 'pca' or 'axisang', got {pose_format!r}")
        if pose_format == "pca" and not 1 <= ncomps <= NUM_PCA_COMPS:
            raise ValueError(f"ncomps must be in 1..{NUM_PCA_COMPS}, got {ncomps}")
        self.pose_format = pose_format
        self.ncomps = int(ncomps) if pose_format == "pca" else NUM_PCA_COMPS
        self.flat_hand_mean = bool(flat_hand_mean)
        self.side = model.side if model is not None else side
        if self.side not in TIP_VERTEX_IDS:
            raise ValueError(f"side must be 'right' or 'left', got {self.side!r}")

        def arr(name, shape):
            if model is None:
                return torch.zeros(shape, dtype=dtype)
            return torch.tensor(np.array(getattr(model, name), np.float64), dtype=dtype)

        self.register_buffer("v_template", arr("v_template", (NUM_VERTS, 3)))
        self.register_buffer("shapedirs", arr("shapedirs", (NUM_VERTS, 3, NUM_BETAS)))
        self.register_buffer("posedirs", arr("posedirs", (NUM_VERTS, 3, 9 * (NUM_JOINTS - 1))))
        self.register_buffer("J_regressor", arr("J_regressor", (NUM_JOINTS, NUM_VERTS)))
        self.register_buffer("weights", arr("weights", (NUM_VERTS, NUM_JOINTS)))
        self.register_buffer("hands_components",
                             arr("hands_components", (NUM_PCA_COMPS, NUM_PCA_COMPS)))
        self.register_buffer("hands_mean", arr("hands_mean", (NUM_PCA_COMPS,)))
        self._parents = [int(p) for p in PARENTS]
        self._tips = list(TIP_VERTEX_IDS[self.side])
        self._joint21 = [int(j) for j in JOINT21_FROM_NATIVE]

    @property
    def pose_dim(self) -> int:
        """Length of a pose vector: 3 + ncomps (PCA) or 48 (axis-angle)."""
        return 3 + self.ncomps if self.pose_format == "pca" else FULL_POSE_DIM

    def extra_repr(self) -> str:
        return (f"pose_format={self.pose_format!r}, ncomps={self.ncomps}, "
                f"flat_hand_mean={self.flat_hand_mean}, side={self.side!r}")

    def forward(self, pose, betas=None, trans=None) -> ManoTorchOutput:
        """Pose and shape the hand.

        Parameters
        ----------
        pose : (B, pose_dim) tensor, radians
            ``pose_format="pca"``: global axis-angle (3) then ``ncomps`` PCA coefficients;
            ``"axisang"``: global axis-angle then 15 joints x 3, relative to the mean unless
            ``flat_hand_mean``.
        betas : (B, k) tensor, k <= 10, optional
            Shape coefficients (missing ones are 0). Default zeros.
        trans : (B, 3) tensor, metres, optional
            Added to vertices and joints after skinning.

        Returns
        -------
        ManoTorchOutput
        """
        if pose.ndim != 2 or pose.shape[1] != self.pose_dim:
            raise ValueError(f"pose must be (B, {self.pose_dim}) for pose_format="
                             f"{self.pose_format!r}, got {tuple(pose.shape)}")
        B = pose.shape[0]
        dtype, dev = self.v_template.dtype, self.v_template.device
        pose = pose.to(dtype)
        if self.pose_format == "pca":
            hand = pose[:, 3:] @ self.hands_components[: self.ncomps]
        else:
            hand = pose[:, 3:]
        absolute = hand if self.flat_hand_mean else hand + self.hands_mean
        full = torch.cat([pose[:, :3], absolute], 1)

        if betas is None:
            b = torch.zeros(B, NUM_BETAS, dtype=dtype, device=dev)
        else:
            b = betas.to(dtype)
            if b.shape[-1] > NUM_BETAS:
                raise ValueError(f"at most {NUM_BETAS} betas, got {b.shape[-1]}")
            if b.shape[-1] < NUM_BETAS:
                b = torch.nn.functional.pad(b, (0, NUM_BETAS - b.shape[-1]))
        v_shaped = self.v_template + torch.einsum("vck,bk->bvc", self.shapedirs, b)
        J = torch.einsum("jv,bvc->bjc", self.J_regressor, v_shaped)  # (B, 16, 3)
        R = batch_rodrigues(full.reshape(B, NUM_JOINTS, 3))  # (B, 16, 3, 3)
        eye = torch.eye(3, dtype=dtype, device=dev)
        feat = (R[:, 1:] - eye).reshape(B, -1)
        v_posed = v_shaped + torch.einsum("vck,bk->bvc", self.posedirs, feat)

        rots, trs = [], []
        for i, par in enumerate(self._parents):
            if par < 0:
                rots.append(R[:, i])
                trs.append(J[:, i])
            else:
                rots.append(rots[par] @ R[:, i])
                trs.append(trs[par] + (rots[par] @ (J[:, i] - J[:, par])[..., None])[..., 0])
        G_rot = torch.stack(rots, 1)  # (B, 16, 3, 3)
        G_t = torch.stack(trs, 1)  # (B, 16, 3): the posed native joints
        # skinning transforms A_i = G_i - [0 | G_i J_i]
        A_t = G_t - (G_rot @ J[..., None])[..., 0]
        T_rot = torch.einsum("vj,bjmn->bvmn", self.weights, G_rot)
        T_t = torch.einsum("vj,bjm->bvm", self.weights, A_t)
        verts = (T_rot @ v_posed[..., None])[..., 0] + T_t
        joints = torch.cat([G_t, verts[:, self._tips]], 1)[:, self._joint21]
        native = G_t
        if trans is not None:
            t = trans.to(dtype)[:, None]
            verts = verts + t
            joints = joints + t
            native = native + t
        return ManoTorchOutput(verts, joints, full, hand, native, R[:, 0], J[:, 0])


__all__ = ["ManoLayer", "ManoTorchOutput", "batch_rodrigues"]
