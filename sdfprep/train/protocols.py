"""Evaluation protocols: the conventions of sdfprep, AlignSDF's and gSDF's public evaluation.

The three codebases agree on the chamfer distance itself (30,000 surface points per mesh,
the sum of the two mean squared nearest-neighbour distances, cm^2) but differ in what is
aligned before it, which signed distance decides penetration, when the intersection volume
is computed, and which point of the object is its "centre". A :class:`Protocol` names one
choice per metric; :data:`PROTOCOLS` holds the three (``docs/train.md``, "Protocols", has the
table with the reference files):

``sdfprep`` (the default)
    The paper's definitions made exact and deterministic: Hse/Hve fitted by an ICP whose
    paired objective is the chamfer distance itself, Ose with the hand's fit (the paper's
    sentence), Hje wrist-relative, Ote of the vertex centroid (what sdfprep's model is
    trained to predict), Pd the exact distance of the deepest hand vertex inside the object
    with a robust inside test (winding number > 0.5), Iv always computed on a grid fixed in
    the camera frame.
``alignsdf`` (zerchen/AlignSDF ``evaluate.py``, ``deep_sdf/metrics/``)
    Hse: ``ICP_T_S`` (scale and translation, equal pair weights, stops on a 10 um RMS
    improvement or a 1 mm RMS error); Hve: ``trimesh.registration.icp`` (20 one-directional
    iterations from the identity, reflection allowed); Ose: the object's own ``ICP_T_S`` fit
    (``evaluate.py --obj --optim``); Hje wrist-relative; Ote of the object's model-frame
    origin (``affine_transform[:3, 3] - coords_3d[0]``). AlignSDF publishes no Pd/Cr/Iv
    code, so those are sdfprep's (the paper's text).
``gsdf`` (zerchen/gSDF ``datasets/*/*.py::_evaluate``, ``tools/eval_contact.py``)
    No alignment at all (chamfer of the meshes as predicted), F-scores at 1/5 mm (hand) and
    5/10 mm (object), Hje in the camera frame (no root subtraction), Ote of
    ``obj_center_3d`` (ObMan: the model-frame origin; DexYCB: the centre of the rest mesh's
    bounding box, posed), and ``eval_contact.py``'s contact: libigl's winding-number signed
    distance ``(1 - 2 w) * d`` (not ``sign * d``) for Pd, contact only when some hand vertex
    has a signed distance <= 0 and the bounding boxes overlap, and Iv only then, on a grid
    anchored at the overlap box.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._optional import require
from ..errors import ConfigError, MeshError
from ..geometry.mesh import as_mesh_arrays
from ..tolerances import METRIC_SURFACE_POINTS, METRIC_VOXEL_SIZE_M
from . import metrics as M

log = logging.getLogger(__name__)

#: AlignSDF's ``ICP_T_S.run_icp_f``: at most 100 fits (``compute_trimesh_chamfer``), stop
#: when the RMS pair error improves by less than 10 um or falls below 1 mm (metres).
ALIGNSDF_ICP_MAX_ITERATIONS = 100
ALIGNSDF_ICP_STOP_IMPROVEMENT_M = 1e-5
ALIGNSDF_ICP_STOP_ERROR_M = 1e-3
#: gSDF's ``eval_contact.py``: voxel grid step of Iv (m) and the offset it adds to every hand
#: vertex before the signed-distance query (m, on each axis).
GSDF_CONTACT_RES_M = 0.005
GSDF_HAND_OFFSET_M = 1e-10
#: Grid points at most in one gSDF Iv evaluation (bounded memory: 64 M points is a 3.2 m
#: overlap box at 5 mm, far beyond any hand).
GSDF_MAX_GRID_POINTS = 64_000_000


@dataclass(frozen=True)
class Protocol:
    """One evaluation protocol: a convention per metric.

    Attributes
    ----------
    name : str
        ``sdfprep``, ``alignsdf`` or ``gsdf``.
    hand_fit : str
        Fit before Hse: ``"chamfer_icp"`` (:func:`sdfprep.train.metrics.icp_align`),
        ``"icp_t_s"`` (:func:`icp_t_s`) or ``"none"``.
    rotation_fit : str
        Fit before Hve: ``"chamfer_icp"`` (with rotation, started from the Hse fit),
        ``"trimesh_icp"`` (:func:`trimesh_icp`) or ``"none"`` (Hve not reported).
    object_fit : str
        Fit before Ose: ``"hand"`` (the hand's Hse fit), ``"own"`` (the object's own fit of
        kind ``hand_fit``) or ``"none"``.
    joints : str
        Hje: ``"wrist"`` (each set relative to its joint 0) or ``"camera"`` (as given).
    object_centre : str
        Ote's ground truth: ``"centroid"`` (posed vertex mean), ``"model_origin"`` (the
        model frame's origin) or ``"gsdf"`` (gSDF's ``obj_center_3d``: the model origin for
        ObMan, the posed rest-box centre for DexYCB).
    contact : str
        Pd, Cr, Iv: ``"sdfprep"`` (:func:`sdfprep.train.metrics.interaction_metrics`) or
        ``"gsdf"`` (:func:`gsdf_contact`).
    sampling : str
        Surface points of Hse/Hve/Ose and the F-scores: ``"paired"`` (a prediction and its
        ground truth drawn from one stream, so identical meshes score exactly 0 and a mesh
        and its similarity transform get corresponding points) or ``"independent"`` (each
        mesh from its own stream, as the references' ``trimesh.sample.sample_surface``
        calls: identical meshes score their sampling noise, ~0.004 cm^2 and F@1mm ~0.99 on
        a 4 cm sphere with 30,000 points).
    """

    name: str
    hand_fit: str
    rotation_fit: str
    object_fit: str
    joints: str
    object_centre: str
    contact: str
    sampling: str = "paired"


PROTOCOLS = {
    "sdfprep": Protocol("sdfprep", "chamfer_icp", "chamfer_icp", "hand", "wrist", "centroid",
                        "sdfprep"),
    "alignsdf": Protocol("alignsdf", "icp_t_s", "trimesh_icp", "own", "wrist", "model_origin",
                         "sdfprep", "independent"),
    "gsdf": Protocol("gsdf", "none", "none", "none", "camera", "gsdf", "gsdf", "independent"),
}


def get_protocol(protocol) -> Protocol:
    """A :class:`Protocol` from itself or its name; ConfigError for an unknown name."""
    if isinstance(protocol, Protocol):
        return protocol
    if isinstance(protocol, str) and protocol in PROTOCOLS:
        return PROTOCOLS[protocol]
    raise ConfigError(f"unknown evaluation protocol {protocol!r}; one of "
                      f"{', '.join(PROTOCOLS)}")


# --------------------------------------------------------------------------- alignments
def icp_t_s(source, target, *, max_iterations: int = ALIGNSDF_ICP_MAX_ITERATIONS,
            stop_improvement: float = ALIGNSDF_ICP_STOP_IMPROVEMENT_M,
            stop_error: float = ALIGNSDF_ICP_STOP_ERROR_M, workers: int = 1) -> M.Similarity:
    """AlignSDF's scale-and-translation ICP (``ICP_T_S.sample_mesh`` + ``run_icp_f``).

    The source is first mapped onto the target by centroid and RMS-radius matching
    (:func:`sdfprep.train.metrics.initial_alignment`); from ``s = 1, t = 0`` on those points,
    each iteration pairs every mapped source point with its nearest target point and every
    target point with the source point nearest to its inverse map, measures the RMS error
    of all pairs ``sqrt((sum d_src^2 + sum d_tgt^2) / (N + M))``, stops when it improved by
    less than ``stop_improvement`` (the fit just measured is kept, even if worse) or is below
    ``stop_error``, and otherwise solves the equally weighted least-squares ``s, t`` of all
    pairs.

    Parameters
    ----------
    source : (N, 3) array_like
        Predicted surface points, metres.
    target : (M, 3) array_like
        Ground-truth surface points, metres, same frame.
    max_iterations : int
    stop_improvement, stop_error : float
        Metres (the reference's 1e-5 and 1e-3).
    workers : int
        KD-tree query threads.

    Returns
    -------
    Similarity
        Scale and translation (rotation = identity) mapping ``source`` onto ``target``.
    """
    x0 = M._points(source, "source")
    y = M._points(target, "target")
    init = M.initial_alignment(x0, y)
    x = init.apply(x0)
    tx, ty = cKDTree(x), cKDTree(y)
    s, t = 1.0, np.zeros(3)
    previous = 1e8
    for _ in range(int(max_iterations)):
        q = s * x + t
        i_xy = ty.query(q, workers=workers)[1]
        i_yx = tx.query((y - t) / s, workers=workers)[1]
        err = float(np.sqrt((((q - y[i_xy]) ** 2).sum() + ((y - (s * x[i_yx] + t)) ** 2).sum())
                            / (len(x) + len(y))))
        if previous - err < stop_improvement:
            break
        previous = err
        if err < stop_error:
            break
        fit = M.fit_scale_translation(np.concatenate([x, x[i_yx]]),
                                      np.concatenate([y[i_xy], y]))
        s, t = fit.scale, fit.translation
    return M.Similarity(s * init.scale, np.eye(3), s * init.translation + t)


def trimesh_icp(source, target) -> np.ndarray:
    """AlignSDF's Hve alignment: ``trimesh.registration.icp(source, target)`` with its
    defaults (identity start, 20 iterations, threshold 1e-5, one-directional pairs, a
    similarity with reflection allowed).

    Parameters
    ----------
    source, target : (N, 3), (M, 3) array_like
        Metres.

    Returns
    -------
    (N, 3) float64
        The transformed source points.
    """
    import trimesh

    x = M._points(source, "source")
    y = M._points(target, "target")
    _, moved, _ = trimesh.registration.icp(x, y)
    return np.asarray(moved, np.float64)


def _fit(kind: str, source, target, workers: int) -> M.Similarity:
    if kind == "chamfer_icp":
        return M.icp_align(source, target, rotation=False, workers=workers).transform
    if kind == "icp_t_s":
        return icp_t_s(source, target, workers=workers)
    return M.Similarity.identity()


def shape_metrics(pred_hand, gt_hand, pred_obj=None, gt_obj=None, *, protocol="sdfprep",
                  n_points: int = METRIC_SURFACE_POINTS, seed: int = 0,
                  workers: int = 1) -> dict:
    """Hse, Hve, Ose and the F-scores of one sample under a protocol.

    Parameters
    ----------
    pred_hand, gt_hand : (vertices (V, 3), faces (F, 3))
        Metres, same frame (camera).
    pred_obj, gt_obj : (vertices, faces), optional
        Object meshes; Ose and the object F-scores are None without them.
    protocol : Protocol or str
    n_points, seed, workers
        As in :func:`sdfprep.train.metrics.shape_errors`; the ground truth is drawn from the
        prediction's stream (``sampling="paired"``) or from its own
        (:data:`sdfprep.train.metrics.GT_STREAM_OFFSET` further, ``"independent"``).

    Returns
    -------
    dict
        ``hse_cm2``, ``hve_cm2`` (None under a protocol without it), ``ose_cm2``,
        ``hand_scale`` (scale of the Hse fit), ``fscore_hand_1mm``, ``fscore_hand_5mm``,
        ``fscore_obj_5mm``, ``fscore_obj_10mm`` (gSDF's definition under every protocol:
        :func:`sdfprep.train.metrics.fscore` of the unaligned points).
    """
    p = get_protocol(protocol)
    gt_offset = M.GT_STREAM_OFFSET if p.sampling == "independent" else 0
    ph = M.surface_points(*pred_hand, n=n_points, seed=seed, stream=M.HAND_STREAM)
    gh = M.surface_points(*gt_hand, n=n_points, seed=seed, stream=M.HAND_STREAM + gt_offset)
    out = dict.fromkeys(("hse_cm2", "hve_cm2", "ose_cm2", "hand_scale", "fscore_hand_1mm",
                         "fscore_hand_5mm", "fscore_obj_5mm", "fscore_obj_10mm"))
    d_pg, d_gp = M.nearest_distances(ph, gh, workers=workers)
    out["fscore_hand_1mm"], out["fscore_hand_5mm"] = (
        M.fscore(d_pg, d_gp, t) for t in M.FSCORE_HAND_THRESHOLDS_M)
    hand_t = _fit(p.hand_fit, ph, gh, workers)
    out["hse_cm2"] = M.chamfer_distance(hand_t.apply(ph), gh, workers=workers) * M.CM2
    out["hand_scale"] = float(hand_t.scale)
    if p.rotation_fit == "chamfer_icp":
        out["hve_cm2"] = M.icp_align(ph, gh, rotation=True, init=hand_t,
                                     workers=workers).chamfer_m2 * M.CM2
    elif p.rotation_fit == "trimesh_icp":
        out["hve_cm2"] = M.chamfer_distance(trimesh_icp(ph, gh), gh, workers=workers) * M.CM2
    if pred_obj is not None and gt_obj is not None:
        po = M.surface_points(*pred_obj, n=n_points, seed=seed, stream=M.OBJECT_STREAM)
        go = M.surface_points(*gt_obj, n=n_points, seed=seed,
                              stream=M.OBJECT_STREAM + gt_offset)
        d_pg, d_gp = M.nearest_distances(po, go, workers=workers)
        out["fscore_obj_5mm"], out["fscore_obj_10mm"] = (
            M.fscore(d_pg, d_gp, t) for t in M.FSCORE_OBJECT_THRESHOLDS_M)
        obj_t = hand_t if p.object_fit == "hand" else _fit(
            p.hand_fit if p.object_fit == "own" else "none", po, go, workers)
        out["ose_cm2"] = M.chamfer_distance(obj_t.apply(po), go, workers=workers) * M.CM2
    return out


# --------------------------------------------------------------------------- pose errors
def joint_error(pred_joints, gt_joints, protocol="sdfprep") -> float:
    """Hje of one sample, cm: wrist-relative (sdfprep, AlignSDF ``evaluate.py --mano``) or
    in the camera frame (gSDF ``_evaluate``: ``mean |p_j - g_j|``, no root subtraction).

    Parameters
    ----------
    pred_joints, gt_joints : (21, 3) array_like
        Metres, camera frame.
    protocol : Protocol or str
    """
    if get_protocol(protocol).joints == "wrist":
        return M.hand_joint_error(pred_joints, gt_joints)
    p = np.asarray(pred_joints, dtype=np.float64)
    g = np.asarray(gt_joints, dtype=np.float64)
    for name, a in (("pred_joints", p), ("gt_joints", g)):
        if a.shape != (M.N_JOINTS, 3) or not np.isfinite(a).all():
            raise ConfigError(f"{name} must be a finite (21, 3) array, got shape {a.shape}")
    return float(np.linalg.norm(p - g, axis=1).mean() * M.CM)


def pose_rotation(object_transform) -> np.ndarray:
    """The rotation of a model -> camera transform, (3, 3) float64 (polar decomposition of
    ``T[:3, :3]``, as the build's ``object_rotation``; the rotation itself for DexYCB)."""
    from scipy.linalg import polar

    T = np.asarray(object_transform, np.float64)
    return np.asarray(polar(T[:3, :3])[0], np.float64)


def rest_box(object_vertices_cam, object_transform) -> np.ndarray:
    """The box of a posed object in its rest frame, (2, 3) float64 (lo, hi), metres.

    The rest frame is the build's ``object_rest_box`` frame: the pose's translation and
    rotation undone, ``(v - T[:3, 3]) @ R`` (:func:`pose_rotation`), its scale kept; for
    DexYCB (a rigid pose) the YCB model's own frame, where gSDF's ``cocoify_dexycb.py``
    takes ``obj_rest_mesh.bounds``.
    """
    T = np.asarray(object_transform, np.float64)
    rest = (M._points(object_vertices_cam, "object vertices") - T[:3, 3]) @ pose_rotation(T)
    return np.stack([rest.min(0), rest.max(0)])


def object_centre_wrist(protocol, *, dataset: str, centroid_wrist, object_transform,
                        wrist_cam, object_rest_box=None) -> np.ndarray | None:
    """The ground-truth object centre of Ote relative to the wrist, (3,) float64, metres,
    camera axes; None when the protocol needs a rest box that is not given.

    Parameters
    ----------
    protocol : Protocol or str
    dataset : str
        The build's dataset (``obman``, ``dexycb``, ...): gSDF's centre depends on it.
    centroid_wrist : (3,) array_like
        The posed vertex mean minus the wrist (the build's ``object_translation_wrist``).
    object_transform : (4, 4) array_like
        Model frame -> camera frame (the build's ``object_transform``).
    wrist_cam : (3,) array_like
        The wrist, camera frame.
    object_rest_box : (2, 3) array_like, optional
        :func:`rest_box` (the build's ``object_rest_box``), needed by gSDF on DexYCB.

    Returns
    -------
    (3,) float64 or None
        ``centroid``: ``centroid_wrist``; ``model_origin``: ``T[:3, 3] - wrist`` (AlignSDF's
        ``affine_transform[:3, 3] - coords_3d[0]``); ``gsdf``: the model origin for ObMan
        (``obj_corners_3d[0]`` = the transformed rest point [0, 0, 0]) and for DexYCB the
        posed box centre ``R (lo + hi) / 2 + T[:3, 3] - wrist`` (``new_t = R @ offset +
        t``).
    """
    p = get_protocol(protocol)
    if p.object_centre == "centroid":
        return np.asarray(centroid_wrist, np.float64)
    T = np.asarray(object_transform, np.float64)
    w = np.asarray(wrist_cam, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all() or w.shape != (3,):
        raise ConfigError(f"object_transform must be a finite (4, 4) matrix and wrist_cam "
                          f"(3,), got {T.shape} and {w.shape}")
    if p.object_centre == "gsdf" and dataset == "dexycb":
        if object_rest_box is None:
            return None
        box = np.asarray(object_rest_box, np.float64)
        if box.shape != (2, 3) or not np.isfinite(box).all():
            raise ConfigError(f"object_rest_box must be a finite (2, 3) array, got {box.shape}")
        return pose_rotation(T) @ (0.5 * (box[0] + box[1])) + T[:3, 3] - w
    return T[:3, 3] - w


# --------------------------------------------------------------------------- contact
def _winding_sign_type(igl):
    t = getattr(igl, "SIGNED_DISTANCE_TYPE_WINDING_NUMBER", None)
    if t is None:
        t = igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_WINDING_NUMBER
    return t


def winding_signed_distance(points, vertices, faces) -> np.ndarray:
    """libigl's winding-number signed distance, (N,) float64, metres.

    ``igl.signed_distance`` with ``SIGNED_DISTANCE_TYPE_WINDING_NUMBER``, which is what
    gSDF's ``igl.signed_distance(P, V, F, return_normals=False)`` computes (the binding's
    default ``SIGNED_DISTANCE_TYPE_DEFAULT`` takes libigl's winding-number branch): the
    exact unsigned distance times ``1 - 2 w`` (w the generalised winding number), so on a
    closed mesh ``-d`` inside and ``+d`` outside, but on an open mesh a fraction of ``d``.
    """
    igl = require("igl")
    p = np.ascontiguousarray(points, np.float64)
    if len(p) == 0:
        return np.zeros(0)
    s = igl.signed_distance(p, np.ascontiguousarray(vertices, np.float64),
                            np.ascontiguousarray(faces, np.int64),
                            sign_type=_winding_sign_type(igl))[0]
    return np.asarray(s, np.float64).reshape(-1)


def gsdf_grid(lo, hi, res: float = GSDF_CONTACT_RES_M) -> np.ndarray:
    """gSDF's ``uniform_box_sampling`` grid over the box ``[lo, hi]``, (K, 3) float64.

    Per axis, ``n = int((hi - lo + 2 res) / res) + 1`` points starting at ``lo - res``
    (rounded to float32), each the previous plus ``res`` in float32 arithmetic (the
    reference accumulates a float32 torch tensor), then widened to float64 as libigl reads
    them.

    Raises
    ------
    MeshError
        A box that would need more than :data:`GSDF_MAX_GRID_POINTS` points.
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    step = np.float32(res)
    axes = []
    for a, b in zip(lo - res, hi + res, strict=True):
        n = int((b - a) / res) + 1
        axes.append(n)
    if int(np.prod(axes)) > GSDF_MAX_GRID_POINTS:
        raise MeshError(f"intersection-volume grid of {axes} points exceeds "
                        f"{GSDF_MAX_GRID_POINTS}: the meshes' overlap box is too large "
                        f"({(hi - lo).tolist()} m)")
    coords = []
    for start, n in zip(lo - res, axes, strict=True):
        seq = np.full(n, step, np.float32)
        seq[0] = np.float32(start)
        coords.append(np.add.accumulate(seq, dtype=np.float32).astype(np.float64))
    grid = np.meshgrid(*coords, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def gsdf_contact(hand_vertices, hand_faces, object_vertices, object_faces,
                 res: float = GSDF_CONTACT_RES_M) -> tuple[float, bool, float]:
    """Pd, contact and Iv of one pair as gSDF's ``tools/eval_contact.py::contact_calc``.

    * ``S`` = :func:`winding_signed_distance` of the hand vertices (each shifted by
      :data:`GSDF_HAND_OFFSET_M`) to the object; ``S.min() > 0``: no contact, Pd = Iv = 0;
    * otherwise the bounding boxes' overlap (strictly positive on every axis, or no
      contact, Pd = Iv = 0); contact, ``Pd = |S.min()|``, and Iv counts the points of
      :func:`gsdf_grid` over the overlap box whose signed distance is < 0 to the hand and
      then to the object, times ``res^3``.

    Parameters
    ----------
    hand_vertices, hand_faces, object_vertices, object_faces
        Metres, same frame.
    res : float
        Grid step, metres.

    Returns
    -------
    pd_cm : float
    contact : bool
    iv_cm3 : float
    """
    hv, hf = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    ov, of = as_mesh_arrays(object_vertices, object_faces, "object")
    s_min = float(winding_signed_distance(hv + GSDF_HAND_OFFSET_M, ov, of).min())
    if s_min > 0:
        return 0.0, False, 0.0
    lo = np.maximum(hv.min(0), ov.min(0))
    hi = np.minimum(hv.max(0), ov.max(0))
    if not (hi > lo).all():
        return 0.0, False, 0.0
    xyz = gsdf_grid(lo, hi, res)
    in_hand = xyz[winding_signed_distance(xyz, hv, hf) < 0]
    count = int((winding_signed_distance(in_hand, ov, of) < 0).sum()) if len(in_hand) else 0
    return abs(s_min) * M.CM, True, float(count * res ** 3 * M.CM3)


def interaction(hand_vertices, hand_faces, object_vertices, object_faces, *, protocol="sdfprep",
                voxel_size: float = METRIC_VOXEL_SIZE_M) -> M.Interaction:
    """Pd, Cr, Iv (and sdfprep's collision flag, under every protocol) of one pair."""
    it = M.interaction_metrics(hand_vertices, hand_faces, object_vertices, object_faces,
                               voxel_size=voxel_size)
    if get_protocol(protocol).contact == "sdfprep":
        return it
    pd, contact, iv = gsdf_contact(hand_vertices, hand_faces, object_vertices, object_faces)
    return M.Interaction(pd, contact, iv, it.collision)
