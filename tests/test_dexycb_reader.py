"""DexYCB reader, dry-run filters and id lists on synthetic trees.

References are computed here from the files themselves (numpy npz, PyYAML, a plain OBJ
``v`` reader, smplx's MANO layer for the hand), not through the reader.
"""

from __future__ import annotations

import io
import json
import math
import pickle

import numpy as np
import pytest
import yaml
from PIL import Image

from sdfprep.datasets.base import HandObjectSample
from sdfprep.datasets.dexycb import (
    DexYCBConfig,
    DexYCBReader,
    count_filters,
    export_id_list,
)
from sdfprep.errors import ConfigError, DatasetError
from sdfprep.mano import load_mano
from sdfprep.synthetic.dexycb import write_synthetic_dexycb

from .dexycb_fixtures import small_reader


def _labels(tree, ref):
    with np.load(tree.root / ref.labels_relpath) as z:
        return {k: z[k] for k in z.files}


def _betas(tree, ref):
    with open(tree.root / "calibration" / f"mano_{ref.mano_calib}" / "mano.yml") as fh:
        return np.asarray(yaml.safe_load(fh)["betas"], np.float64)


def _obj_vertices(path):
    with open(path) as fh:
        return np.array([[float(t) for t in ln.split()[1:4]] for ln in fh if ln.startswith("v ")])


def _find(reader, tree, kind=None, side=None):
    for sid in reader.sample_ids():
        r = reader.ref(sid)
        if side is not None and r.mano_side != side:
            continue
        if kind is not None and tree.kind(r.subject, r.sequence, r.serial, r.frame) != kind:
            continue
        return sid
    raise LookupError((kind, side))


@pytest.fixture(scope="module")
def reader(dexycb_small):
    return small_reader(dexycb_small, sides=("right", "left"))


# ----------------------------------------------------------------------------- load
def test_load_fields_shapes_dtypes(reader, dexycb_small):
    sid = _find(reader, dexycb_small, "contact", "right")
    s = reader.load(sid)
    assert isinstance(s, HandObjectSample)
    assert (s.sample_id, s.dataset, s.split) == (sid, "dexycb", "s0_train")
    for name, shape, dtype in [
        ("hand_vertices", (778, 3), np.float64), ("hand_faces", (1552, 3), np.int64),
        ("hand_joints", (21, 3), np.float64), ("hand_face_labels", (1552, 2), np.int8),
        ("mano_pose", (48,), np.float64), ("mano_betas", (10,), np.float64),
        ("object_transform", (4, 4), np.float64), ("camera_intrinsics", (3, 3), np.float64),
    ]:
        arr = getattr(s, name)
        assert arr.shape == shape and arr.dtype == dtype, name
    assert s.object_vertices.shape == s.object_rest_vertices.shape
    assert s.object_vertices.dtype == np.float64 and s.object_faces.dtype == np.int64
    assert s.object_faces.max() < len(s.object_vertices)
    assert s.hand_side == "right" and s.mano_fit_error == 0.0
    ref = reader.ref(sid)
    assert s.object_model_id == f"ycb/{ref.grasp_ycb_name}"
    assert s.image_path == ref.color_relpath and (dexycb_small.root / s.image_path).is_file()
    im = Image.open(io.BytesIO(s.image))
    assert im.format == "JPEG" and im.size == (256, 256)
    e = s.extra
    assert (e["subject"], e["sequence"], e["serial"], e["frame"]) == (
        ref.subject, ref.sequence, ref.serial, ref.frame)
    assert e["mano_side"] == "right" and e["mano_calib"] == ref.mano_calib
    assert e["ycb_id"] == ref.grasp_ycb_id and e["ycb_grasp_ind"] == ref.ycb_grasp_ind
    assert e["joint_3d"].shape == (21, 3) and e["intrinsics_full"].shape == (3, 3)
    assert e["valid"] is True
    # camera frame, metres: the hand is 0.5-0.8 m in front of the camera and ~0.2 m big
    assert 0.4 < s.hand_joints[0, 2] < 0.9
    assert 0.1 < np.ptp(s.hand_vertices, axis=0).max() < 0.3
    no_img = reader.load(sid, with_image=False)
    assert no_img.image is None and np.array_equal(no_img.camera_intrinsics, s.camera_intrinsics)


#: manopth's 21-joint order from MANO's 16 native joints (written out from the MANO
#: kinematic tree, not taken from sdfprep): wrist; thumb, index, middle, ring, little, each
#: MCP, PIP, DIP then the tip vertex.
NATIVE_OF_21 = {0: 0, 1: 13, 2: 14, 3: 15, 5: 1, 6: 2, 7: 3, 9: 4, 10: 5, 11: 6, 13: 10, 14: 11,
                15: 12, 17: 7, 18: 8, 19: 9}
TIP_VERTICES = {"right": (745, 317, 444, 556, 673), "left": (745, 317, 445, 556, 673)}


def _smplx_forward(clean_mano_dir, side, pose_m, betas):
    """The hand by smplx's MANO layer (mean added, as DexYCB needs): an implementation
    independent of the one the generator used for ``pose_m``. smplx turns its PCA path off
    for 45 components, so the 45 coefficients are mapped to axis-angle here, with the
    components read from the pickle by plain ``pickle``."""
    smplx = pytest.importorskip("smplx")
    torch = pytest.importorskip("torch")
    with open(clean_mano_dir / f"MANO_{side.upper()}.pkl", "rb") as fh:
        components = np.asarray(pickle.load(fh, encoding="latin1")["hands_components"])
    layer = smplx.MANO(model_path=str(clean_mano_dir), is_rhand=side == "right", use_pca=False,
                       flat_hand_mean=False, num_betas=10, dtype=torch.float64, batch_size=1)
    t = {k: torch.from_numpy(np.asarray(v, np.float64)[None]) for k, v in
         dict(global_orient=pose_m[:3], hand_pose=pose_m[3:48] @ components,
              transl=pose_m[48:51], betas=betas).items()}
    with torch.no_grad():
        out = layer(**t, return_full_pose=True)
    verts, native = out.vertices.numpy()[0], out.joints.numpy()[0][:16]
    joints = np.zeros((21, 3))
    for j21, jn in NATIVE_OF_21.items():
        joints[j21] = native[jn]
    joints[[4, 8, 12, 16, 20]] = verts[list(TIP_VERTICES[side])]
    return verts, joints, out.full_pose.numpy()[0]


@pytest.mark.parametrize("side", ["right", "left"])
def test_hand_equals_independent_forward_pass(reader, dexycb_small, clean_mano_dir, side):
    sid = _find(reader, dexycb_small, "contact", side)
    ref = reader.ref(sid)
    s = reader.load(sid, with_image=False)
    lab = _labels(dexycb_small, ref)
    # the chumpy-free copy smplx reads is the same synthetic model as the tree's
    for name in ("v_template", "shapedirs", "posedirs", "hands_components", "hands_mean"):
        np.testing.assert_array_equal(getattr(load_mano(clean_mano_dir, side), name),
                                      getattr(load_mano(dexycb_small.mano_root, side), name))
    pose_m = lab["pose_m"][0].astype(np.float64)
    betas = _betas(dexycb_small, ref)
    verts, joints, full_pose = _smplx_forward(clean_mano_dir, side, pose_m, betas)
    assert s.hand_side == side
    np.testing.assert_allclose(s.hand_vertices, verts, atol=1e-6)  # float64 on both sides
    np.testing.assert_allclose(s.hand_joints, joints, atol=1e-6)
    np.testing.assert_allclose(s.mano_pose, full_pose, atol=1e-9)
    np.testing.assert_allclose(s.hand_joints, lab["joint_3d"][0], atol=1e-6)  # labels agree
    np.testing.assert_array_equal(s.extra["joint_3d"], lab["joint_3d"][0])
    other = "left" if side == "right" else "right"
    wrong, _, _ = _smplx_forward(clean_mano_dir, other, pose_m, betas)
    assert np.abs(wrong - s.hand_vertices).max() > 0.01  # the side matters


def test_object_equals_pose_y_applied_to_model(reader, dexycb_small):
    sid = _find(reader, dexycb_small, "far")
    ref = reader.ref(sid)
    s = reader.load(sid, with_image=False)
    lab = _labels(dexycb_small, ref)
    rest = _obj_vertices(dexycb_small.root / "models" / ref.grasp_ycb_name / "textured_simple.obj")
    P = lab["pose_y"][ref.ycb_grasp_ind].astype(np.float64)
    np.testing.assert_allclose(s.object_rest_vertices, rest, atol=1e-12)
    np.testing.assert_allclose(s.object_vertices, rest @ P[:, :3].T + P[:, 3], atol=1e-12)
    np.testing.assert_allclose(s.object_transform[:3], P, atol=0)
    np.testing.assert_array_equal(s.object_transform[3], [0, 0, 0, 1])
    # the same model object is shared (loaded once per process)
    assert reader.ycb_model(ref.grasp_ycb_id)[0] is reader.ycb_model(ref.grasp_ycb_id)[0]


def test_crop_intrinsics_and_pixels(reader, dexycb_small):
    sid = _find(reader, dexycb_small, "contact")
    s = reader.load(sid)
    p = s.camera_intrinsics @ s.hand_joints[0]
    np.testing.assert_allclose(p[:2] / p[2], [128.0, 128.0], atol=1e-9)
    K = s.extra["intrinsics_full"]
    x0, y0 = s.extra["crop_origin"]
    q = K @ s.hand_joints[0]
    np.testing.assert_allclose([x0 + 240, y0 + 240], q[:2] / q[2], atol=1e-9)
    # any point projects consistently: crop = (full - origin) * 256 / 480
    pt = s.hand_vertices[100]
    a, b = K @ pt, s.camera_intrinsics @ pt
    np.testing.assert_allclose(b[:2] / b[2], (a[:2] / a[2] - [x0, y0]) * 256 / 480, atol=1e-9)
    # pixel content: the synthetic colour image encodes x in red, y in green
    crop = np.asarray(Image.open(io.BytesIO(s.image)).convert("RGB")).astype(float)
    scale = 480 / 256
    checked_in = checked_out = 0
    for v in range(8, 256, 24):
        for u in range(8, 256, 24):
            X, Y = x0 + u * scale, y0 + v * scale
            if 3 <= X <= 636 and 3 <= Y <= 476:
                assert abs(crop[v, u, 0] - X * 255 / 639) < 6
                assert abs(crop[v, u, 1] - Y * 255 / 479) < 6
                checked_in += 1
            elif X < -3 or X > 642 or Y < -3 or Y > 482:
                assert crop[v, u].max() < 12  # black padding
                checked_out += 1
    assert checked_in > 20
    assert checked_out > 0 or (y0 >= 0 and y0 + 480 <= 480)


def test_invalid_frame_validity(reader, dexycb_small):
    bad = _find(reader, dexycb_small, "invalid")
    good = _find(reader, dexycb_small, "mesh_only")
    valid, reason = reader.frame_validity(bad)
    assert not valid and "-1" in reason
    assert reader.frame_validity(good) == (True, "ok")
    s = reader.load(bad, with_image=True)  # loadable, flagged
    assert s.extra["valid"] is False and s.extra["invalid_reason"]
    assert len(s.image) > 0


def test_distances_match_generator(reader, dexycb_small):
    for kind in ("contact", "mesh_only", "far"):
        sid = _find(reader, dexycb_small, kind)
        r = reader.ref(sid)
        e = dexycb_small.entry(r.subject, r.sequence, r.serial, r.frame)
        d = reader.hand_object_distances(sid)
        assert d.mesh_distance == pytest.approx(e.mesh_distance, abs=2e-6), kind
        assert d.vertex_distance == pytest.approx(e.vertex_distance, abs=1e-9), kind
        assert d.vertex_distance >= d.mesh_distance - 1e-9
        assert not d.intersecting, kind
        if kind == "mesh_only":
            assert d.mesh_distance <= 0.005 < d.vertex_distance


# ----------------------------------------------------------------------------- filters
def _keys(reader):
    out = []
    for sid in reader.sample_ids():
        r = reader.ref(sid)
        out.append((r.subject, r.sequence, r.serial, r.frame))
    return out


@pytest.mark.parametrize("rule", ["mesh", "vertex"])
@pytest.mark.parametrize("sides", [("right",), ("right", "left")])
def test_filter_counts_match_ground_truth(dexycb_small, rule, sides):
    rd = small_reader(dexycb_small, sides=sides)
    fc = count_filters(rd, contact_rule=rule)
    keys = _keys(rd)
    exp = dexycb_small.expected_counts(keys, sides=sides, contact_rule=rule)
    got = {k: getattr(fc, k) for k in ("raw", "after_side", "after_valid", "after_contact")}
    assert got == exp
    assert fc.errors == 0 and fc.raw == len(rd.sample_ids())
    assert exp["raw"] > exp["after_side"] or sides == ("right", "left")
    assert exp["after_side"] > exp["after_valid"] > exp["after_contact"] > 0
    status_of_kind = {"contact": "kept", "mesh_only": "kept" if rule == "mesh" else "no_contact",
                      "far": "no_contact", "invalid": "invalid_frame"}
    for key, st in zip(keys, fc.samples, strict=True):
        info = dexycb_small.seq_info[key[:2]]
        kind = dexycb_small.kind(*key)
        want = "side" if info.side not in sides else status_of_kind[kind]
        assert st.status == want, (key, kind, st)
        if want in ("kept", "no_contact"):  # both distances recorded whatever the rule
            e = dexycb_small.entry(*key)
            assert st.mesh_distance == pytest.approx(e.mesh_distance, abs=2e-6)
            assert st.vertex_distance == pytest.approx(e.vertex_distance, abs=1e-9)
        else:
            assert math.isnan(st.mesh_distance) and math.isnan(st.vertex_distance)
    other = "vertex" if rule == "mesh" else "mesh"
    assert len(fc.kept_ids_under(other)) == dexycb_small.expected_counts(
        keys, sides=sides, contact_rule=other)["after_contact"]
    assert fc.chain()[0] == ("split", fc.raw)


def test_filter_counts_workers_and_threshold(dexycb_small):
    rd = small_reader(dexycb_small)
    one = count_filters(rd, contact_rule="vertex", threshold=0.02)
    two = count_filters(rd, contact_rule="vertex", threshold=0.02, workers=2, chunk_size=64)
    assert one.as_dict() == two.as_dict()
    assert [s.status for s in one.samples] == [s.status for s in two.samples]
    exp = dexycb_small.expected_counts(_keys(rd), contact_rule="vertex", threshold=0.02)
    assert one.after_contact == exp["after_contact"]
    with pytest.raises(ConfigError):
        count_filters(rd, contact_rule="chamfer")
    with pytest.raises(ConfigError):
        count_filters(rd, threshold=-1)


def test_export_id_list(tmp_path, dexycb_small):
    rd = small_reader(dexycb_small)
    fc = count_filters(rd, sample_ids=rd.sample_ids()[:40])
    path = export_id_list(fc.kept_ids, tmp_path / "splits" / "train.json")
    data = json.loads(path.read_text())
    assert data == fc.kept_ids and all(len(x) == 8 and x.isdigit() for x in data)
    export_id_list([0, "5", "00000123", 464351], tmp_path / "b.json")
    assert json.loads((tmp_path / "b.json").read_text()) == [
        "00000000", "00000005", "00000123", "00464351"]
    with pytest.raises(ConfigError):
        export_id_list(["1", "01"], tmp_path / "c.json")


# ----------------------------------------------------------------------------- errors
@pytest.fixture
def tiny(tmp_path):
    tree = write_synthetic_dexycb(tmp_path / "dy", frames_per_sequence=1, subjects=1,
                                  sequences=5, seed=1, kind_probs={"contact": 1.0})
    return tree, small_reader(tree, setup="s0", subset="val", sides=("right", "left"))


def test_missing_labels_file(tiny):
    tree, rd = tiny
    sid = rd.sample_ids()[3]
    path = tree.root / rd.ref(sid).labels_relpath
    path.unlink()
    with pytest.raises(DatasetError, match=rf"sample {sid}.*{path.name}.*not found"):
        rd.load(sid)
    with pytest.raises(DatasetError, match=str(path)):
        rd.frame_validity(sid)
    fc = count_filters(rd)
    assert fc.errors == 1 and fc.samples[3].status == "error" and sid in fc.samples[3].reason
    with pytest.raises(DatasetError):
        count_filters(rd, on_error="raise")


def test_corrupt_npz(tiny):
    tree, rd = tiny
    sid = rd.sample_ids()[2]
    path = tree.root / rd.ref(sid).labels_relpath
    data = path.read_bytes()
    path.unlink()  # break the hard link before writing
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=rf"sample {sid}.*{path}.*corrupt"):
        rd.load(sid)
    path.unlink()
    np.savez(path, pose_m=np.zeros((1, 51)))
    with pytest.raises(DatasetError, match=rf"sample {sid}.*lacks pose_y, joint_3d"):
        rd.load(sid)


def test_missing_model(tiny):
    tree, rd = tiny
    sid = rd.sample_ids()[0]
    name = rd.ref(sid).grasp_ycb_name
    path = tree.root / "models" / name / "textured_simple.obj"
    path.unlink()
    with pytest.raises(DatasetError, match=rf"sample {sid}.*{path}"):
        rd.load(sid)
    with pytest.raises(DatasetError, match=rf"sample {sid}.*{name}"):
        rd.hand_object_distances(sid)


def test_bad_meta_yml(tiny):
    tree, _ = tiny
    seq = tree.sequences[tree.subjects[0]][4]
    meta = tree.root / tree.subjects[0] / seq / "meta.yml"
    good = meta.read_text()
    meta.write_text("num_frames: [1\n")
    with pytest.raises(DatasetError, match=rf"{meta}.*not valid YAML"):
        small_reader(tree, subset="val").sample_ids()
    meta.write_text(good.replace("ycb_grasp_ind", "grasp"))
    with pytest.raises(DatasetError, match=rf"{meta}.*{seq}.*ycb_grasp_ind"):
        small_reader(tree, subset="val").sample_ids()
    meta.write_text(good.replace("mano_sides:\n- right", "mano_sides:\n- both")
                    .replace("mano_sides:\n- left", "mano_sides:\n- both"))
    with pytest.raises(DatasetError, match="mano_sides"):
        small_reader(tree, subset="val").sample_ids()


def test_unknown_sample_id(tiny):
    _, rd = tiny
    for bad in ("99999999", "abc", "-1"):
        with pytest.raises(DatasetError, match="not"):
            rd.load(bad)


# ----------------------------------------------------------------------------- config
def test_reader_pickles(reader, dexycb_small):
    sid = _find(reader, dexycb_small, "contact")
    before = reader.load(sid, with_image=False)
    blob = pickle.dumps(reader)
    assert len(blob) < 2000  # config only, no models or index
    clone = pickle.loads(blob)
    assert clone.config == reader.config and clone.split == reader.split
    after = clone.load(sid, with_image=False)
    np.testing.assert_array_equal(after.hand_vertices, before.hand_vertices)
    np.testing.assert_array_equal(after.object_vertices, before.object_vertices)


def test_config_validation(tmp_path):
    c = DexYCBConfig(tmp_path, tmp_path, "S1", "Test", sides="left")
    assert (c.setup, c.subset, c.sides, c.split) == ("s1", "test", ("left",), "s1_test")
    assert DexYCBReader(c).split == "s1_test"
    for kwargs in ({"setup": "s5"}, {"subset": "all"}, {"sides": ()}, {"sides": ("middle",)},
                   {"sides": ("right", "right")}, {"strict": "yes"}):
        with pytest.raises(ConfigError):
            DexYCBConfig(tmp_path, tmp_path, **kwargs)
    with pytest.raises(ConfigError):
        DexYCBConfig("", tmp_path)
    with pytest.raises(ConfigError):
        DexYCBReader("not a config")
