"""One sample through the pipeline: wrist frame, filters, sampling, the arrays a shard stores.

Frames: the reader gives camera-frame meshes (OpenCV axes, metres); everything stored is in
the **wrist frame**: origin at MANO joint 0 (the wrist), camera axes, metres. Signed distances
are in metres, negative inside.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..datasets.base import HandObjectSample
from ..filters import Rejection, implausible_hand
from ..geometry.contact import contact_measures
from ..geometry.double_sided import DoubleSidedCache, DoubleSidedResult
from ..geometry.mesh import rotation_and_scale
from ..geometry.sampling import NOISE_UNIFORM, SOURCE_HAND, SOURCE_OBJECT, sample_sdf
from ..geometry.signed import MeshSDF
from ..mano.labels import point_part_labels
from ..store.sample import StoredSample
from .config import BuildConfig, sample_seed

log = logging.getLogger(__name__)

@dataclass
class SampleOutcome:
    """What processing one input sample produced.

    ``status`` is "kept" (``stored`` holds what the shard stores), "rejected" (a filter said
    no; ``reason`` says which and why) or "failed" (an error; ``reason`` is the message).
    ``measures`` holds the filters' measurements of every sample that got that far (kept or
    rejected: contact, double-sided ratios, twin faces, inside fractions, radii), which the
    shard record keeps (:class:`~sdfprep.store.records.SampleEntry`).
    """

    sample_id: str
    status: str
    reason: str = ""
    stored: StoredSample | None = None
    measures: dict = field(default_factory=dict)
    seconds: float = 0.0


def _ds_record(result: DoubleSidedResult | None) -> list[float]:
    if result is None:
        return [0.0, 0.0, 0.0]  # proven (closed, outward): no back face is visible
    return [result.wrong_obs_ratio, result.bad_tri_ratio, 1.0]


def _twin_record(mesh: MeshSDF) -> list[int]:
    t = mesh.twins
    return [t.twin_sets, t.opposite_sets, t.reoriented_faces, t.dropped_faces, t.sheet_faces]


def _inside_fraction(s, source: int, sdf: np.ndarray) -> float:
    """Fraction of the points drawn near one mesh's surface (both noise levels) inside it."""
    near = (s.source_mesh == source) & (s.noise_level != NOISE_UNIFORM)
    return float((sdf[near] < 0).mean()) if near.any() else 0.0


def process_sample(sample: HandObjectSample, config: BuildConfig,
                   ds_cache: DoubleSidedCache, threads: int | None = None) -> SampleOutcome:
    """Filter and sample one hand-object pair; see :class:`SampleOutcome`.

    Raises whatever the geometry raises for unusable meshes (the caller records failures).
    """
    t0 = time.perf_counter()
    flags: list[str] = []
    measures: dict = {"wrist_discrepancy": sample.wrist_discrepancy,
                      "warnings": list(sample.warnings),
                      "object_model_id": sample.object_model_id}

    def refuse(reason: str) -> SampleOutcome | None:
        """The rejection, or None when filters only flag (a build of a published id list):
        the sample is then built anyway and the first such reason is its ``flag``."""
        if config.flag_only:
            flags.append(reason)
            return None
        return SampleOutcome(sample.sample_id, "rejected", reason, measures=measures,
                             seconds=time.perf_counter() - t0)

    # A hand annotation whose joints and mesh describe different hands (a zeroed or corrupt
    # file) is rejected before any mesh work: its wrist frame would be wrong.
    why = (implausible_hand(sample.dataset, sample.wrist_discrepancy)
           if config.check_plausibility else None)
    if why is not None:
        out = refuse(Rejection.IMPLAUSIBLE_HAND.reason(why))
        if out is not None:
            return out
    wrist = np.asarray(sample.hand_joints[0], np.float64)
    hand_v = sample.hand_vertices - wrist
    obj_v = sample.object_vertices - wrist
    hand = MeshSDF(hand_v, sample.hand_faces, name=f"{sample.sample_id} hand")
    obj = MeshSDF(obj_v, sample.object_faces, name=f"{sample.sample_id} object")

    # Double-sided test. The object is tested on its rest mesh (cached per model). A closed,
    # outward-oriented hand cannot show a back face to any outside ray (the first crossing
    # from outside always enters the solid), so it passes by proof without casting rays.
    obj_ds = ds_cache.test(sample.object_rest_vertices, sample.object_faces,
                           name=sample.object_model_id)
    hand_ds = None
    if not hand.topology.is_outward:
        hand_ds = ds_cache.test(hand_v, sample.hand_faces, name=f"{sample.sample_id} hand")
    contact = contact_measures(hand_v, sample.hand_faces, obj_v, sample.object_faces,
                               hand_sdf=hand, object_sdf=obj, threads=threads)
    meta = measures
    meta.update({
        "double_sided_object": _ds_record(obj_ds),
        "double_sided_hand": _ds_record(hand_ds),
        "contact": [contact.mesh_distance, contact.vertex_distance, float(contact.intersecting),
                    contact.penetration_depth, contact.object_penetration_depth],
        "twins_object": _twin_record(obj),
        "mano_fit_error": sample.mano_fit_error,
    })
    # the contact decision shared with the DexYCB dry run (sdfprep.geometry.contact.in_contact)
    if (config.contact_threshold is not None
            and not contact.in_contact(config.contact_rule, config.contact_threshold)):
        d = contact.distance(config.contact_rule)
        out = refuse(Rejection.NO_CONTACT.reason(
            f"{config.contact_rule} distance {d * 1e3:.2f} mm > "
            f"{config.contact_threshold * 1e3:.2f} mm"))
        if out is not None:
            return out

    if config.reject_double_sided:
        for name, res in (("object", obj_ds), ("hand", hand_ds)):
            if res is not None and res.rejected:
                out = refuse(Rejection(f"double_sided_{name}").reason(res.reason))
                if out is not None:
                    return out
    seed = sample_seed(config.seed, sample.dataset, sample.split, sample.sample_id)
    s = sample_sdf(hand_v, sample.hand_faces, obj_v, sample.object_faces, seed=seed,
                   config=config.sampling, threads=threads, hand_sdf=hand, object_sdf=obj)

    # A kept mesh always has an inside. A soup whose winding number vanishes (a model stored
    # twice that twin reduction could not orient, a sheet that closes nothing) would otherwise
    # be stored with an SDF that is positive everywhere.
    inside = [_inside_fraction(s, SOURCE_HAND, s.sdf_hand),
              _inside_fraction(s, SOURCE_OBJECT, s.sdf_obj)]
    meta["inside_fraction"] = inside
    for name, frac, mesh in (("hand", inside[0], hand), ("object", inside[1], obj)):
        if frac < config.min_inside_fraction:
            out = refuse(Rejection(f"no_interior_{name}").reason(
                f"{100 * frac:.2f} % of the points drawn near the {name} "
                f"surface are inside it (< {100 * config.min_inside_fraction:.2f} %; sign "
                f"method {mesh.method}, {mesh.twins.opposite_sets} two-sided twin sets, "
                f"{mesh.twins.dropped_faces} faces dropped)"))
            if out is not None:
                return out
    meta["flag"] = flags[0] if flags else ""

    # Four blocks (own mesh x own sign), each shuffled at build time so that training reads
    # one contiguous window per block. Positive = own-mesh SDF > 0 (reference: s > 0 -> pos).
    rng = np.random.Generator(np.random.PCG64(seed ^ 0x5D1F))
    own = np.where(s.source_mesh == SOURCE_HAND, s.sdf_hand, s.sdf_obj)
    order, sizes = [], []
    for mesh in (SOURCE_HAND, SOURCE_OBJECT):
        for positive in (True, False):
            idx = np.flatnonzero((s.source_mesh == mesh) & ((own > 0) == positive))
            idx = idx[rng.permutation(len(idx))]
            order.append(idx)
            sizes.append(len(idx))
    order = np.concatenate(order)
    # (N, 2) coarse, fine: of the triangle a hand-surface point was drawn from, of the
    # nearest hand triangle for every other point (as the reference labels them)
    labels = point_part_labels(sample.hand_face_labels, s.hand_triangle, s.source_triangle,
                               s.source_mesh == SOURCE_HAND)
    points = np.column_stack([s.points, s.sdf_hand, s.sdf_obj])[order]
    point_labels = np.column_stack([labels[:, 0], labels[:, 1], s.noise_level]
                                   ).astype(np.uint8)[order]

    inside_any = (s.sdf_hand < 0) | (s.sdf_obj < 0)
    radii = np.linalg.norm(s.points, axis=1)
    R, scale = rotation_and_scale(sample.object_transform)
    centroid_cam = sample.object_vertices.mean(axis=0)
    # gSDF's cocoify_* rest frame inv([R | t]) v: scale kept, the pose's rotation undone
    rest = (sample.object_vertices - sample.object_transform[:3, 3]) @ R
    meta["inside_radius"] = float(radii[inside_any].max()) if inside_any.any() else 0.0
    meta["mesh_radius"] = float(max(np.linalg.norm(hand_v, axis=1).max(),
                                    np.linalg.norm(obj_v, axis=1).max()))
    stored = StoredSample(
        points=points, hand_triangle=s.hand_triangle[order].astype(np.int16),
        point_labels=point_labels, block_sizes=sizes, image=sample.image or b"",
        # a sample of a published list that a filter would have rejected says so
        extra={**sample.extra, "flag": meta["flag"]} if meta["flag"] else sample.extra,
        inside_radius=meta["inside_radius"], mesh_radius=meta["mesh_radius"],
        double_sided_object=meta["double_sided_object"],
        double_sided_hand=meta["double_sided_hand"], contact=meta["contact"],
        twins_object=meta["twins_object"], inside_fraction=inside,
        norm_centre=s.normalisation.centre,  # wrist frame
        norm_radius=s.normalisation.radius,
        sign_method=[s.sign_method["hand"], s.sign_method["object"]],
        exact_winding_points=s.exact_winding_points,
        joints_cam=sample.hand_joints,
        joints_wrist=sample.hand_joints - wrist,
        wrist_cam=wrist,
        mano_pose=sample.mano_pose,
        mano_betas=sample.mano_betas,
        mano_fit_error=sample.mano_fit_error,
        wrist_discrepancy=sample.wrist_discrepancy,
        object_centroid_cam=centroid_cam,
        object_translation_wrist=centroid_cam - wrist,
        object_rotation=R,
        object_scale=scale,
        object_transform=sample.object_transform,
        object_rest_box=np.stack([rest.min(axis=0), rest.max(axis=0)]),
        camera_intrinsics=sample.camera_intrinsics,
        object_model_id=sample.object_model_id,
        image_path=sample.image_path,
        hand_side=sample.hand_side,
        seed=seed,
        sample_id=sample.sample_id,
        seconds=0.0,  # set by the shard task, which times the whole sample
    )
    return SampleOutcome(sample.sample_id, "kept", "", stored=stored, measures=meta,
                         seconds=time.perf_counter() - t0)
