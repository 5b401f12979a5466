"""The AlignSDF losses (the paper's Eqs. 1, 2, 4, 6 and 7), weighted by :class:`TrainConfig`.

``L = L_hand + L_obj + L_rec`` with

* ``L_rec = w_hand_sdf L1(clamp(SDF_h), clamp(sdf_hand)) + w_obj_sdf L1(clamp(SDF_o),
  clamp(sdf_obj))``: mean absolute error of the SDFs clamped to ``[-clamp, clamp]``, network
  units (the Dataset's ``sdf_l1_loss``);
* ``L_hand = w_joints MSE(joints) + w_shape_reg mean(beta^2) + w_pose_reg mean(theta^2)``:
  the 21 wrist-relative joints in metres (``joints_wrist``), the predicted betas pulled to
  the mean shape (0) and the predicted articulation relative to the MANO mean pulled to 0;
* ``L_obj = w_translation MSE(t_o)``: the wrist-relative object translation, metres
  (``object_translation_wrist``, the Dataset's target: object vertex centroid minus wrist).

MSE = mean over all elements, as ``torch.nn.MSELoss`` (AlignSDF's code). Model (c) has no
object terms.
"""

from __future__ import annotations

from .._optional import require
from .dataset import sdf_l1_loss

torch = require("torch")

#: Names of the unweighted terms returned by :func:`alignsdf_losses` (besides "sdf", "total").
TERMS = ("hand_sdf", "obj_sdf", "joints", "shape_reg", "pose_reg", "translation")


def alignsdf_losses(out: dict, batch: dict, config, all_points: bool = False) -> dict:
    """Every loss term of one batch.

    Parameters
    ----------
    out : dict
        :meth:`AlignSDF.forward`'s result for ``batch`` (with the same ``all_points``).
    batch : dict
        The collated Dataset batch: ``hand_points``, ``obj_points`` (B, N, 5) network units,
        ``joints_wrist`` (B, 21, 3) metres, ``object_translation_wrist`` (B, 3) metres.
    config : TrainConfig
        Weights (``*_weight``) and ``clamp``.
    all_points : bool
        The SDFs were predicted at all points (hand then object blocks): each loss uses the
        matching column of every point.

    Returns
    -------
    dict of 0-d tensors
        The unweighted terms of :data:`TERMS` (the object ones only for model g), ``sdf``
        (= L_rec, weighted) and ``total`` (the weighted sum, what is minimised).
    """
    enc = out["encoding"]
    dev = enc.latent.device
    hp = batch["hand_points"].to(dev, torch.float32)
    op = batch["obj_points"].to(dev, torch.float32)
    if all_points:
        both = torch.cat([hp, op], 1)
        hand_target, obj_target = both[..., 3], both[..., 4]
    else:
        hand_target, obj_target = hp[..., 3], op[..., 4]
    w = config.loss_weights()
    terms = {"hand_sdf": sdf_l1_loss(out["hand_sdf"], hand_target, config.clamp)}
    joints = batch["joints_wrist"].to(dev, torch.float32)
    terms["joints"] = torch.mean((enc.joints_wrist - joints) ** 2)
    terms["shape_reg"] = torch.mean(enc.betas ** 2)
    terms["pose_reg"] = torch.mean(enc.hand_pose ** 2)
    if out["obj_sdf"] is not None:
        terms["obj_sdf"] = sdf_l1_loss(out["obj_sdf"], obj_target, config.clamp)
        t = batch["object_translation_wrist"].to(dev, torch.float32)
        terms["translation"] = torch.mean((enc.object_translation_wrist - t) ** 2)
    sdf = w["hand_sdf"] * terms["hand_sdf"]
    if "obj_sdf" in terms:
        sdf = sdf + w["obj_sdf"] * terms["obj_sdf"]
    total = sdf
    for name in ("joints", "shape_reg", "pose_reg", "translation"):
        if name in terms:
            total = total + w[name] * terms[name]
    return {**terms, "sdf": sdf, "total": total}


__all__ = ["alignsdf_losses", "TERMS"]
