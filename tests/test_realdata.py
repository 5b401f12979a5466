"""Checks on the REAL datasets. Skipped unless the variables below point at them.

* ``SDFPREP_OBMAN_ROOT`` (folder with train/ val/ test/), ``SDFPREP_SHAPENET_ROOT``
  (ShapeNetCore.v2) and ``SDFPREP_MANO_DIR`` (folder with MANO_RIGHT.pkl / MANO_LEFT.pkl);
* ``SDFPREP_DEXYCB_ROOT`` ($DEX_YCB_DIR) and ``SDFPREP_MANO_DIR``.

They read and build a few samples through the same code paths as the commands, and check the
published facts: DexYCB S0 train has 465,504 samples in the toolkit's index; ObMan's meta
stores metres and a 0.5-0.8 m camera distance.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.stats import check_output


def _train_read(out):
    """The kept samples read back through the training Dataset (shapes and finiteness)."""
    from sdfprep.train import HandObjectSDFDataset

    ds = HandObjectSDFDataset(out)
    for i in range(min(len(ds), 4)):
        item = ds[i]
        assert item["hand_points"].shape == (1000, 5) and item["obj_points"].shape == (1000, 5)
        assert item["image"].shape[0] == 3
        assert bool(item["hand_points"].isfinite().all())


def need(*names):
    missing = [n for n in names if not os.environ.get(n)]
    return pytest.mark.skipif(bool(missing), reason=f"set {', '.join(missing)} to run on the "
                                                    "real data")


@need("SDFPREP_OBMAN_ROOT", "SDFPREP_SHAPENET_ROOT", "SDFPREP_MANO_DIR")
def test_real_obman_reads_and_builds(tmp_path):
    from sdfprep.datasets.obman import ObManConfig, ObManReader

    reader = ObManReader(ObManConfig(os.environ["SDFPREP_OBMAN_ROOT"],
                                     os.environ["SDFPREP_SHAPENET_ROOT"],
                                     os.environ["SDFPREP_MANO_DIR"], "train"))
    ids = reader.sample_ids()
    assert len(ids) > 100_000  # 141,550 in the release
    s = reader.load(ids[0])
    wrist_depth = s.hand_joints[0, 2]
    assert 0.3 < wrist_depth < 1.0, "camera frame in metres, z forward"
    assert s.mano_fit_error < 0.005, "Procrustes of the MANO hand onto verts_3d"
    report = run_build(reader, BuildConfig(shard_size=4), tmp_path / "out", limit=8)
    assert report.failed == 0 and check_output(tmp_path / "out")["ok"]
    if report.kept:
        _train_read(tmp_path / "out")


@need("SDFPREP_DEXYCB_ROOT", "SDFPREP_MANO_DIR")
def test_real_dexycb_s0_index_and_build(tmp_path):
    from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader

    reader = DexYCBReader(DexYCBConfig(os.environ["SDFPREP_DEXYCB_ROOT"],
                                       os.environ["SDFPREP_MANO_DIR"], "s0", "train"))
    assert len(reader.sample_ids()) == 465_504  # the toolkit's S0 train size
    cfg = BuildConfig(shard_size=4, contact_threshold=0.005)
    report = run_build(reader, cfg, tmp_path / "out", limit=8)
    assert report.failed == 0 and check_output(tmp_path / "out")["ok"]
    if report.kept:
        _train_read(tmp_path / "out")
    sample = reader.load(reader.sample_ids()[0], with_image=False)
    assert np.isfinite(sample.hand_vertices).all()
