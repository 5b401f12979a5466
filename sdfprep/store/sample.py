"""``StoredSample``: everything a shard stores about one kept sample.

The pipeline (:func:`sdfprep.pipeline.sample.process_sample`) fills one, the shard writer
(:class:`sdfprep.store.shard.ShardWriter`) stores it. Its per-sample fields *are* the schema of
``samples/<name>`` in a shard: each carries its stored shape and dtype in its metadata, and
:data:`SAMPLE_FIELDS` is derived from them (``docs/format.md`` lists the same fields; a test
checks both agree). A new stored field is one field here plus its line in ``docs/format.md``.

Frames: ``*_cam`` in the camera frame (OpenCV axes), ``*_wrist`` and the points in the wrist
frame (origin at MANO joint 0, camera axes). Units: metres. SDF: negative inside.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


def _stored(shape: tuple, dtype: str, doc: str):
    return field(metadata={"shape": shape, "dtype": dtype, "doc": doc})


@dataclass
class StoredSample:
    """One kept sample, as stored. Arrays are given in any float dtype; the writer casts.

    Point arrays (``P`` = points of the sample, ordered in the four blocks hand_pos,
    hand_neg, obj_pos, obj_neg of sizes ``block_sizes``):

    Attributes
    ----------
    points : (P, 5) float64
        x, y, z (wrist frame, metres), sdf_hand, sdf_obj (metres, negative inside).
    hand_triangle : (P,) int16
        Nearest hand triangle of each point.
    point_labels : (P, 3) uint8
        Coarse part, fine part (of that triangle), noise level.
    block_sizes : (4,) int
        Rows of hand_pos, hand_neg, obj_pos, obj_neg (positive = own-mesh SDF > 0).
    image : bytes
        The encoded image (JPEG/PNG as the dataset gives it), or b"".
    extra : dict
        Dataset-specific JSON metadata (``meta_json``).

    The other attributes are the per-sample fields of :data:`SAMPLE_FIELDS` (shape and dtype
    in each field's metadata, their meaning in ``docs/format.md``).
    """

    joints_cam: np.ndarray = _stored((21, 3), "f4", "hand joints, camera frame")
    joints_wrist: np.ndarray = _stored((21, 3), "f4", "hand joints, wrist frame")
    wrist_cam: np.ndarray = _stored((3,), "f8", "the wrist (joint 0), camera frame")
    mano_pose: np.ndarray = _stored((48,), "f4", "axis-angle MANO pose, camera frame")
    mano_betas: np.ndarray = _stored((10,), "f4", "MANO shape")
    mano_fit_error: float = _stored((), "f4", "RMS vertex residual of the recovered pose (m)")
    wrist_discrepancy: float = _stored((), "f4", "dataset wrist joint vs MANO wrist (m)")
    object_centroid_cam: np.ndarray = _stored((3,), "f8", "posed object vertex mean, camera")
    object_translation_wrist: np.ndarray = _stored((3,), "f4", "that centroid minus the wrist")
    object_rotation: np.ndarray = _stored((3, 3), "f4", "rotation of the object pose")
    object_scale: float = _stored((), "f4", "isotropic scale of the object pose")
    object_transform: np.ndarray = _stored((4, 4), "f8", "model frame -> camera frame")
    # the exports' object boxes (gSDF's cocoify_*: box, centre and corners of the mesh, not
    # of the sampled points) need the box of every vertex, which only the build has
    object_rest_box: np.ndarray = _stored((2, 3), "f8", "lo, hi of the rest-frame vertices (m)")
    camera_intrinsics: np.ndarray = _stored((3, 3), "f4", "intrinsics of the embedded image")
    norm_centre: np.ndarray = _stored((3,), "f8", "joint normalisation centre, wrist frame")
    norm_radius: float = _stored((), "f8", "joint normalisation radius (m)")
    inside_radius: float = _stored((), "f8", "largest wrist distance of an inside point (m)")
    mesh_radius: float = _stored((), "f8", "largest wrist distance of a vertex (m)")
    double_sided_object: list = _stored((3,), "f4", "double-sided test of the object")
    double_sided_hand: list = _stored((3,), "f4", "double-sided test of the hand")
    contact: list = _stored((5,), "f8", "contact measurements (m)")
    exact_winding_points: int = _stored((), "i4", "points needing exact winding numbers")
    # twin faces of the object's mesh: sets, two-sided sets, reoriented, dropped, seen from
    # both sides
    twins_object: list = _stored((5,), "i4", "twin faces of the object")
    # fraction of the points drawn near each mesh's surface that are inside it (hand, object)
    inside_fraction: list = _stored((2,), "f4", "near-surface inside fractions")
    seconds: float = _stored((), "f4", "build time of the sample (s)")
    seed: int = _stored((), "u8", "the sample's generator seed")
    sample_id: str = _stored((), "S32", "dataset sample id")
    object_model_id: str = _stored((), "S96", "object model (provenance)")
    image_path: str = _stored((), "S160", "image path (provenance)")
    hand_side: str = _stored((), "S8", "hand side (provenance)")
    sign_method: list = _stored((2,), "S16", "sign method of hand and object")

    points: np.ndarray = field(default=None, metadata={"point_array": True})
    hand_triangle: np.ndarray = field(default=None, metadata={"point_array": True})
    point_labels: np.ndarray = field(default=None, metadata={"point_array": True})
    block_sizes: list = field(default=None, metadata={"point_array": True})
    image: bytes = b""
    extra: dict = field(default_factory=dict)

    def field_values(self) -> dict:
        """``samples/<name>`` -> value as stored: (1, *shape) arrays of the field's dtype."""
        out = {}
        for name, (shape, dt) in SAMPLE_FIELDS.items():
            v = getattr(self, name)
            if dt.startswith("S"):
                v = np.asarray(v, dtype=dt)
            out[name] = np.asarray(v).astype(dt).reshape((1,) + shape)
        return out


#: Per-sample fields: name -> (shape after the sample axis, dtype), in storage order.
SAMPLE_FIELDS = {f.name: (f.metadata["shape"], f.metadata["dtype"]) for f in fields(StoredSample)
                 if "shape" in f.metadata}
