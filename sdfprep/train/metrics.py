"""The evaluation metrics of AlignSDF (Chen et al., ECCV 2022), as pure numpy/scipy functions.

Inputs are metres in one frame (sdfprep: the camera frame, OpenCV axes); every metric is
returned in the paper's unit. Definitions (``docs/train.md``, "Metrics", says where the paper
is ambiguous and what sdfprep does):

=========  ======  ===========================================================================
metric     unit    per sample
=========  ======  ===========================================================================
Hse        cm^2    chamfer distance (:func:`chamfer_distance`: mean squared nearest-neighbour
                   distance predicted -> ground truth plus ground truth -> predicted) between
                   30,000 points on each hand mesh, after fitting a scale and a translation
                   of the predicted points to the ground truth (:func:`icp_align`)
Hve        cm^2    the same after fitting scale, translation and rotation (Procrustes, ICP
                   started from the Hse fit)
Ose        cm^2    chamfer distance of the object meshes after applying the **hand's** Hse
                   scale and translation to the predicted object (no fit of its own)
Hje        cm      mean over the 21 joints of the distance between predicted and true joints,
                   each relative to its own wrist (joint 0)
Ote        cm      distance between predicted and true object centroid, relative to the wrist
Pd         cm      deepest hand vertex inside the object (its distance to the object surface),
                   0 when no hand vertex is inside
Cr         -       1 when Pd > 0 (the summary is the fraction of samples)
Iv         cm^3    volume of the 0.5 cm voxels whose centres lie inside both meshes
=========  ======  ===========================================================================

Sampling is deterministic: :func:`surface_points` draws from a generator seeded by
``(seed, stream)``, and a predicted mesh and its ground truth are sampled with the same
stream, so identical meshes give exactly 0 and a mesh and its similarity transform give
exactly 0 after the alignment (the reference samples both at random, with a noise floor of
the order of the point spacing squared).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigError, MeshError
from ..geometry.mesh import as_mesh_arrays, triangle_areas
from ..geometry.sampling import sample_surface
from ..tolerances import (
    ICP_ABS_TOL_M2,
    ICP_MAX_ITERATIONS,
    ICP_REL_TOL,
    METRIC_SURFACE_POINTS,
    METRIC_VOXEL_SIZE_M,
)

log = logging.getLogger(__name__)

#: Metres -> centimetres, and its square and cube (the paper's units).
CM = 100.0
CM2 = CM * CM
CM3 = CM * CM * CM
#: Sampling streams: a predicted mesh and its ground truth share one.
HAND_STREAM, OBJECT_STREAM = 0, 1
#: Added to a stream for a ground truth sampled independently of its prediction (the
#: AlignSDF and gSDF protocols, :mod:`sdfprep.train.protocols`).
GT_STREAM_OFFSET = 2
#: Joints of a hand (the datasets' order, 0 = wrist).
N_JOINTS = 21


# --------------------------------------------------------------------------- sampling
def surface_points(vertices, faces, n: int = METRIC_SURFACE_POINTS, seed: int = 0,
                   stream: int = 0) -> np.ndarray:
    """``n`` area-weighted uniform random points on a mesh surface, deterministic.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Metres (any frame; the points are in the same one).
    faces : (F, 3) array_like of int
    n : int
        Points (the paper's 30,000).
    seed, stream : int
        The generator is ``PCG64(SeedSequence([seed, stream]))``: the same ``(seed,
        stream)`` on two meshes with the same faces gives corresponding points.

    Returns
    -------
    (n, 3) float64

    Raises
    ------
    MeshError
        An invalid mesh or one whose total area is 0.
    ConfigError
        ``n`` < 1.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ConfigError(f"number of surface points must be a positive integer, got {n!r}")
    v, f = as_mesh_arrays(vertices, faces)
    if not triangle_areas(v, f).sum() > 0:
        raise MeshError("mesh has zero surface area: no points to sample")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(stream)])))
    return sample_surface(v, f, int(n), rng)[0]


def _points(a, name: str) -> np.ndarray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ConfigError(f"{name} must be a non-empty (N, 3) array, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ConfigError(f"{name} has NaN or infinite coordinates")
    return p


# --------------------------------------------------------------------------- chamfer
def chamfer_distance(a, b, workers: int = 1) -> float:
    """Symmetric chamfer distance of two point sets: the SUM of the two mean SQUARED
    nearest-neighbour distances.

    ``CD(A, B) = mean_{a in A} min_{b in B} |a - b|^2 + mean_{b in B} min_{a in A} |a - b|^2``
    (DeepSDF's and AlignSDF's ``compute_trimesh_chamfer``).

    Parameters
    ----------
    a : (N, 3) array_like of float
    b : (M, 3) array_like of float
        Same frame and unit.
    workers : int
        Threads of the KD-tree queries (-1: all cores).

    Returns
    -------
    float
        In the input unit squared (metres in -> m^2; multiply by :data:`CM2` for cm^2).
    """
    a = _points(a, "a")
    b = _points(b, "b")
    d_ab = cKDTree(b).query(a, workers=workers)[0]
    d_ba = cKDTree(a).query(b, workers=workers)[0]
    return float(np.mean(d_ab * d_ab) + np.mean(d_ba * d_ba))


# --------------------------------------------------------------------------- alignment
@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation`` (metres in, metres out).

    Attributes
    ----------
    scale : float
        > 0, dimensionless.
    rotation : (3, 3) float64
        A proper rotation (det +1); the identity for scale-and-translation fits.
    translation : (3,) float64
        Metres.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> Similarity:
        return cls(1.0, np.eye(3), np.zeros(3))

    def apply(self, points) -> np.ndarray:
        """(N, 3) -> (N, 3) float64: the transformed points."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * (p @ self.rotation.T) + self.translation

    def inverse_apply(self, points) -> np.ndarray:
        """(N, 3) -> (N, 3) float64: the inverse map."""
        p = np.asarray(points, dtype=np.float64)
        return ((p - self.translation) @ self.rotation) / self.scale

    def as_dict(self) -> dict:
        return {"scale": float(self.scale), "rotation": self.rotation.tolist(),
                "translation_m": self.translation.tolist()}


def _weighted_means(x, y, w):
    return (w[:, None] * x).sum(0), (w[:, None] * y).sum(0)


def fit_scale_translation(source, target, weights=None) -> Similarity:
    """Least-squares scale and translation of paired points: min sum w |s x + t - y|^2.

    Parameters
    ----------
    source, target : (N, 3) array_like
        Paired points (row i of ``source`` maps to row i of ``target``), metres.
    weights : (N,) array_like, optional
        Non-negative pair weights (default equal).

    Returns
    -------
    Similarity
        Rotation = identity; ``s = sum w (x - mx).(y - my) / sum w |x - mx|^2``,
        ``t = my - s mx`` (weighted means).

    Raises
    ------
    MeshError
        Degenerate input (all source points equal) or a non-positive optimal scale.
    """
    x, y, w = _paired(source, target, weights)
    mx, my = _weighted_means(x, y, w)
    xc, yc = x - mx, y - my
    var = float((w * (xc * xc).sum(1)).sum())
    if not var > 0:
        raise MeshError("scale fit: the source points are all equal")
    s = float((w * (xc * yc).sum(1)).sum()) / var
    if not s > 0:
        raise MeshError(f"scale fit: the optimal scale is {s:.3g} (<= 0); the meshes do not "
                        "correspond")
    return Similarity(s, np.eye(3), my - s * mx)


def fit_similarity(source, target, weights=None) -> Similarity:
    """Least-squares similarity (Umeyama 1991, no reflection) of paired points.

    Minimises ``sum w |s R x + t - y|^2`` over s > 0, R in SO(3), t.

    Parameters
    ----------
    source, target : (N, 3) array_like
        Paired points, metres.
    weights : (N,) array_like, optional

    Returns
    -------
    Similarity

    Raises
    ------
    MeshError
        Degenerate input (all source points equal).
    """
    x, y, w = _paired(source, target, weights)
    mx, my = _weighted_means(x, y, w)
    xc, yc = x - mx, y - my
    var = float((w * (xc * xc).sum(1)).sum())
    if not var > 0:
        raise MeshError("similarity fit: the source points are all equal")
    cov = (w[:, None] * yc).T @ xc
    u, d, vt = np.linalg.svd(cov)
    sign = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2] = -1.0
    r = (u * sign) @ vt
    s = float((d * sign).sum()) / var
    if not s > 0:
        raise MeshError(f"similarity fit: the optimal scale is {s:.3g} (<= 0)")
    return Similarity(s, r, my - s * (r @ mx))


def _paired(source, target, weights):
    x = _points(source, "source")
    y = _points(target, "target")
    if x.shape != y.shape:
        raise ConfigError(f"paired fit: source {x.shape} and target {y.shape} differ")
    w = np.full(len(x), 1.0 / len(x)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (len(x),) or not (w >= 0).all() or not w.sum() > 0:
        raise ConfigError("paired fit: weights must be (N,) non-negative, not all 0")
    return x, y, w / w.sum()


def initial_alignment(source, target) -> Similarity:
    """Centroid and RMS-radius matching of two point sets (the reference ICP's start).

    ``s0 = rms(target - mean(target)) / rms(source - mean(source))``,
    ``t0 = mean(target) - s0 mean(source)``, rotation = identity.
    """
    x = _points(source, "source")
    y = _points(target, "target")
    mx, my = x.mean(0), y.mean(0)
    rx = np.sqrt(((x - mx) ** 2).sum(1).mean())
    ry = np.sqrt(((y - my) ** 2).sum(1).mean())
    if not rx > 0:
        raise MeshError("alignment: the source points are all equal")
    s0 = float(ry / rx)
    return Similarity(s0, np.eye(3), my - s0 * mx)


@dataclass(frozen=True)
class Alignment:
    """Result of :func:`icp_align`.

    Attributes
    ----------
    transform : Similarity
        Maps the source (predicted) points onto the target (ground truth).
    chamfer_m2 : float
        :func:`chamfer_distance` of ``transform(source)`` and ``target``, m^2.
    iterations : int
        Fit steps taken.
    """

    transform: Similarity
    chamfer_m2: float
    iterations: int


def icp_align(source, target, *, rotation: bool, init: Similarity | None = None,
              max_iterations: int = ICP_MAX_ITERATIONS, workers: int = 1) -> Alignment:
    """Fit a similarity of ``source`` onto ``target`` minimising their chamfer distance (ICP).

    Each iteration pairs every transformed source point with its nearest target point and
    every target point with its nearest transformed source point, then solves the weighted
    least-squares fit of all pairs (weights ``1/N`` and ``1/M``, so the paired objective at
    the current transform IS :func:`chamfer_distance`); both steps never increase it. It
    stops when a step lowers the chamfer distance by less than ``max(ICP_ABS_TOL_M2,
    ICP_REL_TOL * chamfer)`` or after ``max_iterations`` fits, and returns the best
    transform seen.

    Parameters
    ----------
    source : (N, 3) array_like
        Points on the predicted mesh, metres.
    target : (M, 3) array_like
        Points on the ground-truth mesh, metres, same frame.
    rotation : bool
        False: scale and translation only (Hse); True: scale, rotation, translation (Hve).
    init : Similarity, optional
        Start (default :func:`initial_alignment`, as the reference).
    max_iterations : int
    workers : int
        KD-tree query threads.

    Returns
    -------
    Alignment
    """
    x = _points(source, "source")
    y = _points(target, "target")
    tx, ty = cKDTree(x), cKDTree(y)
    wx, wy = 1.0 / len(x), 1.0 / len(y)
    weights = np.concatenate([np.full(len(x), wx), np.full(len(y), wy)])
    fit = fit_similarity if rotation else fit_scale_translation

    def evaluate(t: Similarity):
        xt = t.apply(x)
        d_xy, i_xy = ty.query(xt, workers=workers)
        # nearest transformed source point of each target point: a similarity preserves
        # nearest neighbours, so query the source tree with the inverse-mapped targets
        i_yx = tx.query(t.inverse_apply(y), workers=workers)[1]
        d_yx = np.linalg.norm(xt[i_yx] - y, axis=1)
        return float(np.mean(d_xy * d_xy) + np.mean(d_yx * d_yx)), i_xy, i_yx

    t = init if init is not None else initial_alignment(x, y)
    cost, i_xy, i_yx = evaluate(t)
    steps = 0
    for _ in range(int(max_iterations)):
        src = np.concatenate([x, x[i_yx]])
        dst = np.concatenate([y[i_xy], y])
        t_new = fit(src, dst, weights)
        steps += 1
        cost_new, i_xy_new, i_yx_new = evaluate(t_new)
        improved = cost - cost_new
        if cost_new <= cost:
            t, i_xy, i_yx = t_new, i_xy_new, i_yx_new
        if improved < max(ICP_ABS_TOL_M2, ICP_REL_TOL * cost):
            cost = min(cost, cost_new)
            break
        cost = cost_new
    return Alignment(t, float(cost), steps)


# --------------------------------------------------------------------------- shape errors
@dataclass(frozen=True)
class ShapeErrors:
    """Hse, Hve and Ose of one sample (cm^2) and the fits behind them.

    Attributes
    ----------
    hse_cm2 : float
        Hand chamfer distance after the scale-and-translation fit.
    hve_cm2 : float
        Hand chamfer distance after the scale-rotation-translation fit.
    ose_cm2 : float or None
        Object chamfer distance after the hand's scale-and-translation fit (None without
        object meshes).
    hand_fit, procrustes_fit : Alignment
        The two hand fits (predicted -> ground truth, metres).
    """

    hse_cm2: float
    hve_cm2: float
    ose_cm2: float | None
    hand_fit: Alignment
    procrustes_fit: Alignment


def shape_errors(pred_hand, gt_hand, pred_obj=None, gt_obj=None, *,
                 n_points: int = METRIC_SURFACE_POINTS, seed: int = 0,
                 workers: int = 1) -> ShapeErrors:
    """Hse, Hve and Ose of one sample.

    Parameters
    ----------
    pred_hand, gt_hand : (vertices (V, 3), faces (F, 3))
        Predicted and ground-truth hand meshes, metres, same frame (camera).
    pred_obj, gt_obj : (vertices, faces), optional
        Predicted and ground-truth object meshes, same frame; Ose is None without them.
    n_points : int
        Points sampled on each mesh (30,000).
    seed : int
        Sampling seed; the hand pair shares stream :data:`HAND_STREAM`, the object pair
        :data:`OBJECT_STREAM`.
    workers : int
        KD-tree query threads.

    Returns
    -------
    ShapeErrors
    """
    ph = surface_points(*pred_hand, n=n_points, seed=seed, stream=HAND_STREAM)
    gh = surface_points(*gt_hand, n=n_points, seed=seed, stream=HAND_STREAM)
    st = icp_align(ph, gh, rotation=False, workers=workers)
    proc = icp_align(ph, gh, rotation=True, init=st.transform, workers=workers)
    ose = None
    if pred_obj is not None and gt_obj is not None:
        po = surface_points(*pred_obj, n=n_points, seed=seed, stream=OBJECT_STREAM)
        go = surface_points(*gt_obj, n=n_points, seed=seed, stream=OBJECT_STREAM)
        ose = chamfer_distance(st.transform.apply(po), go, workers=workers) * CM2
    return ShapeErrors(st.chamfer_m2 * CM2, proc.chamfer_m2 * CM2, ose, st, proc)


# --------------------------------------------------------------------------- pose errors
def hand_joint_error(pred_joints, gt_joints) -> float:
    """Hje of one sample: mean wrist-relative joint error, cm.

    Parameters
    ----------
    pred_joints, gt_joints : (21, 3) array_like
        Metres, camera axes (any origin: each set is taken relative to its joint 0).

    Returns
    -------
    float
        ``mean_j |(p_j - p_0) - (g_j - g_0)| * 100`` over the 21 joints (joint 0 included,
        where the error is 0 by construction, as in the reference).
    """
    p = np.asarray(pred_joints, dtype=np.float64)
    g = np.asarray(gt_joints, dtype=np.float64)
    for name, a in (("pred_joints", p), ("gt_joints", g)):
        if a.shape != (N_JOINTS, 3) or not np.isfinite(a).all():
            raise ConfigError(f"{name} must be a finite (21, 3) array, got shape {a.shape}")
    return float(np.linalg.norm((p - p[0]) - (g - g[0]), axis=1).mean() * CM)


def object_translation_error(pred_translation, gt_translation) -> float:
    """Ote of one sample: distance of the wrist-relative object centroids, cm.

    Parameters
    ----------
    pred_translation, gt_translation : (3,) array_like
        Object centroid minus the wrist, metres, camera axes.

    Returns
    -------
    float
        ``|pred - gt| * 100``.
    """
    p = np.asarray(pred_translation, dtype=np.float64)
    g = np.asarray(gt_translation, dtype=np.float64)
    for name, a in (("pred_translation", p), ("gt_translation", g)):
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ConfigError(f"{name} must be a finite (3,) vector, got shape {a.shape}")
    return float(np.linalg.norm(p - g) * CM)


# --------------------------------------------------------------------------- interaction
def _mesh_sdf(vertices, faces, name: str):
    from ..geometry.signed import MeshSDF

    return MeshSDF(vertices, faces, name=name)


def penetration_depth(hand_vertices, hand_faces, object_vertices, object_faces,
                      object_sdf=None) -> float:
    """Pd of one sample: the deepest hand vertex inside the object, cm.

    Parameters
    ----------
    hand_vertices : (V, 3) array_like
        Metres (the hand's faces are validated but the measure uses vertices only).
    hand_faces : (F, 3) array_like of int
    object_vertices, object_faces : the object mesh, metres, same frame.
    object_sdf : MeshSDF, optional
        The object's prebuilt signed-distance structure.

    Returns
    -------
    float
        ``max(0, max_{v in hand vertices, v inside object} dist(v, object surface)) * 100``;
        inside = sdfprep's signed distance < 0 (generalised winding number > 0.5), the
        distance exact (nearest triangle).
    """
    hv, _ = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    osdf = object_sdf or _mesh_sdf(object_vertices, object_faces, "object")
    d = osdf.query(hv).distance
    return float(max(0.0, -float(d.min())) * CM)


def voxel_centres(lo, hi, voxel_size: float) -> np.ndarray:
    """Centres of the voxels of the grid ``(i + 1/2) * voxel_size`` (per axis, integer i)
    that lie in the box ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : (3,) array_like
        Box corners, metres.
    voxel_size : float
        Metres.

    Returns
    -------
    (K, 3) float64
        Metres; empty when the box is empty.
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    first = np.ceil(lo / voxel_size - 0.5).astype(np.int64)
    last = np.floor(hi / voxel_size - 0.5).astype(np.int64)
    if (last < first).any():
        return np.zeros((0, 3))
    axes = [(np.arange(a, b + 1) + 0.5) * voxel_size for a, b in zip(first, last, strict=True)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def intersection_volume(hand_vertices, hand_faces, object_vertices, object_faces, *,
                        voxel_size: float = METRIC_VOXEL_SIZE_M, hand_sdf=None,
                        object_sdf=None) -> float:
    """Iv of one sample: volume of the voxels inside both the hand and the object, cm^3.

    Both meshes are voxelised as solids on one grid fixed in their frame: voxel centres at
    ``(i + 1/2) * voxel_size`` along each axis (integer i); a voxel belongs to a mesh when
    its centre is inside it (sdfprep's signed distance < 0). Only the overlap of the two
    bounding boxes is visited.

    Parameters
    ----------
    hand_vertices, hand_faces, object_vertices, object_faces
        The two meshes, metres, same frame.
    voxel_size : float
        Voxel edge, metres (the paper's 0.5 cm).
    hand_sdf, object_sdf : MeshSDF, optional
        Prebuilt signed-distance structures of the same meshes.

    Returns
    -------
    float
        ``count * voxel_size^3 * 1e6`` (cm^3).
    """
    if not (isinstance(voxel_size, (int, float)) and voxel_size > 0):
        raise ConfigError(f"voxel_size must be > 0 (metres), got {voxel_size!r}")
    hv, hf = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    ov, of = as_mesh_arrays(object_vertices, object_faces, "object")
    lo = np.maximum(hv.min(0), ov.min(0))
    hi = np.minimum(hv.max(0), ov.max(0))
    centres = voxel_centres(lo, hi, float(voxel_size))
    if len(centres) == 0:
        return 0.0
    osdf = object_sdf or _mesh_sdf(ov, of, "object")
    inside = centres[osdf.query(centres).distance < 0]
    if len(inside) == 0:
        return 0.0
    hsdf = hand_sdf or _mesh_sdf(hv, hf, "hand")
    count = int((hsdf.query(inside).distance < 0).sum())
    return float(count * float(voxel_size) ** 3 * CM3)


@dataclass(frozen=True)
class Interaction:
    """The physical-plausibility metrics of one predicted hand-object pair.

    Attributes
    ----------
    pd_cm : float
        Penetration depth (:func:`penetration_depth`).
    contact : bool
        ``pd_cm > 0``: what Cr counts.
    iv_cm3 : float
        Intersection volume (:func:`intersection_volume`).
    collision : bool
        The solids overlap (surfaces intersect, fcl, or one contains the other): the
        appendix's "trimesh collision" reading of contact, reported beside Cr.
    """

    pd_cm: float
    contact: bool
    iv_cm3: float
    collision: bool


def interaction_metrics(hand_vertices, hand_faces, object_vertices, object_faces, *,
                        voxel_size: float = METRIC_VOXEL_SIZE_M) -> Interaction:
    """Pd, Cr, Iv and the collision flag of one hand-object pair (metres, same frame)."""
    from ..geometry.contact import contact_distances

    hsdf = _mesh_sdf(hand_vertices, hand_faces, "hand")
    osdf = _mesh_sdf(object_vertices, object_faces, "object")
    pd = penetration_depth(hsdf.vertices, hsdf.faces, osdf.vertices, osdf.faces,
                           object_sdf=osdf)
    iv = intersection_volume(hsdf.vertices, hsdf.faces, osdf.vertices, osdf.faces,
                             voxel_size=voxel_size, hand_sdf=hsdf, object_sdf=osdf)
    cd = contact_distances(hsdf.vertices, hsdf.faces, osdf.vertices, osdf.faces,
                           hand_single=hsdf.single, object_single=osdf.single)
    return Interaction(pd, pd > 0.0, iv, bool(cd.intersecting))


# --------------------------------------------------------------------------- F-scores
#: gSDF's F-score thresholds (``_evaluate``: 0.1, 0.5 and 1.0 on points in cm), metres.
FSCORE_HAND_THRESHOLDS_M = (0.001, 0.005)
FSCORE_OBJECT_THRESHOLDS_M = (0.005, 0.01)


def nearest_distances(a, b, workers: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Both directed nearest-neighbour distances of two point sets.

    Parameters
    ----------
    a : (N, 3) array_like
    b : (M, 3) array_like
        Same frame and unit.
    workers : int
        KD-tree query threads.

    Returns
    -------
    d_ab : (N,) float64
        Distance of each point of ``a`` to its nearest point of ``b`` (input unit).
    d_ba : (M,) float64
        The same from ``b`` to ``a``.
    """
    a = _points(a, "a")
    b = _points(b, "b")
    return (cKDTree(b).query(a, workers=workers)[0], cKDTree(a).query(b, workers=workers)[0])


def fscore(d_pred_to_gt, d_gt_to_pred, threshold: float) -> float:
    """F-score at one threshold: harmonic mean of precision and recall.

    ``precision = mean(d_pred_to_gt < threshold)`` (predicted points within the threshold of
    the ground truth), ``recall = mean(d_gt_to_pred < threshold)``, both strict, and
    ``F = 2 P R / (P + R)`` (0 when both are 0). gSDF's ``_evaluate`` adds 1e-7 to the
    denominator, which changes F by less than 1e-7 relative.

    Parameters
    ----------
    d_pred_to_gt : (N,) array_like
        Nearest-neighbour distances, predicted points -> ground-truth points.
    d_gt_to_pred : (M,) array_like
        The other direction, same unit.
    threshold : float
        Same unit as the distances.

    Returns
    -------
    float
        In [0, 1].
    """
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold > 0):
        raise ConfigError(f"F-score threshold must be a finite number > 0, got {threshold!r}")
    dp = np.asarray(d_pred_to_gt, np.float64)
    dr = np.asarray(d_gt_to_pred, np.float64)
    if dp.ndim != 1 or dr.ndim != 1 or len(dp) == 0 or len(dr) == 0:
        raise ConfigError("F-score needs two non-empty 1-D arrays of distances")
    p = float(np.mean(dp < threshold))
    r = float(np.mean(dr < threshold))
    return 0.0 if p + r == 0 else 2.0 * p * r / (p + r)
