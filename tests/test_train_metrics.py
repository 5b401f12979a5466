"""sdfprep.train.metrics and ``sdfprep evaluate``: every AlignSDF metric on cases with an
exact answer (chamfer of shifted grids, similarity-transformed meshes, offset joints, a
sphere pushed a known depth into a box, voxel-aligned boxes), its units and conventions, and
the evaluate command on meshes written next to a small synthetic build."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from scipy.spatial.transform import Rotation
from sdfprep.cli.main import cli, main

from sdfprep.errors import DatasetError
from sdfprep.train import metrics as M
from sdfprep.train.evaluate import evaluate_meshes, summarise
from sdfprep.train.reconstruct import (
    Mesh,
    Reconstruction,
    mesh_filename,
    write_mesh,
    write_prediction,
    write_reconstruction,
)

from . import geometry_fixtures as fx
from .pipeline_fixtures import ToyReader

#: Few points: every exact case below is exact for any count (shared sampling streams).
N = 1500


def _hand_like():
    """An asymmetric closed mesh about hand-sized (cm), so rotations are identifiable."""
    a = trimesh.creation.box(extents=(0.09, 0.035, 0.02))
    b = trimesh.creation.box(extents=(0.02, 0.05, 0.02))
    b.apply_translation((0.03, 0.03, 0.005))
    m = trimesh.util.concatenate([a, b])
    v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
    return np.asarray(v) + (0.02, -0.03, 0.55), np.asarray(f)


def _similar(v, scale, rot_deg=(0.0, 0.0, 0.0), shift=(0.0, 0.0, 0.0)):
    r = Rotation.from_euler("xyz", rot_deg, degrees=True).as_matrix()
    return scale * v @ r.T + np.asarray(shift)


# --------------------------------------------------------------------------- chamfer
def test_chamfer_is_the_sum_of_the_two_mean_squared_distances():
    """Grid of 1 cm spacing against itself shifted 3 mm along x: every nearest neighbour is
    3 mm away both ways, CD = 2 * (3 mm)^2. One point against {it, it + d}: the directed
    means are 0 and d^2 / 2, CD = d^2 / 2 (a max, a sum, or unsquared distances differ)."""
    g = np.stack(np.meshgrid(*[np.arange(5) * 0.01] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert M.chamfer_distance(g, g + (0.003, 0, 0)) == pytest.approx(2 * 0.003 ** 2, rel=1e-9)
    d = np.array([0.0, 0.004, 0.0])
    a, b = np.zeros((1, 3)), np.stack([np.zeros(3), d])
    assert M.chamfer_distance(a, b) == pytest.approx(0.004 ** 2 / 2, rel=1e-12)
    assert M.chamfer_distance(b, a) == pytest.approx(0.004 ** 2 / 2, rel=1e-12)


def test_concentric_spheres_dense_limit_in_cm2():
    """Concentric spheres of radii 5 and 7 cm: in the dense limit every nearest neighbour is
    2 cm away, so the chamfer distance (cm^2, Hse's unit) tends to 2 * 2^2 = 8 cm^2; with
    6,000 points per sphere it is within 1 % (spacing ~1 mm, excess ~ spacing^2 / 2 cm)."""
    a = fx.sphere(5, 0.05)
    b = fx.sphere(5, 0.07)
    pa = M.surface_points(*a, n=6000, seed=3)
    pb = M.surface_points(*b, n=6000, seed=4)
    assert M.chamfer_distance(pa, pb) * M.CM2 == pytest.approx(8.0, rel=0.01)


def test_surface_sampling_is_deterministic_and_shared_by_stream():
    v, f = _hand_like()
    p1 = M.surface_points(v, f, n=100, seed=5, stream=0)
    np.testing.assert_array_equal(p1, M.surface_points(v, f, n=100, seed=5, stream=0))
    assert not np.allclose(p1, M.surface_points(v, f, n=100, seed=5, stream=1))
    # same faces, similar vertices: corresponding points (what makes the exact cases exact)
    w = _similar(v, 1.3, (0, 20, 0), (0.01, 0, 0))
    np.testing.assert_allclose(M.surface_points(w, f, n=100, seed=5),
                               _similar(M.surface_points(v, f, n=100, seed=5), 1.3,
                                        (0, 20, 0), (0.01, 0, 0)), atol=1e-12)


# --------------------------------------------------------------------------- Hse, Hve, Ose
def test_identical_meshes_have_zero_shape_errors():
    h, o = _hand_like(), fx.sphere(3, 0.03, (0.0, 0.0, 0.6))
    se = M.shape_errors(h, h, o, o, n_points=N)
    assert se.hse_cm2 < 1e-12 and se.hve_cm2 < 1e-12 and se.ose_cm2 < 1e-12


def test_hse_removes_scale_and_translation():
    """A hand 1.25x larger and 3 cm off: Hse is 0 after its scale-and-translation fit, the
    fit is the exact inverse (scale 0.8); without the fit it would be ~cm^2."""
    v, f = _hand_like()
    pred = (_similar(v, 1.25, shift=(0.01, -0.02, 0.02)), f)
    se = M.shape_errors(pred, (v, f), n_points=N)
    assert se.hse_cm2 < 1e-6 and se.hve_cm2 < 1e-6
    assert se.hand_fit.transform.scale == pytest.approx(0.8, rel=1e-9)
    assert M.chamfer_distance(M.surface_points(*pred, n=N), M.surface_points(v, f, n=N)) \
        * M.CM2 > 1.0


def test_icp_iterates_to_the_exact_alignment_from_a_poor_start():
    """From a start 5 % off in scale and 4 mm off in translation the fit iterates (more than
    one step) to the exact scale and translation (chamfer < 1e-12 cm^2)."""
    v, f = _hand_like()
    x = M.surface_points(v, f, n=N)
    y = 0.9 * x + (0.002, 0.001, -0.003)
    start = M.Similarity(0.9 * 1.05, np.eye(3), np.array([0.006, 0.0, 0.0]))
    al = M.icp_align(x, y, rotation=False, init=start)
    assert al.iterations > 1
    assert al.chamfer_m2 * M.CM2 < 1e-12
    assert al.transform.scale == pytest.approx(0.9, rel=1e-9)
    np.testing.assert_allclose(al.transform.translation, (0.002, 0.001, -0.003), atol=1e-9)


def test_hve_removes_rotation_and_hse_does_not():
    """Rotated by (8, -5, 12) degrees, scaled 0.9 and shifted: Hve (Procrustes: scale,
    rotation, translation) is 0; Hse (scale and translation only) is not."""
    v, f = _hand_like()
    pred = (_similar(v, 0.9, (8, -5, 12), (0.01, 0.0, -0.01)), f)
    se = M.shape_errors(pred, (v, f), n_points=N)
    assert se.hve_cm2 < 1e-6
    assert se.hse_cm2 > 0.01
    r = se.procrustes_fit.transform.rotation
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert se.procrustes_fit.transform.scale == pytest.approx(1 / 0.9, rel=1e-7)


def test_ose_uses_the_hands_fit_and_no_fit_of_its_own():
    """The predicted hand and object share one scale and translation error: Ose is 0. An
    object also displaced by d relative to the hand keeps exactly the chamfer distance of
    the ground truth and the ground truth moved by d (an own fit would remove it)."""
    h = _hand_like()
    o = fx.sphere(3, 0.03, (0.02, 0.0, 0.58))
    s, t = 1.2, (0.01, 0.02, -0.03)
    pred_h = (_similar(h[0], s, shift=t), h[1])
    se = M.shape_errors(pred_h, h, (_similar(o[0], s, shift=t), o[1]), o, n_points=N)
    assert se.ose_cm2 < 1e-6
    d = np.array([0.004, -0.003, 0.0])
    se = M.shape_errors(pred_h, h, (_similar(o[0] + d, s, shift=t), o[1]), o, n_points=N)
    po = M.surface_points(*o, n=N, stream=M.OBJECT_STREAM)
    expected = M.chamfer_distance(po + d, po) * M.CM2
    assert expected > 0.05
    assert se.ose_cm2 == pytest.approx(expected, rel=1e-6)


def test_similarity_fit_is_exact_and_never_a_reflection():
    x = fx.rng(2).normal(size=(50, 3))
    r = Rotation.from_euler("zyx", (40, 10, -70), degrees=True).as_matrix()
    y = 2.5 * x @ r.T + (1.0, 2.0, 3.0)
    t = M.fit_similarity(x, y)
    np.testing.assert_allclose(t.rotation, r, atol=1e-12)
    assert t.scale == pytest.approx(2.5, rel=1e-12)
    mirrored = M.fit_similarity(x, y * (1, 1, -1))
    assert np.linalg.det(mirrored.rotation) == pytest.approx(1.0)


# --------------------------------------------------------------------------- Hje, Ote
def test_hand_joint_error_is_wrist_relative_mean_over_21_joints_in_cm():
    g = fx.rng(3).normal(size=(21, 3)) * 0.04 + (0.0, 0.0, 0.5)
    assert M.hand_joint_error(g + (0.01, -0.02, 0.03), g) < 1e-12     # a global offset: 0
    p = g.copy()
    p[1:] += (0.006, 0.008, 0.0)                                      # 1 cm on 20 of 21 joints
    assert M.hand_joint_error(p, g) == pytest.approx(20 / 21, rel=1e-12)
    p = g.copy()
    p[0] += (0.006, 0.008, 0.0)                                       # the wrist moved: all 20
    assert M.hand_joint_error(p, g) == pytest.approx(20 / 21, rel=1e-12)


def test_object_translation_error_in_cm():
    assert M.object_translation_error((0.013, 0.024, 0.0), (0.01, 0.02, 0.0)) == \
        pytest.approx(0.5, rel=1e-12)


# --------------------------------------------------------------------------- Pd, Cr, Iv
def _box(lo, hi):
    m = trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_penetration_depth_of_a_sphere_pushed_4mm_into_a_box():
    """A UV sphere (r = 2 cm, a vertex at its pole) whose pole is 4 mm inside a large box's
    face: Pd = 0.4 cm exactly, contact (Cr) and collision; 1 mm away from the box: 0, no
    contact, no collision, no intersection volume."""
    box = _box((-0.05, -0.05, 0.0), (0.05, 0.05, 0.1))
    sph = trimesh.creation.uv_sphere(radius=0.02, count=(16, 16))
    sv, sf = np.asarray(sph.vertices), np.asarray(sph.faces)
    inside = sv + (0.0, 0.0, -(0.02 - 0.004))
    assert M.penetration_depth(inside, sf, *box) == pytest.approx(0.4, abs=1e-9)
    it = M.interaction_metrics(inside, sf, *box)
    assert it.pd_cm == pytest.approx(0.4, abs=1e-9) and it.contact and it.collision
    assert it.iv_cm3 > 0
    apart = M.interaction_metrics(sv + (0.0, 0.0, -0.021), sf, *box)
    assert apart.pd_cm == 0.0 and not apart.contact and not apart.collision
    assert apart.iv_cm3 == 0.0


def test_penetration_depth_counts_hand_vertices_only():
    """A 3 mm box (the object) poking 2 mm into a coarse sphere (the hand) through the middle
    of one of its faces, far from the sphere's vertices: no hand vertex is inside the
    object, so Pd = 0 and Cr counts no contact, although the solids collide."""
    sv, sf = fx.sphere(1, 0.05)
    tri = sv[sf[0]]
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    n /= np.linalg.norm(n)
    centre = tri.mean(0) - 0.0005 * n            # 0.5 mm inside the face plane
    box = _box(centre - 0.0015, centre + 0.0015)
    assert not (np.all(sv > box[0].min(0), 1) & np.all(sv < box[0].max(0), 1)).any()
    it = M.interaction_metrics(sv, sf, *box)
    assert it.pd_cm == 0.0 and not it.contact and it.collision
    # the roles swapped: the box's inner vertices are inside the sphere
    assert M.penetration_depth(*box, sv, sf) > 0


def test_intersection_volume_of_voxel_aligned_boxes_in_cm3():
    """Boxes [0, 2]^3 cm and [0.5, 3] x [0, 2] x [0, 2] cm overlap in 1.5 x 2 x 2 = 6 cm^3:
    with 0.5 cm voxels (centres at odd multiples of 0.25 cm) exactly 48 voxels. A 1 cm
    cube inside a larger box: its own volume, 1 cm^3. Only voxels inside BOTH count."""
    a = _box((0, 0, 0), (0.02, 0.02, 0.02))
    b = _box((0.005, 0, 0), (0.03, 0.02, 0.02))
    assert M.intersection_volume(*a, *b) == pytest.approx(6.0, rel=1e-12)
    assert M.intersection_volume(*b, *a) == pytest.approx(6.0, rel=1e-12)
    assert M.intersection_volume(*a, *b, voxel_size=0.0025) == pytest.approx(6.0, rel=1e-12)
    small = _box((0.005, 0.005, 0.005), (0.015, 0.015, 0.015))
    assert M.intersection_volume(*small, *a) == pytest.approx(1.0, rel=1e-12)
    far = _box((0.05, 0, 0), (0.06, 0.01, 0.01))
    assert M.intersection_volume(*a, *far) == 0.0
    # a two-part hand (z in [0, 2] and [4, 5] cm) through a tall object: the bounding boxes
    # overlap over z in [0, 5], but only 1.5 x 2 x (2 + 1) = 9 cm^3 are inside both
    top = _box((0, 0, 0.04), (0.02, 0.02, 0.05))
    hand = (np.vstack([a[0], top[0]]), np.vstack([a[1], top[1] + len(a[0])]))
    tall = _box((0.005, 0, 0), (0.03, 0.02, 0.05))
    assert M.intersection_volume(*hand, *tall) == pytest.approx(9.0, rel=1e-12)


def test_summary_statistics_follow_the_paper():
    """Hse/Hve/Ose: median; Hje, Ote, Pd, Iv: mean; Cr: percentage of samples in contact;
    missing values are counted, not averaged."""
    rows = [{"hse_cm2": 1.0, "hje_cm": 1.0, "contact": True, "pd_cm": 0.2},
            {"hse_cm2": 2.0, "hje_cm": 2.0, "contact": False, "pd_cm": 0.0},
            {"hse_cm2": 9.0, "hje_cm": 6.0, "contact": True, "pd_cm": None}]
    s = summarise(rows)
    assert s["hse_cm2"]["value"] == 2.0 and s["hse_cm2"]["statistic"] == "median"
    assert s["hje_cm"]["value"] == 3.0 and s["hje_cm"]["statistic"] == "mean"
    assert s["contact"]["value"] == pytest.approx(200 / 3) and s["contact"]["unit"] == "%"
    assert s["pd_cm"]["value"] == pytest.approx(0.1) and s["pd_cm"]["missing"] == 1
    assert s["iv_cm3"]["value"] is None and s["iv_cm3"]["n"] == 0


# --------------------------------------------------------------------------- evaluate
def _f32(v):
    """Vertices rounded to float32, so a PLY (float32) round trip is exact."""
    return np.asarray(v, np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def toy_eval(tmp_path_factory):
    """A 2-sample toy build, its ground-truth meshes (camera frame; float32-rounded so the
    files hold them exactly) and predictions: sample 0 = the ground truth itself (hands as
    OBJ), with joints offset globally and the object translation off by (3, 4, 0) mm;
    sample 1 = hand and object scaled 2x about the camera centre and shifted 2^-7 m (both
    exact in float32), the true object translation and no joints."""
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.store import ShardReader, resolve_source

    root = tmp_path_factory.mktemp("evaluate")
    reader = ToyReader(n=2, objects=("mug", "can"))
    run_build(reader, BuildConfig(shard_size=2, embed_images=False,
                                  double_sided=DoubleSidedConfig(views=20, resolution=80)),
              root / "build")
    index = resolve_source(root / "build")
    meta = ShardReader(index.shard_paths).meta(0)
    gt_dir, pred_dir = root / "gt", root / "pred"
    for d in (gt_dir, pred_dir):
        d.mkdir()
    for i, sid in enumerate(index.sample_id):
        s = reader.load(sid, with_image=False)
        hand = Mesh(_f32(s.hand_vertices), s.hand_faces)
        obj = Mesh(_f32(s.object_vertices), s.object_faces)
        fmt = "obj" if i == 0 else "ply"
        write_mesh(gt_dir / mesh_filename(sid, "hand", fmt), hand, fsync=False)
        write_mesh(gt_dir / mesh_filename(sid, "obj"), obj, fsync=False)
        if i == 0:
            write_mesh(pred_dir / mesh_filename(sid, "hand", "obj"), hand, fsync=False)
            write_mesh(pred_dir / mesh_filename(sid, "obj"), obj, fsync=False)
            write_prediction(pred_dir, sid, joints_cam=meta["joints_cam"][0] + 0.02,
                             object_translation_wrist=meta["object_translation_wrist"][0]
                             + np.array([0.003, 0.004, 0.0]), fsync=False)
        else:
            write_reconstruction(pred_dir, sid, Reconstruction(
                Mesh(hand.vertices * 2 + 2.0 ** -7, hand.faces),
                Mesh(obj.vertices * 2 + 2.0 ** -7, obj.faces), 0, 0, 0, {}), fsync=False)
            write_prediction(pred_dir, sid, fsync=False,
                             object_translation_wrist=meta["object_translation_wrist"][1])
    return {"root": root, "build": root / "build", "gt": gt_dir, "pred": pred_dir,
            "ids": index.sample_id, "reader": reader}


def test_evaluate_command_writes_per_sample_metrics_and_the_summary(toy_eval):
    out = toy_eval["root"] / "metrics.json"
    r = CliRunner().invoke(cli, ["evaluate", str(toy_eval["pred"]), "--build",
                                 str(toy_eval["build"]), "--gt", str(toy_eval["gt"]),
                                 "--points", str(N), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "Hse" in r.output and "median" in r.output and "wrote" in r.output
    res = json.loads(out.read_text())
    s0, s1 = res["samples"]
    assert [s0["sample_id"], s1["sample_id"]] == list(toy_eval["ids"])
    assert s0["hse_cm2"] < 1e-9 and s0["hve_cm2"] < 1e-9 and s0["ose_cm2"] < 1e-9
    assert s0["hje_cm"] == pytest.approx(0.0, abs=1e-5)           # float32 stored joints
    assert s0["ote_cm"] == pytest.approx(0.5, abs=1e-5)
    assert s1["hse_cm2"] < 1e-6 and s1["ose_cm2"] < 1e-6
    assert s1["hand_scale"] == pytest.approx(0.5, rel=1e-9)
    assert s1["hje_cm"] is None and any("Hje skipped" in n for n in s1["notes"])
    assert s1["ote_cm"] == pytest.approx(0.0, abs=1e-5)     # its own row of the build
    for row in (s0, s1):   # the kept toy samples touch: Pd, Cr, Iv computed on the meshes
        assert row["pd_cm"] is not None and row["iv_cm3"] is not None
        assert row["contact"] == (row["pd_cm"] > 0)
    summ = res["summary"]
    assert summ["hse_cm2"]["n"] == 2 and summ["hje_cm"]["n"] == 1
    assert summ["ote_cm"]["value"] == pytest.approx(0.25, abs=1e-5)   # mean of 0.5 and 0
    assert res["settings"]["n_points"] == N and res["settings"]["voxel_size_m"] == 0.005


def test_evaluate_reads_ground_truth_from_the_dataset_reader(toy_eval):
    """The reader gives the meshes the build sampled (float64; the files hold them rounded
    to float32, 0.03 um, so only the sampling noise of the rounding remains: a few of the
    points fall on another triangle) and the same interaction metrics."""
    a = evaluate_meshes(toy_eval["pred"], toy_eval["build"], ground_truth=toy_eval["gt"],
                        n_points=N, limit=1)
    b = evaluate_meshes(toy_eval["pred"], toy_eval["build"], ground_truth=toy_eval["reader"],
                        n_points=N, limit=1)
    assert a["samples"][0]["hse_cm2"] < 1e-12
    assert b["samples"][0]["hse_cm2"] < 1e-3     # vs ~1 cm^2 for a wrong hand
    assert a["samples"][0]["pd_cm"] == b["samples"][0]["pd_cm"]
    c = evaluate_meshes(toy_eval["pred"], toy_eval["build"], n_points=N, limit=1)
    assert c["samples"][0]["hse_cm2"] is None and c["samples"][0]["pd_cm"] is not None
    assert any("ground-truth" in n for n in c["notes"])


def test_evaluate_refuses_ground_truth_in_another_frame(toy_eval, tmp_path, capsys):
    """ObMan's own mesh files are in Blender's frame (y, z flipped): refused, exit code 1."""
    from sdfprep.io_mesh import load_mesh_file
    from sdfprep.train.reconstruct import find_mesh_file

    sid = toy_eval["ids"][0]
    v, f = load_mesh_file(find_mesh_file(toy_eval["gt"], sid, "hand"))
    write_reconstruction(tmp_path / "gt", sid, Reconstruction(
        Mesh(v * (1, -1, -1), f), None, 0, 0, 0, {}), fsync=False)
    rc = main(["-q", "evaluate", str(toy_eval["pred"]), "--build", str(toy_eval["build"]),
               "--gt", str(tmp_path / "gt"), "--points", "200", "--limit", "1",
               "--out", str(tmp_path / "m.json")])
    assert rc == 1
    assert "not in the build's camera frame" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="no predicted mesh"):
        evaluate_meshes(tmp_path / "gt" / "..", toy_eval["build"])


def test_evaluate_reads_obman_ground_truth_with_the_builds_reader(tmp_path, capsys):
    """--obman-root/--shapenet-root/--mano-root: the ground truth is read by the build's own
    dataset reader (its split from the build): predictions equal to those meshes score
    Hse ~ 0 (float32 files: sampling noise only); a missing root is a usage error."""
    from sdfprep.datasets.obman import ObManReader
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.synthetic.obman import write_synthetic_obman

    syn = write_synthetic_obman(tmp_path / "data", n_samples=1, split="test",
                                with_images=False, models=("can",))
    reader = ObManReader(syn.config())
    run_build(reader, BuildConfig(shard_size=1, embed_images=False,
                                  double_sided=DoubleSidedConfig(views=10, resolution=64)),
              tmp_path / "build")
    sid = reader.sample_ids()[0]
    s = reader.load(sid, with_image=False)
    write_reconstruction(tmp_path / "pred", sid, Reconstruction(
        Mesh(s.hand_vertices, s.hand_faces), Mesh(s.object_vertices, s.object_faces), 0, 0, 0,
        {}), fsync=False)
    args = ["-q", "evaluate", str(tmp_path / "pred"), "--build", str(tmp_path / "build"),
            "--obman-root", str(syn.obman_root), "--mano-root", str(syn.mano_root),
            "--points", "500"]
    assert main(args) == 2                                   # --shapenet-root missing
    assert "--shapenet-root" in capsys.readouterr().err
    assert main(args + ["--shapenet-root", str(syn.shapenet_root)]) == 0
    res = json.loads((tmp_path / "pred" / "metrics.json").read_text())
    assert res["dataset"] == "obman" and res["split"] == "test"
    assert res["samples"][0]["hse_cm2"] < 1e-3 and res["samples"][0]["ose_cm2"] < 1e-3
