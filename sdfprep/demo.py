"""The embedded demo: one synthetic hand-object sample through the whole engine.

Needs no dataset and no MANO download: the hand is sdfprep's MANO-structured stand-in
(:mod:`sdfprep.mano.synthetic`), posed by the numpy forward pass and closed at the wrist;
the object is a mug (a closed cylinder with a closed handle piercing it, a mesh ray parity
gets wrong) placed against the palm. The demo runs the double-sided test, the contact
measures and the 40,000-point sampling, and writes ``demo.h5`` (the sample, self-described
with units, frames and sign convention) and ``summary.json``.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from . import __version__
from ._optional import require
from .geometry.contact import contact_measures
from .geometry.double_sided import DoubleSidedConfig, double_sided_test
from .geometry.sampling import SamplingConfig, sample_sdf
from .geometry.signed import MeshSDF
from .tolerances import CONTACT_THRESHOLD_M, SIGN_CONVENTION

log = logging.getLogger(__name__)


def demo_meshes(seed: int = 0):
    """A posed stand-in hand (wrist frame, metres) and a mug touching its palm.

    Returns
    -------
    hand_vertices : (778, 3) float64
    hand_faces : (1552, 3) int64
        MANO's 1,538 faces plus the 14-triangle wrist cap.
    object_vertices, object_faces : float64 / int64 arrays
    """
    import trimesh

    from .mano.forward import mano_forward
    from .mano.model import model_from_dict
    from .mano.synthetic import make_synthetic_mano
    from .mano.topology import close_wrist

    model = model_from_dict(make_synthetic_mano("right"), source="<synthetic right>", side="right")
    rng = np.random.Generator(np.random.PCG64(seed))
    pose = np.concatenate([np.zeros(3), rng.normal(0.0, 0.5, 10)])  # a mild random grasp
    posed = mano_forward(model, pose, pose_format="pca", flat_hand_mean=False)
    # wrist frame: MANO joint 0 at the origin, model axes, metres
    hand_v = posed.vertices - posed.joints[0]
    hand_f = close_wrist(model.faces)
    body = trimesh.creation.cylinder(radius=0.035, height=0.09, sections=96)
    handle = trimesh.creation.torus(major_radius=0.025, minor_radius=0.007,
                                    major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.04, 0.0, 0.0])
    obj_v = np.vstack([body.vertices, handle.vertices])
    obj_f = np.vstack([body.faces, handle.faces + len(body.vertices)])
    # Against the palm: push the mug along the palm normal until it just touches the hand.
    palm = hand_v.mean(axis=0)
    lo, hi = hand_v.min(axis=0), hand_v.max(axis=0)
    axis = int(np.argmin(hi - lo))  # the hand's thinnest direction ~ palm normal
    offset = np.zeros(3)
    offset[axis] = (hi[axis] - palm[axis]) + 0.035
    obj_v = obj_v + palm + offset
    hand = MeshSDF(hand_v, hand_f, name="hand")
    # Slide along the palm normal until the closest object vertex is 1 mm from the hand
    # (a few fixed-point steps; the clearance changes about one-for-one with the shift).
    for _ in range(8):
        gap = min(hand.query(obj_v).distance.min(),
                  MeshSDF(obj_v, obj_f, name="object").query(hand_v).distance.min())
        obj_v = obj_v + (0.001 - gap) * np.eye(3)[axis]
    return hand_v, hand_f, obj_v, np.asarray(obj_f, np.int64)


def run_demo(out_dir: str | os.PathLike, seed: int = 0, threads: int | None = None,
             double_sided: DoubleSidedConfig | None = None) -> dict:
    """Run the demo and write ``demo.h5`` and ``summary.json`` into ``out_dir``.

    Returns
    -------
    dict
        The summary (also written as JSON): counts, timings, sign methods, contact and
        double-sided results, SDF statistics in millimetres.
    """
    h5py = require("h5py")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    hv, hf, ov, of = demo_meshes(seed)
    t_mesh = time.perf_counter()
    ds_cfg = double_sided or DoubleSidedConfig()
    ds_hand = double_sided_test(hv, hf, ds_cfg, name="hand")
    ds_obj = double_sided_test(ov, of, ds_cfg, name="object")
    t_ds = time.perf_counter()
    hand = MeshSDF(hv, hf, name="hand")
    obj = MeshSDF(ov, of, name="object")
    contact = contact_measures(hv, hf, ov, of, hand_sdf=hand, object_sdf=obj, threads=threads)
    t_contact = time.perf_counter()
    samples = sample_sdf(hv, hf, ov, of, seed=seed, threads=threads, hand_sdf=hand,
                         object_sdf=obj)
    t_sample = time.perf_counter()

    config = SamplingConfig()
    path = out / "demo.h5"
    tmp = out / "demo.h5.tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs.update({
            "sdfprep_version": __version__,
            "units": "metres",
            "frame": "demo wrist frame (hand-like stand-in, not MANO)",
            "sign_convention": SIGN_CONVENTION,
            "seed": seed,
            "sign_method_hand": samples.sign_method["hand"],
            "sign_method_object": samples.sign_method["object"],
            "norm_centre": samples.normalisation.centre,
            "norm_radius": samples.normalisation.radius,
        })
        for name in ("points", "sdf_hand", "sdf_obj", "hand_triangle", "source_mesh",
                     "noise_level", "source_triangle"):
            arr = getattr(samples, name)
            if arr.dtype == np.float64:
                arr = arr.astype(np.float32)
            f.create_dataset(name, data=arr, compression="gzip", compression_opts=4)
        f.create_dataset("hand_vertices", data=hv)
        f.create_dataset("hand_faces", data=hf.astype(np.int32))
        f.create_dataset("object_vertices", data=ov)
        f.create_dataset("object_faces", data=of.astype(np.int32))
    os.replace(tmp, path)

    def stats_mm(x):
        return {"min": float(x.min() * 1e3), "median": float(np.median(x) * 1e3),
                "max": float(x.max() * 1e3), "inside_fraction": float((x < 0).mean())}

    summary = {
        "sdfprep_version": __version__,
        "output": str(path),
        "points": len(samples),
        "points_per_mesh": config.points_per_mesh,
        "hand_faces": int(len(hf)),
        "object_faces": int(len(of)),
        "sign_method": samples.sign_method,
        "double_sided": {"hand": ds_hand.reason, "object": ds_obj.reason,
                         "rejected": ds_hand.rejected or ds_obj.rejected},
        "contact": contact.as_dict(),
        "in_contact": contact.mesh_distance <= CONTACT_THRESHOLD_M,
        "sdf_hand_mm": stats_mm(samples.sdf_hand),
        "sdf_obj_mm": stats_mm(samples.sdf_obj),
        "seconds": {"meshes": t_mesh - t0, "double_sided": t_ds - t_mesh,
                    "contact": t_contact - t_ds, "sampling": t_sample - t_contact},
        "bytes": path.stat().st_size,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    log.info("demo written to %s", out)
    return summary
