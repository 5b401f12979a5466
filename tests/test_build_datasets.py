"""build-obman and build-dexycb end to end on synthetic trees laid out like the real datasets.

Checks what a user relies on: the stored SDFs against an exact reference (libigl) computed
from the posed meshes, the wrist frame, the counts of every filter against the generators'
ground truth and against the dry run, the open object's rejection, the scale factor against
its definition, and that a killed build resumes to the uninterrupted output.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sdfprep.datasets.dexycb import CONTACT_RULES, DexYCBReader, count_filters
from sdfprep.datasets.obman import ObManReader
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.stats import check_output, compute_stats
from sdfprep.store import open_shard, read_sample_points
from sdfprep.synthetic.obman import reference_mesh, write_synthetic_obman

from .dexycb_fixtures import small_reader
from .pipeline_fixtures import kill_after_first_shard

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

FAST = DoubleSidedConfig(views=24, resolution=120)
ROOT = Path(__file__).resolve().parents[1]


def manifest(out):
    return json.loads((Path(out) / "manifest.json").read_text())


def status_of(out):
    m = manifest(out)["samples"]
    return {i: (st, r, sh, row) for i, st, r, sh, row in
            zip(m["id"], m["status"], m["reason"], m["shard"], m["row"], strict=True)}


def stored_points(out, shard, row):
    with open_shard(Path(out) / f"shards/shard-{shard:05d}.h5") as f:
        blocks = read_sample_points(f, row)
        meta = {k: f[f"samples/{k}"][row] for k in ("joints_wrist", "wrist_cam", "sample_id")}
    return np.vstack([b["points"] for b in blocks.values()]).astype(np.float64), meta


#: Stored-value bound at the default 1 um precision: the value is rounded to 1 um (0.5 um)
#: and the position too (each coordinate by 0.5 um, moving the SDF by <= sqrt(3) x 0.5 um).
STORED_SDF_BOUND = 0.5e-6 + np.sqrt(3) * 0.5e-6 + 1e-9


def assert_exact(sample, pts, object_reference=None):
    """Stored sdf_hand / sdf_obj equal libigl's exact SDF of the posed meshes (wrist frame).

    Distances are to the meshes as given (for ObMan the file's triangle soup, twins and all);
    signs of the object come from ``object_reference`` (rest-frame single-sided ground truth
    (V, F), posed here with the sample's object transform) when given: a two-sided soup has
    winding number 0 everywhere, so its own winding number cannot judge a sign.
    """
    wrist = sample.hand_joints[0]
    T = np.asarray(sample.object_transform, np.float64)
    for col, v, f, ref_mesh in ((3, sample.hand_vertices - wrist, sample.hand_faces, None),
                                (4, sample.object_vertices - wrist, sample.object_faces,
                                 object_reference)):
        f = np.asarray(f, np.int64)
        sq, _, _ = igl.point_mesh_squared_distance(pts[:, :3], v, f)
        if ref_mesh is None:
            w = igl.winding_number(v, f, pts[:, :3])
        else:
            rv = ref_mesh[0] @ T[:3, :3].T + T[:3, 3] - wrist
            w = igl.winding_number(rv, np.asarray(ref_mesh[1], np.int64), pts[:, :3])
        ref = np.where(w > 0.5, -1.0, 1.0) * np.sqrt(sq)
        far = np.abs(ref) > 1e-5
        assert np.max(np.abs(np.abs(pts[:, col]) - np.sqrt(sq))) <= STORED_SDF_BOUND
        assert np.max(np.abs(pts[far, col] - ref[far])) <= STORED_SDF_BOUND
        assert ((pts[far, col] < 0) == (ref[far] < 0)).mean() >= 0.9999


# ----------------------------------------------------------------------------- ObMan
@pytest.fixture(scope="module")
def obman_build(tmp_path_factory):
    root = tmp_path_factory.mktemp("obman_e2e")
    syn = write_synthetic_obman(root / "data", n_samples=10, seed=2)
    reader = ObManReader(syn.config())
    cfg = BuildConfig(shard_size=4, double_sided=FAST)
    report = run_build(reader, cfg, root / "out", workers=2)
    return syn, reader, cfg, report, root / "out"


def test_obman_counts_and_open_object_rejected(obman_build):
    syn, reader, cfg, report, out = obman_build
    st = status_of(out)
    assert sorted(st) == sorted(syn.ids)
    for sid, truth in syn.samples.items():
        if truth.expected_rejected:
            assert st[sid][0] == "rejected" and st[sid][1].startswith("double_sided_object")
        else:
            assert st[sid][0] == "kept", st[sid]
    assert report.failed == 0
    assert any(t.model == "bottle" for t in syn.samples.values())  # > 32,767 vertices: kept
    assert check_output(out)["ok"]


def test_obman_stored_sdfs_exact_and_wrist_frame(obman_build):
    syn, reader, cfg, report, out = obman_build
    st = status_of(out)
    seen = set()
    for sid, truth in syn.samples.items():
        if truth.expected_rejected or truth.model in seen:
            continue
        seen.add(truth.model)  # one sample of each kept model
        _, _, shard, row = st[sid]
        pts, meta = stored_points(out, shard, row)
        assert meta["sample_id"].decode() == sid
        sample = reader.load(sid, with_image=False)
        np.testing.assert_allclose(meta["wrist_cam"], sample.hand_joints[0])
        np.testing.assert_allclose(meta["joints_wrist"][0], 0.0, atol=1e-7)
        # the rest mesh the reader loaded, posed by the stored transform, is the posed object
        T = np.asarray(sample.object_transform, np.float64)
        np.testing.assert_allclose(sample.object_rest_vertices @ T[:3, :3].T + T[:3, 3],
                                   sample.object_vertices, atol=1e-12)
        assert_exact(sample, pts, object_reference=reference_mesh(truth.model))
    assert {"can", "mug", "bottle", "remote", "jar", "camera"} <= seen


def test_obman_every_kept_object_has_an_inside(obman_build):
    """Most models are stored two-sided (winding number 0 as stored): every kept sample still
    has object points inside the object, and the manifest/stats say what twin reduction did."""
    syn, reader, cfg, report, out = obman_build
    m = manifest(out)["samples"]
    two_sided = 0
    for sid, status, shard, row, twins, frac in zip(m["id"], m["status"], m["shard"], m["row"],
                                                     m["twins_object"], m["inside_fraction"],
                                                     strict=True):
        if status != "kept":
            continue
        with open_shard(Path(out) / f"shards/shard-{shard:05d}.h5") as f:
            blocks = read_sample_points(f, row)
        assert len(blocks["obj_neg"]["points"]) > 0.1 * 20_000, sid
        assert (blocks["obj_neg"]["points"][:, 4] <= 0).all()
        assert frac[1] > 0.1
        two_sided += twins[1] > 0
    models = {t.model for t in syn.samples.values()}
    expected = sum(1 for t in syn.samples.values()
                   if not t.expected_rejected and syn.models[t.model].doubling != "none")
    assert two_sided == expected >= 5 and "camera" in models
    stats = compute_stats(out)
    assert stats["twins"]["samples_with_two_sided_objects"] == expected


def test_obman_scale_factor_definition(obman_build):
    syn, reader, cfg, report, out = obman_build
    radii = []
    for _sid, (status, _, shard, row) in status_of(out).items():
        if status == "kept":
            pts, _ = stored_points(out, shard, row)
            inside = (pts[:, 3] < 0) | (pts[:, 4] < 0)
            radii.append(np.linalg.norm(pts[inside, :3], axis=1).max())
    sf = json.loads((out / "scale_factors.json").read_text())
    assert sf["scale_factor"] == pytest.approx(1 / max(radii), rel=1e-5)
    assert sf["samples"] == len(radii)


def test_obman_killed_build_resumes_identical(obman_build, tmp_path):
    syn, reader, cfg, report, out = obman_build
    target = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        from sdfprep.pipeline.config import BuildConfig
        from sdfprep.pipeline.run import run_build
        from sdfprep.datasets.obman import ObManConfig, ObManReader
        from sdfprep.geometry.double_sided import DoubleSidedConfig
        reader = ObManReader(ObManConfig({str(syn.obman_root)!r}, {str(syn.shapenet_root)!r},
                                         {str(syn.mano_root)!r}, "train"))
        run_build(reader, BuildConfig(shard_size=4, double_sided=DoubleSidedConfig(
                  views=24, resolution=120)), {str(target)!r}, workers=1)
    """)
    kill_after_first_shard(script, target)
    assert not (target / "manifest.json").exists(), "build finished before the kill"
    resumed = run_build(reader, cfg, target, workers=1)
    assert resumed.shards_reused >= 1
    for p in sorted((out / "shards").glob("*.h5")):
        with open_shard(p) as a, open_shard(target / "shards" / p.name) as b:
            assert a.attrs["content_sha256"] == b.attrs["content_sha256"]
    assert status_of(target) == status_of(out)


# ----------------------------------------------------------------------------- DexYCB
class EveryFifthReader(DexYCBReader):
    """Every 5th sample of the split: both hands and every frame kind in a short build."""

    def sample_ids(self):
        return super().sample_ids()[::5][:48]


@pytest.fixture(scope="module")
def dexycb_builds(dexycb_small, tmp_path_factory):
    """``get(rule)``: the build of the same samples with a 5 mm contact filter by ``rule``
    (built on first use, once per module)."""
    builds = {}

    def get(rule):
        if rule not in builds:
            out = tmp_path_factory.mktemp(f"dexycb_e2e_{rule}") / "out"
            reader = EveryFifthReader(small_reader(dexycb_small, subset="train").config)
            cfg = BuildConfig(shard_size=12, double_sided=FAST, contact_threshold=0.005,
                              contact_rule=rule)
            report = run_build(reader, cfg, out, workers=2)
            builds[rule] = dexycb_small, reader, reader.sample_ids(), report, out
        return builds[rule]

    return get


@pytest.fixture(scope="module")
def dexycb_build(dexycb_builds):
    return dexycb_builds("mesh")


def contact_records(out):
    """Per sample id, the build's contact measures (shard records' ``contact``: mesh and
    vertex distance in metres, intersecting, the two penetration depths), None for samples
    rejected before the contact test."""
    return {s["id"]: s["contact"] for p in sorted((Path(out) / "shards").glob("shard-*.json"))
            for s in json.loads(p.read_text())["samples"]}


@pytest.mark.parametrize("rule", CONTACT_RULES)
def test_dexycb_filter_counts_match_dry_run(dexycb_builds, rule):
    tree, reader, ids, report, out = dexycb_builds(rule)
    dry = count_filters(reader, contact_rule=rule, threshold=0.005, sample_ids=ids)
    st = status_of(out)
    measured = contact_records(out)
    for s in dry.samples:
        status, reason, _, _ = st[s.sample_id]
        if s.status == "kept":
            assert status == "kept", (s, reason)
        else:
            # the dry run's status is the build's filter key
            assert status == "rejected" and reason.startswith(s.status + ":"), (s, reason)
        if s.status in ("kept", "no_contact"):  # the build's own measurement, bit for bit
            assert measured[s.sample_id][:2] == [s.mesh_distance, s.vertex_distance], s
        else:
            assert measured[s.sample_id] is None, s
    chain = dict(manifest(out)["filter_chain"])
    assert {s.status for s in dry.samples} == {"kept", "side", "invalid_frame", "no_contact"}
    assert chain["input samples"] == dry.raw
    assert chain["hand side"] == dry.after_side
    assert chain["valid frame"] == dry.after_valid
    assert chain["contact"] == dry.after_contact == report.kept > 0


@pytest.mark.parametrize("rule", CONTACT_RULES)
def test_dexycb_build_matches_generator_placement(dexycb_builds, rule):
    """The build against how the generator made each frame (its recorded hand side, frame
    kind and placement gaps), not against the dry run, which is sdfprep code too."""
    tree, reader, ids, report, out = dexycb_builds(rule)
    st = status_of(out)
    measured = contact_records(out)
    keys, expected_kinds = [], set()
    for sid in ids:
        r = reader.ref(sid)
        key = (r.subject, r.sequence, r.serial, r.frame)
        keys.append(key)
        side, e = tree.seq_info[(r.subject, r.sequence)].side, tree.entry(*key)
        gap = e.mesh_distance if rule == "mesh" else e.vertex_distance
        status, reason, _, _ = st[sid]
        if side not in reader.config.sides:
            want = "side"
        elif e.kind == "invalid":
            want = "invalid_frame"
        elif gap > 0.005:
            want = "no_contact"
        else:
            want = "kept"
        expected_kinds.add(want)
        if want == "kept":
            assert status == "kept", (sid, e, reason)
        else:
            assert status == "rejected" and reason.startswith(want), (sid, e, reason)
        if want in ("kept", "no_contact"):  # the measured distances are the placed gaps
            mesh_d, vertex_d = measured[sid][:2]
            assert mesh_d == pytest.approx(e.mesh_distance, abs=1e-6), (sid, e)
            assert vertex_d == pytest.approx(e.vertex_distance, abs=1e-6), (sid, e)
    assert expected_kinds == {"kept", "side", "invalid_frame", "no_contact"}
    truth = tree.expected_counts(keys, sides=reader.config.sides, contact_rule=rule)
    chain = dict(manifest(out)["filter_chain"])
    assert (chain["input samples"], chain["hand side"], chain["valid frame"],
            chain["contact"]) == (truth["raw"], truth["after_side"], truth["after_valid"],
                                  truth["after_contact"])
    assert report.kept == truth["after_contact"] > 0


def test_dexycb_stored_sdfs_exact(dexycb_build):
    tree, reader, ids, report, out = dexycb_build
    kept = [(i, v) for i, v in status_of(out).items() if v[0] == "kept"]
    for sid, (_, _, shard, row) in kept[:2]:
        pts, meta = stored_points(out, shard, row)
        sample = reader.load(sid, with_image=False)
        np.testing.assert_allclose(meta["wrist_cam"], sample.hand_joints[0])
        assert_exact(sample, pts)
    sf = json.loads((out / "scale_factors.json").read_text())
    assert sf["samples"] == report.kept and sf["scale_factor"] > 0
