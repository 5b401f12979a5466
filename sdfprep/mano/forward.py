"""MANO forward pass in numpy (float64, metres) and global-pose recovery by Procrustes.

Semantics follow manopth's ``ManoLayer`` (the convention of DexYCB and the ObMan/gSDF
tool chain) except that outputs stay in METRES (manopth multiplies by 1000):

1. PCA to axis-angle: ``hand = coeffs[:n] @ hands_components[:n]`` (45 values).
2. ``full_pose = [global_rot (3), hands_mean + hand]``; ``hands_mean`` is 0 when
   ``flat_hand_mean=True`` (ObMan's ``pca_pose`` needs True, DexYCB's ``pose_m`` False).
   The mean is added in axis-angle mode too.
3. Rodrigues per joint; ``v_shaped = v_template + shapedirs @ betas``;
   ``J = J_regressor @ v_shaped``; ``v_posed = v_shaped + posedirs @ vec(R_j - I)_{j>=1}``.
4. Kinematic chain ``G_0 = [R_0 | J_0]``, ``G_i = G_parent [R_i | J_i - J_parent]``;
   skinning with ``A_i = G_i - [0 | G_i [J_i; 0]]``; translation added afterwards.
5. 21 joints: the 16 ``G_i`` origins plus 5 fingertip vertices, in the datasets' order
   (wrist; thumb, index, middle, ring, little, each MCP -> tip).
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from .constants import (
    FULL_POSE_DIM,
    JOINT21_FROM_NATIVE,
    MIRROR_AXISANG,
    NUM_JOINTS,
    NUM_PCA_COMPS,
)

logger = logging.getLogger(__name__)


class ManoOutput(NamedTuple):
    """Result of :func:`mano_forward`; a leading batch axis B when the input had one.

    vertices : ([B,] 778, 3) float64, metres
    joints : ([B,] 21, 3) float64, metres, order wrist, thumb MCP..tip, index, middle,
        ring, little (manopth / ObMan / DexYCB order)
    full_pose : ([B,] 48) float64, radians: global rotation then the 15 joints' absolute
        axis-angle (mean included unless flat_hand_mean); feeding it back with
        ``pose_format="axisang", flat_hand_mean=True`` reproduces the result.
    native_joints : ([B,] 16, 3) float64, metres, MANO native order (no tips)
    """

    vertices: np.ndarray
    joints: np.ndarray
    full_pose: np.ndarray
    native_joints: np.ndarray


def rodrigues(axisang) -> np.ndarray:
    """Rotation matrices from axis-angle vectors.

    Parameters
    ----------
    axisang : (..., 3) float
        Rotation vectors (axis times angle, radians).

    Returns
    -------
    (..., 3, 3) float64
        Exact for all angles; below 1e-8 rad the first-order form ``I + [r]_x`` is used.
        Agrees with ``scipy.spatial.transform.Rotation.from_rotvec`` to ~1e-15 (tested); kept
        because it is what every stored build so far used: scipy's rounding differs in the
        last bits, which changed the stored MANO fit diagnostics of identical inputs.
    """
    r = np.asarray(axisang, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    k = r / safe
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero],
                 axis=-1).reshape(r.shape[:-1] + (3, 3))
    th = theta[..., None]
    eye = np.eye(3)
    R = eye + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)
    if np.any(small):
        rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
        Ks = np.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], axis=-1).reshape(R.shape)
        R = np.where(small[..., None], eye + Ks, R)
    return R


def pca_to_axisang(model, pca_pose, *, flat_hand_mean: bool) -> np.ndarray:
    """Full 48-value axis-angle pose from a PCA pose.

    Parameters
    ----------
    model : ManoModel
    pca_pose : ([B,] 3 + n) float
        Global rotation (axis-angle, radians) then ``n`` PCA coefficients, 1 <= n <= 45,
        applied to the first ``n`` rows of ``hands_components``.
    flat_hand_mean : bool
        False adds ``hands_mean`` (DexYCB); True does not (ObMan ``pca_pose``, manopth's
        default).

    Returns
    -------
    ([B,] 48) float64
        Global rotation then the 15 joints' axis-angle (mean included unless flat).
    """
    p = np.asarray(pca_pose, dtype=np.float64)
    n = p.shape[-1] - 3
    if not 0 <= n <= NUM_PCA_COMPS:
        raise ValueError(f"a PCA pose has 3 + n values with n <= 45, got {p.shape[-1]}")
    hand = p[..., 3:] @ model.hands_components[:n]
    if not flat_hand_mean:
        hand = hand + model.hands_mean
    return np.concatenate([p[..., :3], hand], axis=-1)


def _full_pose(model, pose, pose_format, flat_hand_mean):
    p = np.asarray(pose, dtype=np.float64)
    if pose_format == "pca":
        return pca_to_axisang(model, p, flat_hand_mean=flat_hand_mean)
    if pose_format == "axisang":
        if p.shape[-1] != FULL_POSE_DIM:
            raise ValueError(f"an axis-angle pose has 48 values, got {p.shape[-1]}")
        if flat_hand_mean:
            return p.copy()
        out = p.copy()
        out[..., 3:] += model.hands_mean
        return out
    raise ValueError(f"pose_format must be 'pca' or 'axisang', got {pose_format!r}")


def mano_forward(model, pose, betas=None, trans=None, *, pose_format: str = "pca",
                 flat_hand_mean: bool) -> ManoOutput:
    """Pose and shape the MANO mesh (numpy, float64, metres).

    Parameters
    ----------
    model : ManoModel
    pose : (3 + n,) or (B, 3 + n) float
        ``pose_format="pca"``: global axis-angle (3) then n <= 45 PCA coefficients.
        ``pose_format="axisang"``: 48 values, global axis-angle then 15 joints x 3, in the
        MANO frame, relative to the mean unless ``flat_hand_mean`` (as manopth/smplx do).
    betas : (k,) or (B, k) float, optional
        Shape coefficients, k <= 10 (missing ones are 0). Default zeros.
    trans : (3,) or (B, 3) float, optional
        Translation in metres added to vertices and joints after skinning.
    pose_format : {"pca", "axisang"}
    flat_hand_mean : bool
        Keyword-only and required: DexYCB ``pose_m`` needs False, ObMan ``pca_pose`` True.

    Returns
    -------
    ManoOutput
        vertices ([B,] 778, 3), joints ([B,] 21, 3), full_pose ([B,] 48), native_joints
        ([B,] 16, 3); batch axis present iff `pose` had one.
    """
    p = np.asarray(pose, dtype=np.float64)
    single = p.ndim == 1
    full = _full_pose(model, np.atleast_2d(p), pose_format, flat_hand_mean)
    B = full.shape[0]
    nb = model.shapedirs.shape[2]
    b = np.zeros((B, nb))
    if betas is not None:
        bt = np.atleast_2d(np.asarray(betas, dtype=np.float64))
        if bt.shape[-1] > nb:
            raise ValueError(f"at most {nb} betas, got {bt.shape[-1]}")
        b[:, : bt.shape[-1]] = bt
    t = np.zeros((B, 3))
    if trans is not None:
        t[:] = np.atleast_2d(np.asarray(trans, dtype=np.float64))

    v_shaped = model.v_template[None] + np.einsum("vck,bk->bvc", model.shapedirs, b)
    J = np.einsum("jv,bvc->bjc", model.J_regressor, v_shaped)
    R = rodrigues(full.reshape(B, NUM_JOINTS, 3))  # (B, 16, 3, 3)
    feat = (R[:, 1:] - np.eye(3)).reshape(B, -1)
    v_posed = v_shaped + np.einsum("vck,bk->bvc", model.posedirs, feat)

    G = np.zeros((B, NUM_JOINTS, 4, 4))
    G[:, :, 3, 3] = 1.0
    parents = model.parents
    for i in range(NUM_JOINTS):
        local = np.zeros((B, 4, 4))
        local[:, :3, :3] = R[:, i]
        local[:, 3, 3] = 1.0
        par = parents[i]
        if par < 0:
            local[:, :3, 3] = J[:, i]
            G[:, i] = local
        else:
            local[:, :3, 3] = J[:, i] - J[:, par]
            G[:, i] = G[:, par] @ local
    A = G.copy()
    A[:, :, :3, 3] -= np.einsum("bjmn,bjn->bjm", G[:, :, :3, :3], J)
    T = np.einsum("vj,bjmn->bvmn", model.weights, A[:, :, :3, :])
    verts = np.einsum("bvmn,bvn->bvm", T[..., :3], v_posed) + T[..., 3]
    native = G[:, :, :3, 3].copy()
    tips = verts[:, list(model.tip_vertex_ids)]
    joints = np.concatenate([native, tips], axis=1)[:, JOINT21_FROM_NATIVE]
    verts += t[:, None]
    joints += t[:, None]
    native += t[:, None]
    if single:
        return ManoOutput(verts[0], joints[0], full[0], native[0])
    return ManoOutput(verts, joints, full, native)


class GlobalPoseFit(NamedTuple):
    """Result of :func:`recover_global_rotation`.

    global_rot : (3,) float64, axis-angle (radians), MANO's global rotation (about J_0)
    trans : (3,) float64, metres, MANO translation: ``mano_forward(model,
        [global_rot, hand_pose], betas, trans)`` reproduces the vertices
    rms : float, metres, root-mean-square vertex residual of the fit
    max_error : float, metres, largest vertex residual
    """

    global_rot: np.ndarray
    trans: np.ndarray
    rms: float
    max_error: float


def kabsch(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """Proper rotation R (det +1) and translation t minimising ``|R src + t - dst|``.

    Parameters
    ----------
    src, dst : (N, 3) float, corresponding points, N >= 3 not collinear

    Returns
    -------
    R : (3, 3) float64
    t : (3,) float64
    """
    a = np.asarray(src, dtype=np.float64)
    b = np.asarray(dst, dtype=np.float64)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def rotmat_to_axisang(R) -> np.ndarray:
    """Axis-angle (..., 3) of rotation matrices (..., 3, 3) (angles in [0, pi])."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def recover_global_rotation(model, verts, hand_pose, betas=None, *, pose_format: str = "pca",
                            flat_hand_mean: bool = True) -> GlobalPoseFit:
    """Global rotation and translation of a posed MANO mesh whose articulation is known.

    The canonical hand (zero global rotation, the given articulation and shape) is
    aligned to `verts` with Kabsch (proper rotation). ObMan needs this: its meta stores
    ``verts_3d`` (camera frame) and the PCA articulation but no global rotation.

    Parameters
    ----------
    model : ManoModel
    verts : (778, 3) float, metres
        Posed vertices (any rigid frame, e.g. ObMan's camera frame).
    hand_pose : (n,) float
        Articulation only, WITHOUT the 3 global values: n PCA coefficients
        (``pose_format="pca"``) or 45 axis-angle values (``"axisang"``).
    betas : (k,) float, optional
    pose_format : {"pca", "axisang"}
    flat_hand_mean : bool
        Default True, as ObMan's ``pca_pose`` requires.

    Returns
    -------
    GlobalPoseFit
        ``global_rot`` (3,), ``trans`` (3,) in MANO's convention (rotation about the
        shaped wrist joint J_0, translation added after), residuals in metres.
    """
    v = np.asarray(verts, dtype=np.float64)
    hp = np.asarray(hand_pose, dtype=np.float64).ravel()
    pose = np.concatenate([np.zeros(3), hp])
    canon = mano_forward(model, pose, betas, pose_format=pose_format,
                         flat_hand_mean=flat_hand_mean)
    R, t = kabsch(canon.vertices, v)
    j0 = canon.native_joints[0]  # the global rotation pivots about the (shaped) wrist
    trans = t + R @ j0 - j0
    resid = np.linalg.norm(canon.vertices @ R.T + t - v, axis=1)
    return GlobalPoseFit(rotmat_to_axisang(R), trans, float(np.sqrt(np.mean(resid ** 2))),
                         float(resid.max()))


def mirror_pose(pose) -> np.ndarray:
    """Mirror axis-angle poses between hands: every (x, y, z) triple -> (x, -y, -z).

    Parameters
    ----------
    pose : (..., 3k) float, e.g. 48-value full poses or 45-value articulations
    """
    p = np.asarray(pose, dtype=np.float64)
    return (p.reshape(p.shape[:-1] + (-1, 3)) * MIRROR_AXISANG).reshape(p.shape)


__all__ = ["ManoOutput", "GlobalPoseFit", "mano_forward", "pca_to_axisang", "rodrigues",
           "recover_global_rotation", "kabsch", "rotmat_to_axisang", "mirror_pose"]
