"""The build pipeline end to end on an in-memory reader: shards, manifest, resume, workers."""

from __future__ import annotations

import json
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sdfprep.errors import ConfigError, DatasetError
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.stats import check_output, compute_stats
from sdfprep.store import open_shard, read_sample_points

from .pipeline_fixtures import ToyReader, kill_after_first_shard

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

FAST = DoubleSidedConfig(views=20, resolution=100)
ROOT = Path(__file__).resolve().parents[1]


def content_hashes(out):
    hashes = {}
    for p in sorted(Path(out, "shards").glob("*.h5")):
        with open_shard(p) as f:
            hashes[p.name] = f.attrs["content_sha256"]
    return hashes


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    reader = ToyReader(n=9, broken=("00000006",), nan_ids=("00000012",))
    cfg = BuildConfig(shard_size=4, double_sided=FAST)
    report = run_build(reader, cfg, out, workers=1)
    return out, reader, cfg, report


def test_counts_and_reasons(built):
    out, reader, cfg, report = built
    m = json.loads((out / "manifest.json").read_text())
    status = dict(zip(m["samples"]["id"], m["samples"]["status"], strict=True))
    reason = dict(zip(m["samples"]["id"], m["samples"]["reason"], strict=True))
    assert len(status) == 9
    # objects cycle mug, can, mug, bowl: the open zero-thickness bowl is rejected
    bowls = [f"{i * 3:08d}" for i in range(9) if i % 4 == 3]
    assert all(status[b] == "rejected" for b in bowls)
    assert all(reason[b].startswith("double_sided_object") for b in bowls)
    assert status["00000006"] == "failed" and "truncated pickle" in reason["00000006"]
    assert status["00000012"] == "failed" and "NaN" in reason["00000012"]
    assert report.failed == 2 and report.kept == 9 - 2 - len(bowls)
    assert m["counts"] == {"total": 9, "kept": report.kept,
                           "rejected": {"double_sided_object": len(bowls)}, "failed": 2}
    assert check_output(out)["ok"]


def test_stored_sdf_against_exact_reference_in_wrist_frame(built):
    out, reader, cfg, report = built
    m = json.loads((out / "manifest.json").read_text())
    sid = next(i for i, st in zip(m["samples"]["id"], m["samples"]["status"], strict=True)
               if st == "kept")
    k = m["samples"]["id"].index(sid)
    shard, row = m["samples"]["shard"][k], m["samples"]["row"][k]
    sample = reader.load(sid)
    wrist = sample.hand_joints[0]
    with open_shard(out / f"shards/shard-{shard:05d}.h5") as f:
        assert f["samples/sample_id"][row].decode() == sid
        np.testing.assert_allclose(f["samples/joints_wrist"][row][0], 0.0, atol=1e-7)
        np.testing.assert_allclose(f["samples/wrist_cam"][row], wrist)
        blocks = read_sample_points(f, row)
        assert f.attrs["units"] == "metres" and f.attrs["sign_convention"] == "negative_inside"
    pts = np.vstack([b["points"] for b in blocks.values()]).astype(np.float64)
    assert len(pts) == 40_000
    hv, ov = sample.hand_vertices - wrist, sample.object_vertices - wrist
    for col, (v, f) in ((3, (hv, sample.hand_faces)), (4, (ov, sample.object_faces))):
        sq, _, _ = igl.point_mesh_squared_distance(pts[:, :3], v, f.astype(np.int64))
        w = igl.winding_number(v, f.astype(np.int64), pts[:, :3])
        ref = np.where(w > 0.5, -1.0, 1.0) * np.sqrt(sq)
        # stored at 1 um: the value is rounded by <= 0.5 um and each coordinate by <= 0.5 um,
        # which moves the SDF by <= sqrt(3) x 0.5 um (truncating instead of rounding fails)
        far = np.abs(ref) > 1e-5
        assert np.max(np.abs(pts[far, col] - ref[far])) <= 0.5e-6 + np.sqrt(3) * 0.5e-6 + 1e-9
    # blocks: the exact own-mesh sign decides pos/neg, and survives the 1 um storage
    assert (blocks["hand_pos"]["points"][:, 3] > 0).all()
    assert (blocks["hand_neg"]["points"][:, 3] <= 0).all()
    assert (blocks["obj_pos"]["points"][:, 4] > 0).all()
    assert (blocks["obj_neg"]["points"][:, 4] <= 0).all()


@pytest.mark.parametrize("dtype,quantum", [(np.int32, 1e-6), (np.float16, 1.0),
                                           (np.float32, 1.0)])
def test_positive_block_values_never_store_as_zero(dtype, quantum):
    """A point in a positive block is outside by its exact SDF; a value below half a quantum
    must not read back as 0 (on or inside the surface)."""
    from sdfprep.store import decode_points, encode_points, keep_positive_sign

    rng = np.random.default_rng(0)
    pts = rng.normal(0, 0.05, (40, 5))
    sizes = [10, 10, 10, 10]  # hand_pos, hand_neg, obj_pos, obj_neg
    pts[0:10, 3] = rng.uniform(1e-12, 4e-7, 10)   # tiny positive hand SDFs
    pts[10:20, 3] = -rng.uniform(0, 4e-7, 10)     # tiny negative ones
    pts[20:30, 4] = rng.uniform(1e-50, 4e-7, 10)  # tiny positive object SDFs
    pts[30:40, 4] = -rng.uniform(0, 4e-7, 10)
    stored = encode_points(pts, dtype, quantum)
    keep_positive_sign(stored, sizes)
    back = decode_points(stored, quantum)
    assert (back[0:10, 3] > 0).all() and (back[20:30, 4] > 0).all()
    assert (back[10:20, 3] <= 0).all() and (back[30:40, 4] <= 0).all()
    if dtype == np.int32:  # at most one quantum from the exact value
        assert np.abs(back[0:10, 3] - pts[0:10, 3]).max() <= 1e-6


def test_blocks_start_on_chunk_boundaries_and_filler_is_outside(built):
    """Format 2: every block starts on a chunk boundary; filler rows belong to no block."""
    out, *_ = built
    for p in sorted((out / "shards").glob("*.h5")):
        with open_shard(p) as f:
            chunk = int(f.attrs["point_chunk_rows"])
            assert f["points"].chunks[0] == chunk and f["points"].dtype == np.int32
            assert f.attrs["point_quantum"] == pytest.approx(1e-6)
            ranges = f["block_rows"][:]
            assert (ranges[:, :, 0] % chunk == 0).all()
            flat = ranges.reshape(-1, 2)
            assert (flat[1:, 0] >= flat[:-1, 1]).all()  # in order, never overlapping
            assert ((flat[1:, 0] - flat[:-1, 1]) < chunk).all()  # filler < one chunk
            covered = np.zeros(f["points"].shape[0], bool)
            for s, e in flat:
                covered[s:e] = True
            tri = f["hand_triangle"][:]
            assert (tri[~covered] == -1).all() and (tri[covered] >= 0).all()
            assert (f["points"][:][~covered] == 0).all()
            assert int(f.attrs["n_points"]) == len(covered)


def test_scale_factor_matches_definition(built):
    out, reader, cfg, report = built
    radii = []
    for p in sorted((out / "shards").glob("*.h5")):
        with open_shard(p) as f:
            for row in range(f.attrs["n_samples"]):
                pts = np.vstack([b["points"] for b in read_sample_points(f, row).values()])
                inside = (pts[:, 3] < 0) | (pts[:, 4] < 0)
                radii.append(np.linalg.norm(pts[inside, :3], axis=1).max())
    sf = json.loads((out / "scale_factors.json").read_text())
    assert sf["scale_factor"] == pytest.approx(1.0 / max(radii), rel=1e-5)
    assert report.scale_factor == sf["scale_factor"]


def test_stats(built):
    out, *_ = built
    s = compute_stats(out, check=True)
    assert s["check"]["ok"]
    assert s["points_per_sample"] == 40_000
    assert s["counts"]["failed"] == 2
    assert sum(s["sdf_histogram"]["sdf_hand"]) == 40_000 * s["sdf_histogram"]["from_samples"]
    assert s["bytes"]["per_kept_sample"] < 0.9e6


def test_stats_plot(built, tmp_path):
    pytest.importorskip("matplotlib", reason="stats --plot needs matplotlib (the plot extra)")
    from sdfprep.stats import plot_stats

    out, *_ = built
    plot_stats(compute_stats(out), tmp_path / "stats.png")
    assert (tmp_path / "stats.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    img = np.asarray(Image.open(tmp_path / "stats.png").convert("L"), np.float64)
    assert img.shape[0] > 200 and img.shape[1] > 400
    # both halves (SDF histograms, rejections) hold drawn data, not an empty canvas
    left, right = img[:, : img.shape[1] // 2], img[:, img.shape[1] // 2:]
    for half in (left, right):
        assert (half < 200).mean() > 0.01


def test_resume_rebuilds_only_broken_shards(built, tmp_path):
    out, reader, cfg, _ = built
    ref = content_hashes(out)
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    # shard 1 lost (record and file), a stale temporary, shard 2 truncated
    (copy / "shards/shard-00001.h5").unlink()
    (copy / "shards/shard-00001.json").unlink()
    (copy / "shards/shard-00001.h5.tmp").write_bytes(b"half written")
    with open(copy / "shards/shard-00002.h5", "r+b") as fh:
        fh.truncate(1000)
    report = run_build(reader, cfg, copy, workers=1)
    assert report.shards_reused == 1 and report.shards_built == 2
    assert content_hashes(copy) == ref
    assert check_output(copy)["ok"]


def test_retry_failed_rebuilds_shards_with_failures(built, tmp_path):
    out, reader, cfg, _ = built
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    fixed = ToyReader(n=9)  # the corrupt and NaN inputs were repaired
    again = run_build(fixed, cfg, copy)
    assert again.failed == 2 and again.shards_built == 0  # finished shards are kept as they are
    retried = run_build(fixed, cfg, copy, retry_failed=True)
    assert retried.failed == 0 and retried.shards_built == 2 and retried.shards_reused == 1
    assert check_output(copy)["ok"]


def test_changed_config_refuses_to_mix(built, tmp_path):
    out, reader, cfg, _ = built
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    other = BuildConfig(shard_size=4, double_sided=FAST, seed=1)
    with pytest.raises(ConfigError, match="another configuration"):
        run_build(reader, other, copy)
    report = run_build(reader, other, copy, overwrite=True)
    assert report.shards_reused == 0 and check_output(copy)["ok"]


def test_sample_the_writer_refuses_fails_alone(tmp_path, monkeypatch):
    """A kept sample with a NaN value is refused by the shard writer before anything is
    written: that sample is recorded as failed, the rest of its shard is stored."""
    import sdfprep.pipeline.shard_task as runner

    real = runner.process_sample

    def poisoned(sample, *args, **kwargs):
        out = real(sample, *args, **kwargs)
        if sample.sample_id == "00000003" and out.status == "kept":
            out.stored.points = out.stored.points.copy()
            out.stored.points[5, 3] = np.nan
        return out

    monkeypatch.setattr(runner, "process_sample", poisoned)
    reader = ToyReader(n=4, objects=("mug", "can", "mug", "can"))
    report = run_build(reader, BuildConfig(shard_size=4, double_sided=FAST), tmp_path / "o")
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    status = dict(zip(m["samples"]["id"], m["samples"]["status"], strict=True))
    reason = dict(zip(m["samples"]["id"], m["samples"]["reason"], strict=True))
    assert status["00000003"] == "failed" and "non-finite" in reason["00000003"]
    assert report.failed == 1 and report.kept == 3
    assert check_output(tmp_path / "o")["ok"]


def test_object_without_an_inside_is_rejected_not_stored(tmp_path):
    """A flat sheet encloses nothing: with the double-sided filter off it would be stored with
    an object SDF that is positive everywhere; the no_interior guard rejects it instead."""
    reader = ToyReader(n=2, objects=("sheet", "mug"))
    cfg = BuildConfig(shard_size=2, double_sided=FAST, reject_double_sided=False)
    report = run_build(reader, cfg, tmp_path / "out")
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())["samples"]
    assert m["status"] == ["rejected", "kept"]
    assert m["reason"][0].startswith("no_interior_object: 0.00 %")
    assert report.rejected == {"no_interior_object": 1}
    assert m["inside_fraction"][1][1] > 0.1 and m["inside_fraction"][1][0] > 0.1
    stats = compute_stats(tmp_path / "out")
    assert stats["reasons"] == {"rejected: no_interior_object": 1}
    assert stats["twins"]["min_object_inside_fraction"] > 0.1


def test_older_format_version_is_named(built, tmp_path):
    """An output directory of an older format says so, instead of 'another configuration'."""
    out, reader, cfg, _ = built
    copy = tmp_path / "old"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    build_json = copy / "build.json"
    d = json.loads(build_json.read_text())
    d["format_version"], d["config_hash"] = 1, "0" * 64
    build_json.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="format version 1, this sdfprep writes 2"):
        run_build(reader, cfg, copy)
    with open_shard(next((copy / "shards").glob("*.h5")), "r+") as f:
        f.attrs["format_version"] = 1
    with pytest.raises(DatasetError, match="format version 1 is not supported.*rebuild"):
        open_shard(next((copy / "shards").glob("*.h5")))


def test_two_workers_identical_to_one(built, tmp_path):
    out, reader, cfg, _ = built
    run_build(reader, cfg, tmp_path / "w2", workers=2)
    assert content_hashes(tmp_path / "w2") == content_hashes(out)


def test_tampered_shard_is_detected(built, tmp_path):
    out, *_ = built
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(out), str(copy)], check=True)
    with open(copy / "shards/shard-00000.h5", "r+b") as fh:
        fh.seek(5000)
        fh.write(b"\xab" * 16)
    res = check_output(copy)
    assert not res["ok"] and "sha256" in res["problems"][0]


def test_killed_build_resumes_to_identical_output(built, tmp_path):
    """SIGKILL a build in a subprocess after its first shard; the rerun completes it."""
    out, reader, cfg, _ = built
    target = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        from tests.pipeline_fixtures import ToyReader
        from sdfprep.pipeline.config import BuildConfig
        from sdfprep.pipeline.run import run_build
        from sdfprep.geometry.double_sided import DoubleSidedConfig
        run_build(ToyReader(n=9, broken=("00000006",), nan_ids=("00000012",)),
                  BuildConfig(shard_size=4,
                              double_sided=DoubleSidedConfig(views=20, resolution=100)),
                  {str(target)!r}, workers=1)
    """)
    kill_after_first_shard(script, target)
    assert not (target / "shards/shard-00002.json").exists(), "build finished before the kill"
    report = run_build(reader, cfg, target, workers=1)
    assert report.shards_reused >= 1
    assert content_hashes(target) == content_hashes(out)
    assert check_output(target)["ok"]
