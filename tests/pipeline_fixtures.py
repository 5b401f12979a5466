"""A small in-memory reader for pipeline tests: MANO stand-in hands and posed test objects.

It implements the SampleReader protocol with the same record type the dataset readers
produce, so the build pipeline (shards, manifest, resume, workers) is tested independently of
the dataset layouts (which have their own reader tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sdfprep.datasets.base import HandObjectSample
from sdfprep.errors import DatasetError

from . import geometry_fixtures as fx


def _objects():
    import trimesh

    mug_v, mug_f = fx.mug()
    can = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=48)
    bowl_v, bowl_f = fx.sphere(3)
    bowl_f = bowl_f[bowl_v[bowl_f].mean(axis=1)[:, 2] < 0.1]  # open zero-thickness shell
    # a flat square sheet: open, encloses nothing (no inside), passes with reject_double_sided off
    x, y = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
    sheet_v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    i = np.arange(81).reshape(9, 9)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    sheet_f = np.vstack([np.c_[a, b, c], np.c_[a, c, d]])
    return {
        "sheet": (sheet_v * 0.05, sheet_f),
        "mug": (mug_v * 0.08, mug_f),
        "can": (np.asarray(can.vertices) * 0.07, np.asarray(can.faces)),
        "bowl": (bowl_v * 0.06, bowl_f),
    }


@dataclass
class ToyReader:
    """``n`` samples cycling through objects; ``broken`` ids raise like a corrupt file."""

    n: int = 8
    objects: tuple = ("mug", "can", "mug", "bowl")
    broken: tuple = ()
    nan_ids: tuple = ()
    seed: int = 0
    dataset: str = "toy"
    split: str = "train"
    _cache: dict = field(default_factory=dict, repr=False)

    def sample_ids(self):
        return [f"{i * 3:08d}" for i in range(self.n)]  # ids with gaps, like ObMan

    def _hand(self):
        if "hand" not in self._cache:
            from sdfprep.mano import close_wrist, hand_part_labels, model_from_dict
            from sdfprep.synthetic.mano import make_synthetic_mano

            model = model_from_dict(make_synthetic_mano("right"), source="<syn>", side="right")
            self._cache["hand"] = (model, close_wrist(model.faces), hand_part_labels(model))
        return self._cache["hand"]

    def load(self, sample_id, with_image=True):
        if sample_id in self.broken:
            raise DatasetError(f"sample {sample_id}: meta/{sample_id}.pkl: truncated pickle")
        from sdfprep.mano import mano_forward

        i = int(sample_id) // 3
        g = np.random.Generator(np.random.PCG64(self.seed * 1000 + i))
        model, faces, labels = self._hand()
        pose = np.concatenate([g.normal(0, 0.3, 3), g.normal(0, 0.4, 6)])
        trans = np.array([0.0, 0.0, 0.6]) + g.normal(0, 0.02, 3)
        out = mano_forward(model, pose, trans=trans, pose_format="pca", flat_hand_mean=False)
        name = self.objects[i % len(self.objects)]
        rest_v, obj_f = _objects()[name]
        palm = out.vertices.mean(axis=0)
        T = np.eye(4)
        T[:3, 3] = palm + np.array([0.0, 0.06, 0.0])
        obj_v = rest_v + T[:3, 3]
        hv = out.vertices.copy()
        if sample_id in self.nan_ids:
            hv[5] = np.nan
        return HandObjectSample(
            sample_id=sample_id, dataset=self.dataset, split=self.split,
            hand_vertices=hv, hand_faces=faces, hand_joints=out.joints, hand_side="right",
            hand_face_labels=labels, mano_pose=out.full_pose, mano_betas=np.zeros(10),
            mano_fit_error=0.0, object_vertices=obj_v, object_faces=obj_f,
            object_rest_vertices=rest_v, object_transform=T, object_model_id=f"toy/{name}",
            camera_intrinsics=np.array([[480.0, 0, 128], [0, 480, 128], [0, 0, 1]]),
            image=b"\xff\xd8fakejpeg" + sample_id.encode() if with_image else None,
            image_path=f"{self.split}/rgb/{sample_id}.jpg", extra={"object": name, "i": i})


def kill_after_first_shard(script: str, target, timeout: float = 120.0) -> None:
    """Run a build script in a subprocess and SIGKILL it once its first shard is recorded."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + timeout
    first = Path(target) / "shards" / "shard-00000.json"
    while time.time() < deadline and not first.exists() and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
