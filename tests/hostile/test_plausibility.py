"""Implausible samples are rejected, not kept (issue 12, finding 7).

A hand annotation whose joints and mesh describe different hands (ObMan ``coords_3d`` zeroed,
a DexYCB ``joint_3d`` moved) would put the wrist frame in the wrong place and move the
dataset's scale factor. The build rejects it as ``implausible_hand`` before any mesh work.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from sdfprep.datasets.dexycb import DexYCBReader
from sdfprep.datasets.obman import ObManReader
from sdfprep.geometry.double_sided import DoubleSidedCache, DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.pipeline.sample import process_sample
from sdfprep.tolerances import WRIST_DISCREPANCY_MAX_M

from ..dexycb_fixtures import small_reader
from ..obman_fixtures import meta_path, read_meta_unsafe, write_meta

FAST = DoubleSidedConfig(views=20, resolution=80)


def _zero_joints(tree, sid):
    meta = read_meta_unsafe(meta_path(tree, sid))
    meta["coords_3d"] = np.zeros_like(np.asarray(meta["coords_3d"]))
    write_meta(meta_path(tree, sid), meta)


def test_obman_joints_that_disagree_with_the_mesh_are_rejected(tree_copy, tmp_path):
    reader = ObManReader(tree_copy.config())
    bad, good = tree_copy.ids[0], tree_copy.ids[1]
    clean = reader.load(bad, with_image=False).wrist_discrepancy
    # the dataset's joints and the MANO fit of its vertices agree on the real layout
    assert clean < 1e-4, clean
    _zero_joints(tree_copy, bad)
    sample = reader.load(bad, with_image=False)
    assert sample.wrist_discrepancy > 0.1  # the wrist moved to the camera origin
    out = process_sample(sample, BuildConfig(double_sided=FAST),
                         DoubleSidedCache(str(tmp_path / "cache"), FAST))
    assert out.status == "rejected" and out.reason.startswith("implausible_hand:"), out.reason

    class Two(ObManReader):
        def sample_ids(self):
            return [bad, good]

    class Good(ObManReader):
        def sample_ids(self):
            return [good]

    cfg = BuildConfig(double_sided=FAST, embed_images=False)
    report = run_build(Two(tree_copy.config()), cfg, tmp_path / "two")
    alone = run_build(Good(tree_copy.config()), cfg, tmp_path / "alone")
    m = json.loads((tmp_path / "two" / "manifest.json").read_text())
    status = dict(zip(m["samples"]["id"], m["samples"]["reason"], strict=True))
    assert status[bad].startswith("implausible_hand:")
    assert report.rejected == {"implausible_hand": 1} and report.kept == 1
    # the zeroed sample does not move the scale factor (5.2 -> 1.2 before the check)
    assert report.scale_factor == pytest.approx(alone.scale_factor, rel=1e-12)
    assert ["plausible hand annotation", 1] in m["filter_chain"]
    d = m["samples"]["wrist_discrepancy"][m["samples"]["id"].index(bad)]
    assert d > WRIST_DISCREPANCY_MAX_M["obman"]


def test_obman_check_can_be_switched_off(tree_copy, tmp_path):
    bad = tree_copy.ids[0]
    _zero_joints(tree_copy, bad)
    sample = ObManReader(tree_copy.config()).load(bad, with_image=False)
    out = process_sample(sample, BuildConfig(double_sided=FAST, check_plausibility=False),
                         DoubleSidedCache(str(tmp_path / "cache"), FAST))
    assert not out.reason.startswith("implausible_hand")


def test_dexycb_joint_3d_that_disagrees_with_pose_m_is_rejected(dexycb_small, tmp_path):
    reader = small_reader(dexycb_small)
    sid = next(s for s in reader.sample_ids() if reader.prefilter(s) is None)
    assert reader.load(sid, with_image=False).wrist_discrepancy < 1e-5  # float32 labels
    # a private copy of the tree (the session's is shared), with one label moved by 2 mm
    root = tmp_path / "dexycb"
    shutil.copytree(dexycb_small.root, root, symlinks=True)
    copy = DexYCBReader(replace(reader.config, dexycb_root=root))
    path = copy.labels_path(sid)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["joint_3d"] = arrays["joint_3d"].copy()
    arrays["joint_3d"][0, 0, 0] += 0.002  # twice the tolerance
    np.savez_compressed(path, **arrays)
    sample = copy.load(sid, with_image=False)
    assert sample.wrist_discrepancy == pytest.approx(0.002, abs=1e-5)
    out = process_sample(sample, BuildConfig(double_sided=FAST),
                         DoubleSidedCache(str(tmp_path / "cache"), FAST))
    assert out.status == "rejected" and out.reason.startswith("implausible_hand:")
    assert "2.00 mm" in out.reason and "1.00 mm" in out.reason
    # the dry run counts with the same filter chain
    from sdfprep.datasets.dexycb import evaluate_sample

    assert evaluate_sample(copy, sid).status == "implausible_hand"
    assert evaluate_sample(copy, sid, plausibility=False).status != "implausible_hand"


def test_stats_names_the_samples_that_set_the_scale_factor(small_build, tmp_path):
    from sdfprep.stats import compute_stats

    m = json.loads((small_build / "manifest.json").read_text())
    radii = dict(zip(m["samples"]["id"], m["samples"]["inside_radius"], strict=True))
    top = max(radii, key=radii.get)
    s = compute_stats(small_build, max_samples=2)["scale_setters"]
    assert s["largest"][0]["id"] == top
    assert s["largest"][0]["scale"] == pytest.approx(1 / radii[top])
    assert s["outlier"] is (max(radii.values()) > 1.25 * min(radii.values()))
    # one sample far beyond the others (a misplaced wrist) is flagged
    copy = tmp_path / "b"
    shutil.copytree(small_build, copy)
    other = min(radii, key=radii.get)
    k = m["samples"]["id"].index(other)
    m["samples"]["inside_radius"][k] = 3 * max(radii.values())
    (copy / "manifest.json").write_text(json.dumps(m))
    s = compute_stats(copy, max_samples=2)["scale_setters"]
    assert s["largest"][0]["id"] == other and s["outlier"] is True


def test_obman_scale_mismatch_is_recorded_and_tallied(tree_copy, tmp_path):
    """First-run insurance (issue 13, item 8): an obj_scale that disagrees with the affine
    transform is kept (the transform poses the object) but recorded and counted by stats."""
    from sdfprep.stats import compute_stats

    sid = next(s for s in tree_copy.ids if not tree_copy.samples[s].expected_rejected)
    meta = read_meta_unsafe(meta_path(tree_copy, sid))
    meta["obj_scale"] = float(meta["obj_scale"]) * 1.5
    write_meta(meta_path(tree_copy, sid), meta)
    sample = ObManReader(tree_copy.config()).load(sid, with_image=False)
    assert len(sample.warnings) == 1 and sample.warnings[0].startswith("object_scale_mismatch:")

    class One(ObManReader):
        def sample_ids(self):
            return [sid]

    run_build(One(tree_copy.config()), BuildConfig(double_sided=FAST, embed_images=False),
              tmp_path / "b")
    m = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert m["samples"]["status"] == ["kept"]
    assert m["samples"]["warnings"][0][0].startswith("object_scale_mismatch:")
    stats = compute_stats(tmp_path / "b", max_samples=1)
    assert stats["annotations"]["warnings"] == {"object_scale_mismatch": 1}
    assert stats["annotations"]["wrist_discrepancy_m"]["max"] < 1e-4
