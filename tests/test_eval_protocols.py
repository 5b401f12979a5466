"""``sdfprep evaluate --protocol sdfprep|alignsdf|gsdf``: each protocol on analytic cases where
the conventions give different numbers (F-scores of offset point sets, the intersection
volume gSDF gates on a hand vertex inside the object, Pd on an open mesh with libigl's
``(1 - 2 w) d``, Ote of an object whose model origin, box centre and centroid differ, the
alignments before the chamfer distances)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from scipy.spatial.transform import Rotation
from sdfprep.cli.main import cli

from sdfprep.errors import ConfigError
from sdfprep.train import metrics as M
from sdfprep.train import protocols as P
from sdfprep.train.evaluate import evaluate_meshes
from sdfprep.train.reconstruct import Mesh as RMesh
from sdfprep.train.reconstruct import Reconstruction, write_prediction, write_reconstruction

from . import geometry_fixtures as fx
from .pipeline_fixtures import ToyReader

CM = 0.01


def _box(lo, hi):
    m = trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))
    return np.asarray(m.vertices), np.asarray(m.faces)


def _solid_angle_winding(v, f, p):
    """Generalised winding number of each point: sum of the triangles' signed solid angles
    over 4 pi (Van Oosterom and Strackee's formula), for the test's references."""
    out = np.zeros(len(p))
    for i, q in enumerate(p):
        a, b, c = (v[f[:, k]] - q for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
               + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.arctan2(num, den).sum() / (2 * np.pi)
    return out


# --------------------------------------------------------------------------- protocols
def test_protocol_names_and_an_unknown_one():
    assert set(P.PROTOCOLS) == {"sdfprep", "alignsdf", "gsdf"}
    assert P.get_protocol("gsdf") is P.PROTOCOLS["gsdf"]
    with pytest.raises(ConfigError, match="unknown evaluation protocol"):
        P.get_protocol("deepsdf")


# --------------------------------------------------------------------------- F-scores
def test_fscore_is_one_below_the_gap_zero_above_and_the_harmonic_mean_between():
    """A 1 cm grid against itself shifted 3 mm: every nearest neighbour is 3 mm away both
    ways, so F = 0 at 1 mm and 1 at 5 mm. Predicted points 2, 4, 8 mm from the ground-truth
    point 0 (and a second ground-truth point 1 m away): precision at 5 mm 2/3, recall 1/2,
    F = 2 (2/3)(1/2) / (2/3 + 1/2) = 4/7. A distance equal to the threshold does not count
    (gSDF's strict ``<``)."""
    g = np.stack(np.meshgrid(*[np.arange(4) * CM] * 3, indexing="ij"), -1).reshape(-1, 3)
    d_pg, d_gp = M.nearest_distances(g + (0.003, 0, 0), g)
    assert M.fscore(d_pg, d_gp, 0.001) == 0.0 and M.fscore(d_pg, d_gp, 0.005) == 1.0
    pred = np.array([[0.002, 0, 0], [0.004, 0, 0], [0.008, 0, 0]])
    gt = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    d_pg, d_gp = M.nearest_distances(pred, gt)
    assert M.fscore(d_pg, d_gp, 0.005) == pytest.approx(4 / 7, rel=1e-12)
    assert M.fscore([0.005], [0.001], 0.005) == 0.0
    assert M.fscore([0.001], [0.005], 0.005) == 0.0
    with pytest.raises(ConfigError, match="threshold"):
        M.fscore(d_pg, d_gp, 0.0)


def test_fscores_are_of_the_unaligned_meshes_under_every_protocol():
    """Concentric icospheres: hand radii 5 and 5.3 cm, object 3 and 3.7 cm. Every point of
    one sphere is at least the gap from the other, so F@1mm (hand) and F@5mm (object) are 0
    under all three protocols, although the sdfprep/AlignSDF Hse fit removes the scale. With
    paired sampling (sdfprep: same faces, same stream) each predicted point is within the gap
    of its own ground-truth point and no nearer than 0.95 x the gap to the other sphere, so
    F@5mm (hand) and F@10mm (object) are exactly 1 and Hse ~ 0; independently sampled
    (AlignSDF, gSDF) they are near 1, and gSDF's unaligned Hse is large."""
    c = np.array([0.0, 0.0, 0.5])
    unit_v, unit_f = fx.sphere(4, 1.0)
    hand, ph = (c + 0.053 * unit_v, unit_f), (c + 0.05 * unit_v, unit_f)
    obj, po = (c + (0.2, 0, 0) + 0.037 * unit_v, unit_f), (c + (0.2, 0, 0) + 0.03 * unit_v,
                                                            unit_f)
    for name in P.PROTOCOLS:
        r = P.shape_metrics(ph, hand, po, obj, protocol=name, n_points=2000)
        assert r["fscore_hand_1mm"] == 0.0 and r["fscore_obj_5mm"] == 0.0, name
        if name == "sdfprep":
            assert r["fscore_hand_5mm"] == 1.0 and r["fscore_obj_10mm"] == 1.0
            assert r["hse_cm2"] < 1e-9 and r["hve_cm2"] < 1e-6
        else:
            assert r["fscore_hand_5mm"] > 0.9 and r["fscore_obj_10mm"] > 0.9, name
        if name == "gsdf":
            assert r["hse_cm2"] > 0.2 and r["hve_cm2"] is None
        if name == "alignsdf":
            assert r["hse_cm2"] < 0.2 and r["hand_scale"] == pytest.approx(1.06, abs=0.01)


def test_references_sample_prediction_and_ground_truth_independently():
    """A 4 cm icosphere scored against itself with 30,000 points: sdfprep's paired streams
    give exactly 0 and F = 1; AlignSDF and gSDF draw each mesh's points on their own
    (``trimesh.sample.sample_surface`` per mesh), so their chamfer is the sampling noise
    (gSDF's own ``_evaluate`` on this sphere: 0.00427 +- 0.00002 cm^2, F@1mm 0.9906 +-
    0.0004 over 8 seeds) and F@1mm stays below 1."""
    s = fx.sphere(5, 0.04)
    r = {n: P.shape_metrics(s, s, protocol=n, n_points=30000) for n in P.PROTOCOLS}
    assert r["sdfprep"]["hse_cm2"] == 0.0 and r["sdfprep"]["fscore_hand_1mm"] == 1.0
    for name in ("alignsdf", "gsdf"):
        assert 0.003 < r[name]["hse_cm2"] < 0.006, name
        assert 0.985 < r[name]["fscore_hand_1mm"] < 0.995, name


# --------------------------------------------------------------------------- alignments
def test_each_protocol_aligns_what_its_code_aligns():
    """Hand moved 1 cm, object 2 cm: sdfprep applies the hand's fit to the object (1 cm
    left, Ose > 0), AlignSDF fits the object on its own (Ose at the sampling noise of the
    object against itself), gSDF aligns nothing (Hse and Ose of the raw meshes, the
    object's larger)."""
    hand = _box((0, 0, 0.5), (0.08, 0.03, 0.52))
    obj = _box((0.0, 0.04, 0.5), (0.06, 0.1, 0.56))
    ph = (hand[0] + (0.01, 0, 0), hand[1])
    po = (obj[0] + (0.02, 0, 0), obj[1])
    r = {n: P.shape_metrics(ph, hand, po, obj, protocol=n, n_points=1500) for n in P.PROTOCOLS}
    noise = P.shape_metrics(hand, hand, obj, obj, protocol="alignsdf", n_points=1500)
    assert r["sdfprep"]["hse_cm2"] < 1e-9 and r["sdfprep"]["ose_cm2"] > 0.1
    assert r["alignsdf"]["hse_cm2"] == pytest.approx(noise["hse_cm2"], rel=0.05)
    assert r["alignsdf"]["ose_cm2"] == pytest.approx(noise["ose_cm2"], rel=0.05)
    assert r["alignsdf"]["ose_cm2"] < 0.5 * r["sdfprep"]["ose_cm2"]
    assert r["gsdf"]["hse_cm2"] > 0.1 and r["gsdf"]["ose_cm2"] > r["gsdf"]["hse_cm2"]
    assert r["gsdf"]["hand_scale"] == 1.0


def test_alignsdf_icp_t_s_recovers_scale_and_translation():
    """Corresponding points scaled 1.3x and shifted: the centroid/RMS start is already exact
    (error 0 < 1 mm, the reference stops there) and the fit maps source onto target."""
    g = np.random.default_rng(1).normal(size=(400, 3)) * 0.03
    src = (g - 0.01) / 1.3
    t = P.icp_t_s(src, g)
    np.testing.assert_allclose(t.apply(src), g, atol=1e-12)


# --------------------------------------------------------------------------- Iv gating
def test_gsdf_computes_iv_only_when_a_hand_vertex_is_inside_the_object():
    """A coarse box hand [0, 4]^3 cm (8 vertices) pierced by a bar [1.5, 3] x [-1, 5] x
    [1, 3] cm between its vertices: the solids share 1.5 x 4 x 2 = 12 cm^3 (96 voxels of
    the camera grid), which sdfprep reports; no hand vertex is inside the bar, so gSDF's
    eval_contact reports no contact, Pd = 0 and Iv = 0. Both see the collision."""
    hand = _box((0, 0, 0), (4 * CM, 4 * CM, 4 * CM))
    bar = _box((1.5 * CM, -1 * CM, 1 * CM), (3 * CM, 5 * CM, 3 * CM))
    s = P.interaction(*hand, *bar, protocol="sdfprep")
    g = P.interaction(*hand, *bar, protocol="gsdf")
    assert s.iv_cm3 == pytest.approx(12.0, rel=1e-12) and s.pd_cm == 0.0 and not s.contact
    assert g.iv_cm3 == 0.0 and g.pd_cm == 0.0 and not g.contact
    assert s.collision and g.collision


def _octahedron(centre, radius, rot):
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return radius * v @ rot.T + centre, f


def test_gsdf_iv_counts_its_grid_anchored_at_the_overlap_box():
    """A rotated octahedron hand (its bounding box touches it only at vertices) with one
    vertex inside a box object: gSDF's Iv counts the points lo - res + k res (per axis, lo
    the overlap box's low corner) inside both solids, sdfprep's the voxel centres
    (i + 1/2) res of the camera grid; both counted here independently with the analytic
    inside tests (no grid point within 10 um of a surface). Pd is the deepest vertex's
    depth under both (a closed mesh: libigl's (1 - 2w) d is -d inside)."""
    rot = Rotation.from_euler("xyz", (11, 23, 7), degrees=True).as_matrix()
    c = np.array([0.0013, 0.0021, 0.5017])
    r = 2.1 * CM
    hv, hf = _octahedron(c, r, rot)
    ov, of = _box(c + (-3 * CM, -3 * CM, -3 * CM), c + (-0.9 * CM, 3 * CM, 3 * CM))
    inside_vertex = (hv[:, 0] < c[0] - 0.9 * CM)
    assert inside_vertex.sum() == 1
    lo, hi = np.maximum(hv.min(0), ov.min(0)), np.minimum(hv.max(0), ov.max(0))
    res = 0.5 * CM

    def count(points):
        local = (points - c) @ rot
        margin_o = np.abs(np.abs(local).sum(1) - r) / np.sqrt(3)
        in_o = np.abs(local).sum(1) < r
        in_b = np.all((points > ov.min(0)) & (points < ov.max(0)), axis=1)
        margin_b = np.min(np.abs(np.concatenate([points - ov.min(0), points - ov.max(0)], 1)), 1)
        assert min(margin_o.min(), margin_b.min()) > 1e-5
        return int((in_o & in_b).sum())

    axes = [a - res + np.arange(int((b - a + 2 * res) / res) + 1) * res
            for a, b in zip(lo, hi, strict=True)]
    anchored = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], 1)
    first = np.ceil(lo / res - 0.5).astype(int)
    last = np.floor(hi / res - 0.5).astype(int)
    cam_axes = [(np.arange(a, b + 1) + 0.5) * res for a, b in zip(first, last, strict=True)]
    cam = np.stack([g.ravel() for g in np.meshgrid(*cam_axes, indexing="ij")], 1)
    n_gsdf, n_cam = count(anchored), count(cam)
    assert n_gsdf != n_cam and n_gsdf > 0
    g = P.interaction(hv, hf, ov, of, protocol="gsdf")
    s = P.interaction(hv, hf, ov, of, protocol="sdfprep")
    assert g.iv_cm3 == pytest.approx(n_gsdf * 0.125, rel=1e-12) and g.contact
    assert s.iv_cm3 == pytest.approx(n_cam * 0.125, rel=1e-12)
    depth = (ov.max(0)[0] - hv[inside_vertex, 0].item()) / CM
    assert g.pd_cm == pytest.approx(depth, abs=1e-7) and s.pd_cm == pytest.approx(depth, abs=1e-9)


# --------------------------------------------------------------------------- Pd, open mesh
def test_gsdf_pd_on_an_open_mesh_is_one_minus_two_w_times_the_distance():
    """A 4 cm cube without its top face (open, as a reconstruction cut by the grid edge)
    and a small tetrahedron hand with a vertex at the cube's centre, the others 3 mm above
    and 1 mm aside. At the centre every face subtends 4 pi / 6, so w = 5/6, the distance is
    2 cm and libigl's signed distance (1 - 2w) d = -4/3 cm: gSDF's Pd = 4/3 cm, sdfprep's
    (inside by w > 0.5, exact distance) 2 cm. The test's own solid-angle sums and exact
    distances give the same maximum over the four vertices."""
    a = 4 * CM
    v, f = _box((-a / 2, -a / 2, 0.5 - a / 2), (a / 2, a / 2, 0.5 + a / 2))
    centres = v[f].mean(1)
    f = f[~np.isclose(centres[:, 2], 0.5 + a / 2)]          # the top face removed
    c = np.array([0.0, 0.0, 0.5])
    e, h = 0.001, 0.003
    hv = c + np.array([[0, 0, 0], [e, 0, h], [-e / 2, e, h], [-e / 2, -e, h]])
    hf = np.array([[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]])
    w = _solid_angle_winding(v, f, hv)
    assert w[0] == pytest.approx(5 / 6, abs=1e-12)
    lo, hi = v.min(0), v.max(0)
    d = np.minimum.reduce([hv[:, 0] - lo[0], hi[0] - hv[:, 0], hv[:, 1] - lo[1],
                           hi[1] - hv[:, 1], hv[:, 2] - lo[2]])   # walls and bottom
    expected = float(np.max((2 * w - 1) * d)) / CM
    assert expected == pytest.approx(4 / 3, abs=1e-9)
    g = P.interaction(hv, hf, v, f, protocol="gsdf")
    s = P.interaction(hv, hf, v, f, protocol="sdfprep")
    assert g.pd_cm == pytest.approx(expected, abs=1e-7) and g.contact
    assert s.pd_cm == pytest.approx(2.0, abs=1e-9) and s.contact
    np.testing.assert_allclose(P.winding_signed_distance(hv, v, f), (1 - 2 * w) * d,
                               atol=1e-12)


# --------------------------------------------------------------------------- Ote, Hje
def test_object_centre_is_the_centroid_the_model_origin_or_gsdfs_box_centre():
    """A tetrahedron model with its origin at a corner: vertex centroid (2.5, 0.5, 1) cm,
    box centre (5, 1, 2) cm, origin 0, posed by a rotation and a translation. sdfprep takes
    the centroid, AlignSDF the origin, gSDF the origin on ObMan and the posed box centre
    on DexYCB (None without the rest box)."""
    rest = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.02, 0], [0, 0, 0.04]])
    R = Rotation.from_euler("xyz", (30, -20, 50), degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (0.05, -0.02, 0.6)
    posed = rest @ R.T + T[:3, 3]
    wrist = np.array([0.01, 0.0, 0.58])
    kw = {"centroid_wrist": posed.mean(0) - wrist, "object_transform": T, "wrist_cam": wrist}
    box = P.rest_box(posed, T)
    np.testing.assert_allclose(box, [[0, 0, 0], [0.1, 0.02, 0.04]], atol=1e-15)
    got = {(n, ds): P.object_centre_wrist(n, dataset=ds, object_rest_box=box, **kw)
           for n in P.PROTOCOLS for ds in ("obman", "dexycb")}
    for ds in ("obman", "dexycb"):
        np.testing.assert_allclose(got["sdfprep", ds], R @ (0.025, 0.005, 0.01) + T[:3, 3]
                                   - wrist, atol=1e-15)
        np.testing.assert_allclose(got["alignsdf", ds], T[:3, 3] - wrist, atol=1e-15)
    np.testing.assert_allclose(got["gsdf", "obman"], T[:3, 3] - wrist, atol=1e-15)
    np.testing.assert_allclose(got["gsdf", "dexycb"], R @ (0.05, 0.01, 0.02) + T[:3, 3] - wrist,
                               atol=1e-15)
    assert P.object_centre_wrist("gsdf", dataset="dexycb", **kw) is None


def test_gsdf_joint_error_is_in_the_camera_frame():
    """Predicted joints all 1 cm off along x: 0 wrist-relative (sdfprep, AlignSDF), 1 cm in
    the camera frame (gSDF)."""
    g = np.random.default_rng(0).normal(size=(21, 3)) * 0.03 + (0, 0, 0.6)
    p = g + (0.01, 0, 0)
    assert P.joint_error(p, g, "sdfprep") == pytest.approx(0.0, abs=1e-12)
    assert P.joint_error(p, g, "alignsdf") == pytest.approx(0.0, abs=1e-12)
    assert P.joint_error(p, g, "gsdf") == pytest.approx(1.0, rel=1e-12)


@pytest.fixture(scope="module")
def dex_toy(tmp_path_factory):
    """A one-sample toy build named as DexYCB (so gSDF's centre is the box centre), its
    ground truth as the prediction, and three predictions of the object translation."""
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build

    root = tmp_path_factory.mktemp("protocols")
    reader = ToyReader(n=1, objects=("mug",), dataset="dexycb", split="s0_test")
    run_build(reader, BuildConfig(shard_size=1, embed_images=False,
                                  double_sided=DoubleSidedConfig(views=10, resolution=64)),
              root / "build")
    sid = reader.sample_ids()[0]
    s = reader.load(sid, with_image=False)
    wrist = s.hand_joints[0]
    T = s.object_transform
    centres = {"centroid": s.object_vertices.mean(0) - wrist, "origin": T[:3, 3] - wrist,
               "box": 0.5 * (s.object_rest_vertices.min(0) + s.object_rest_vertices.max(0))
               @ T[:3, :3].T + T[:3, 3] - wrist}
    write_reconstruction(root / "pred", sid, Reconstruction(
        RMesh(s.hand_vertices, s.hand_faces), RMesh(s.object_vertices, s.object_faces),
        0, 0, 0, {}), fsync=False)
    return {"root": root, "build": root / "build", "pred": root / "pred", "sid": sid,
            "centres": centres, "reader": reader}


@pytest.mark.parametrize("protocol, centre", [("sdfprep", "centroid"),
                                              ("alignsdf", "origin"), ("gsdf", "box")])
def test_evaluate_scores_ote_against_each_protocols_centre(dex_toy, protocol, centre):
    """The predicted translation equal to the protocol's own centre scores Ote = 0 (float32
    stored transform and wrist: < 1e-5 cm), the other centres their distance (> 1 mm
    here); gSDF's box centre comes from the build's stored rest box, no ground truth
    needed."""
    c = dex_toy["centres"]
    assert min(np.linalg.norm(c[a] - c[b]) for a, b in
               (("centroid", "origin"), ("origin", "box"), ("box", "centroid"))) > 1e-3
    for name, t in c.items():
        write_prediction(dex_toy["pred"], dex_toy["sid"], object_translation_wrist=t,
                         fsync=False)
        row = evaluate_meshes(dex_toy["pred"], dex_toy["build"], n_points=300,
                              protocol=protocol)["samples"][0]
        expected = np.linalg.norm(t - c[centre]) / CM
        assert row["ote_cm"] == pytest.approx(expected, abs=1e-5), (protocol, name)


def test_evaluate_command_protocol_option(dex_toy):
    """--protocol gsdf: recorded in the settings, the F-scores of a perfect prediction are
    those of two independent samplings of one surface, Hve is not reported (a note says
    why); an unknown protocol is a usage error."""
    out = dex_toy["root"] / "g.json"
    r = CliRunner().invoke(cli, ["evaluate", str(dex_toy["pred"]), "--build",
                                 str(dex_toy["build"]), "--dexycb-root", "/nonexistent"])
    assert r.exit_code != 0
    gt = dex_toy["root"] / "gt"
    s = dex_toy["reader"].load(dex_toy["sid"], with_image=False)
    write_reconstruction(gt, dex_toy["sid"], Reconstruction(
        RMesh(s.hand_vertices, s.hand_faces), RMesh(s.object_vertices, s.object_faces),
        0, 0, 0, {}), fsync=False)
    r = CliRunner().invoke(cli, ["evaluate", str(dex_toy["pred"]), "--build",
                                 str(dex_toy["build"]), "--gt", str(gt), "--points", "400",
                                 "--protocol", "gsdf", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "protocol gsdf" in r.output and "F@5mm hand" in r.output
    res = json.loads(out.read_text())
    row = res["samples"][0]
    assert res["settings"]["protocol"] == "gsdf"
    # a perfect prediction, 400 points drawn on each mesh independently: F rises with the
    # threshold towards 1 (with paired streams every F-score would be exactly 1)
    assert 0 < row["fscore_hand_1mm"] < row["fscore_hand_5mm"] < 1
    assert 0 < row["fscore_obj_5mm"] < row["fscore_obj_10mm"] and row["fscore_obj_10mm"] > 0.95
    assert row["hve_cm2"] is None and any("no Hve" in n for n in res["notes"])
    r = CliRunner().invoke(cli, ["evaluate", str(dex_toy["pred"]), "--build",
                                 str(dex_toy["build"]), "--protocol", "hasson"])
    assert r.exit_code == 2 and "hasson" in r.output
