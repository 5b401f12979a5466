"""ObMan reader and synthetic ObMan generator, on synthetic trees written in tmp folders."""

from __future__ import annotations

import os
import pickle
import pickletools
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sdfprep import DoubleSidedConfig, double_sided_test, mesh_topology, signed_distance
from sdfprep.datasets.base import HandObjectSample
from sdfprep.datasets.obman import OBMAN_INTRINSICS, ObManConfig, ObManReader
from sdfprep.datasets.shapenet import parse_obj, read_model_cache
from sdfprep.errors import ConfigError, DatasetError, MeshError
from sdfprep.mano import load_mano, mano_forward
from sdfprep.synthetic.obman import MODEL_NAMES, reference_mesh, write_synthetic_obman

from .obman_fixtures import (
    N_SAMPLES,
    blender_to_cv,
    meta_path,
    read_meta_unsafe,
    sample_of_model,
    write_meta,
)


# ============================================================================ ids, config
def test_sample_ids_sorted_with_gaps(obman_tree, obman_reader):
    ids = obman_reader.sample_ids()
    assert ids == sorted(ids) == obman_tree.ids
    assert len(ids) == N_SAMPLES
    assert all(len(s) == 8 and s.isdigit() for s in ids)
    frames = [int(s) for s in ids]
    assert frames[-1] > len(frames) - 1  # gaps: every 3rd frame index was skipped
    assert all(f % 3 != 2 for f in frames)
    assert obman_reader.dataset == "obman" and obman_reader.split == "train"


def test_sample_ids_ignore_other_files(tree_copy):
    meta = tree_copy.obman_root / "train" / "meta"
    (meta / "README.txt").write_text("x")
    (meta / "123.pkl").write_bytes(b"")
    assert ObManReader(tree_copy.config()).sample_ids() == tree_copy.ids


def test_missing_split_folder(obman_tree):
    reader = ObManReader(ObManConfig(str(obman_tree.obman_root), str(obman_tree.shapenet_root),
                                     str(obman_tree.mano_root), split="test"))
    with pytest.raises(DatasetError, match="meta"):
        reader.sample_ids()


def test_config_validation(obman_tree):
    with pytest.raises(ConfigError, match="split"):
        ObManConfig("a", "b", "c", split="training")
    with pytest.raises(ConfigError, match="obman_root"):
        ObManConfig("", "b", "c")
    cfg = ObManConfig(Path("a"), Path("b"), Path("c"), "val")
    assert cfg.obman_root == "a" and isinstance(cfg.shapenet_root, str)
    with pytest.raises(ConfigError):
        ObManReader("not a config")


# ============================================================================ one sample
def test_load_shapes_dtypes_frames(obman_tree, obman_reader):
    for sid in obman_tree.ids:
        s = obman_reader.load(sid)
        raw = read_meta_unsafe(meta_path(obman_tree, sid))
        assert isinstance(s, HandObjectSample)
        assert (s.sample_id, s.dataset, s.split, s.hand_side) == (sid, "obman", "train", "right")
        for name, shape, dtype in [
            ("hand_vertices", (778, 3), np.float64), ("hand_faces", (1552, 3), np.int64),
            ("hand_joints", (21, 3), np.float64), ("hand_face_labels", (1552, 2), np.int8),
            ("mano_pose", (48,), np.float64), ("mano_betas", (10,), np.float64),
            ("object_transform", (4, 4), np.float64), ("camera_intrinsics", (3, 3), np.float64),
        ]:
            a = getattr(s, name)
            assert a.shape == shape and a.dtype == dtype, name
        nv = len(s.object_rest_vertices)
        assert s.object_vertices.shape == (nv, 3) and s.object_vertices.dtype == np.float64
        assert s.object_rest_vertices.dtype == np.float64
        assert s.object_faces.dtype == np.int64 and s.object_faces.shape[1] == 3
        # Blender -> OpenCV, exactly
        assert np.array_equal(s.hand_vertices, raw["verts_3d"].astype(np.float64) * [1, -1, -1])
        assert np.array_equal(s.hand_joints[0], blender_to_cv(raw["coords_3d"][0]))
        assert np.array_equal(s.hand_joints, blender_to_cv(raw["coords_3d"]))
        assert (s.hand_vertices[:, 2] > 0.3).all()  # in front of the OpenCV camera
        # object: independent formula from affine_transform (no extra obj_scale)
        A = raw["affine_transform"].astype(np.float64)
        homo = np.c_[s.object_rest_vertices, np.ones(nv)]
        expect = blender_to_cv((homo @ A.T)[:, :3])
        np.testing.assert_allclose(s.object_vertices, expect, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            s.object_transform @ np.c_[s.object_rest_vertices, np.ones(nv)].T,
            np.c_[s.object_vertices, np.ones(nv)].T, atol=1e-12)
        truth = obman_tree.samples[sid]
        assert s.object_model_id == f"shapenet/{truth.class_id}/{truth.model_id}"
        assert np.array_equal(s.camera_intrinsics, OBMAN_INTRINSICS)
        # the projection of the joints matches the stored coords_2d
        uv = s.hand_joints @ s.camera_intrinsics.T
        np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], raw["coords_2d"], atol=1e-3)
        # image
        assert s.image_path == f"train/rgb/{sid}.jpg"
        assert s.image == (obman_tree.obman_root / s.image_path).read_bytes()
        # extra
        e = s.extra
        assert e["class_id"] == truth.class_id and e["shapenet_model_id"] == truth.model_id
        assert e["obj_scale"] == pytest.approx(raw["obj_scale"])
        assert e["affine_scale"] == pytest.approx(raw["obj_scale"], rel=1e-5)
        for key in ("grasp_quality", "grasp_epsilon", "grasp_volume", "z"):
            assert e[key] == pytest.approx(raw[key])
        assert e["side"] == "right"
        assert e["affine_transform"].shape == (4, 4)
        assert e["mano_fit_rms"] == s.mano_fit_error


def test_mano_pose_recovery(obman_tree, obman_reader):
    model = load_mano(obman_tree.mano_root, "right")
    for sid in obman_tree.ids[:5]:
        s = obman_reader.load(sid, with_image=False)
        assert s.mano_fit_error < 1e-5  # exact MANO hands, float32 storage only
        assert np.array_equal(s.mano_betas, np.zeros(10))
        out = mano_forward(model, s.mano_pose, trans=s.extra["mano_trans"],
                           pose_format="axisang", flat_hand_mean=True)
        assert np.abs(out.vertices - s.hand_vertices).max() < 1e-5
        # the articulation is the PCA pose (flat mean) in axis-angle
        raw = read_meta_unsafe(meta_path(obman_tree, sid))
        np.testing.assert_allclose(s.mano_pose[3:], raw["pca_pose"] @ model.hands_components,
                                   atol=1e-12)


def test_with_image_false(obman_tree, obman_reader):
    s = obman_reader.load(obman_tree.ids[0], with_image=False)
    assert s.image is None and s.image_path.endswith(".jpg")


def test_object_path_rebuilt_not_stored(obman_tree, obman_reader):
    sid = obman_tree.ids[0]
    raw = read_meta_unsafe(meta_path(obman_tree, sid))
    assert raw["obj_path"].startswith("/sequoia/data2/dataset/shapenet/ShapeNetCore.v2/")
    assert not os.path.exists(raw["obj_path"])
    s = obman_reader.load(sid, with_image=False)
    t = obman_tree.samples[sid]
    assert s.extra["object_file"].startswith(os.path.join(t.class_id, t.model_id, "models"))


def test_pkl_cache_preferred_and_equal_to_obj(tree_copy):
    sid = sample_of_model(tree_copy, "can")
    folder = tree_copy.model_dir("can")
    pkl, obj = folder / "model_normalized.pkl", folder / "model_normalized.obj"
    assert pkl.is_file() and obj.is_file()
    with_cache = ObManReader(tree_copy.config()).load(sid, with_image=False)
    assert with_cache.extra["object_file"].endswith("model_normalized.pkl")
    cache_v, cache_f = read_model_cache(str(pkl))
    assert np.array_equal(with_cache.object_rest_vertices, cache_v)
    # the cache wins over the OBJ: a modified cache shows up in the sample
    pkl.write_bytes(pickle.dumps({"vertices": (2 * cache_v).astype(np.float32),
                                  "faces": cache_f}, protocol=3))
    doubled = ObManReader(tree_copy.config()).load(sid, with_image=False)
    np.testing.assert_allclose(doubled.object_rest_vertices, 2 * cache_v)
    # without the cache, the OBJ gives the same mesh
    pkl.unlink()
    from_obj = ObManReader(tree_copy.config()).load(sid, with_image=False)
    assert from_obj.extra["object_file"].endswith("model_normalized.obj")
    assert np.array_equal(from_obj.object_faces, with_cache.object_faces)
    np.testing.assert_allclose(from_obj.object_rest_vertices, with_cache.object_rest_vertices,
                               atol=1e-7)


def test_large_model_faces_not_wrapped(obman_tree, obman_reader):
    sid = sample_of_model(obman_tree, "bottle")
    s = obman_reader.load(sid, with_image=False)
    v, f = s.object_rest_vertices, s.object_faces
    assert len(v) > 32767 and f.max() == len(v) - 1 and f.min() == 0
    assert f.dtype == np.int64
    # every triangle owns its three consecutive vertices (f i/i/i tokens)
    assert np.array_equal(f, np.arange(3 * len(f)).reshape(-1, 3))
    assert (f.astype(np.int16) != f).any()  # what ObMan's int16 cast would have broken
    # stored two-sided (every triangle twice); closed once welded and the twins reduced
    assert obman_tree.models["bottle"].twin_faces == len(f) // 2
    assert mesh_topology(*reference_mesh("bottle")).is_closed


def test_multi_group_model_keeps_all_parts(obman_tree, obman_reader):
    sid = sample_of_model(obman_tree, "mug")
    s = obman_reader.load(sid, with_image=False)
    obj = (obman_tree.model_dir("mug") / "model_normalized.obj").read_text()
    assert obj.count("\no ") == 2 and obj.count("\ng ") == 2
    topo = mesh_topology(s.object_rest_vertices, s.object_faces)
    assert topo.components == 2  # stored two-sided: closed once the twins are reduced
    assert mesh_topology(*reference_mesh("mug")).is_closed
    assert len(s.object_faces) == obman_tree.models["mug"].n_faces


def test_object_model_lru_cache(obman_tree):
    reader = ObManReader(obman_tree.config())
    m = obman_tree.models["mug"]
    v1, f1 = reader.object_model(m.class_id, m.model_id)
    v2, f2 = reader.object_model(m.class_id, m.model_id)
    assert v1 is v2 and f1 is f2
    assert not v1.flags.writeable and not f1.flags.writeable
    a = reader.load(obman_tree.ids[1], with_image=False)
    assert a.object_rest_vertices is v1  # shared by samples of the same model


def test_reader_pickles(obman_tree, obman_reader):
    obman_reader.load(obman_tree.ids[0])  # fill the caches first
    blob = pickle.dumps(obman_reader)
    assert len(blob) < 2000  # only the config travels
    clone = pickle.loads(blob)
    assert clone.sample_ids() == obman_reader.sample_ids()
    a, b = obman_reader.load(obman_tree.ids[2]), clone.load(obman_tree.ids[2])
    assert np.array_equal(a.hand_vertices, b.hand_vertices)
    assert np.array_equal(a.object_vertices, b.object_vertices)
    assert np.array_equal(a.mano_pose, b.mano_pose)


# ============================================================================ errors
def _check_msg(err, sid, path):
    msg = str(err.value)
    assert sid in msg, msg
    assert str(path) in msg, msg


def test_truncated_meta(tree_copy):
    sid = tree_copy.ids[1]
    p = meta_path(tree_copy, sid)
    p.write_bytes(p.read_bytes()[:200])
    with pytest.raises(DatasetError) as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, p)


def test_empty_and_garbage_meta(tree_copy):
    reader = ObManReader(tree_copy.config())
    for sid, data in zip(tree_copy.ids[:2], (b"", b"not a pickle at all"), strict=True):
        p = meta_path(tree_copy, sid)
        p.write_bytes(data)
        with pytest.raises(DatasetError) as err:
            reader.load(sid)
        _check_msg(err, sid, p)


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_disallowed_global_refused(tree_copy, tmp_path):
    sid = tree_copy.ids[0]
    p = meta_path(tree_copy, sid)
    meta = read_meta_unsafe(p)
    marker = tmp_path / "pwned"
    meta["bg_path"] = _Evil(marker)
    write_meta(p, meta)
    assert b"system" in p.read_bytes()
    with pytest.raises(DatasetError, match="not allowed") as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, p)
    assert not marker.exists()


def test_disallowed_class_refused(tree_copy):
    sid = tree_copy.ids[0]
    p = meta_path(tree_copy, sid)
    meta = read_meta_unsafe(p)
    meta["extra"] = Path("x")
    write_meta(p, meta)
    with pytest.raises(DatasetError, match="pathlib"):
        ObManReader(tree_copy.config()).load(sid)


def test_modern_numpy_pickle_accepted(tree_copy):
    """Meta re-pickled by numpy 2 (numpy._core names) loads like the numpy 1 original."""
    sid = tree_copy.ids[0]
    p = meta_path(tree_copy, sid)
    before = ObManReader(tree_copy.config()).load(sid, with_image=False)
    meta = read_meta_unsafe(p)
    meta["obj_scale"] = np.float64(meta["obj_scale"])  # numpy scalars: multiarray.scalar
    meta["z"] = np.float32(meta["z"])
    meta["pca_pose"] = meta["pca_pose"].astype(">f8")  # non-native byte order
    write_meta(p, meta)
    globals_ = {a for op, a, _ in pickletools.genops(p.read_bytes()) if op.name == "GLOBAL"}
    assert "numpy._core.multiarray _reconstruct" in globals_
    after = ObManReader(tree_copy.config()).load(sid, with_image=False)
    assert np.array_equal(before.hand_vertices, after.hand_vertices)
    assert np.array_equal(before.mano_pose, after.mano_pose)
    assert after.extra["obj_scale"] == before.extra["obj_scale"]
    assert isinstance(after.extra["z"], float)


@pytest.mark.parametrize("key,value,match", [
    ("verts_3d", "nan", "NaN"),
    ("coords_3d", "inf", "NaN/inf"),
    ("affine_transform", "nan", "NaN"),
    ("verts_3d", "shape", "shape"),
    ("pca_pose", "missing", "missing"),
    ("side", "left", "side"),
    ("affine_transform", "lastrow", "last row"),
    ("class_id", "int", "str"),
])
def test_bad_meta_content(tree_copy, key, value, match):
    sid = tree_copy.ids[3]
    p = meta_path(tree_copy, sid)
    meta = read_meta_unsafe(p)
    if value in ("nan", "inf"):
        a = meta[key].copy()
        a.flat[5] = np.nan if value == "nan" else np.inf
        meta[key] = a
    elif value == "shape":
        meta[key] = meta[key][:777]
    elif value == "missing":
        del meta[key]
    elif value == "left":
        meta[key] = "left"
    elif value == "lastrow":
        meta[key] = meta[key].copy()
        meta[key][3, 0] = 0.5
    elif value == "int":
        meta[key] = 2946921
    write_meta(p, meta)
    with pytest.raises(DatasetError, match=match) as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, p)


def test_missing_meta_and_bad_id(tree_copy):
    reader = ObManReader(tree_copy.config())
    with pytest.raises(DatasetError) as err:
        reader.load("00000002")  # a gap
    _check_msg(err, "00000002", meta_path(tree_copy, "00000002"))
    with pytest.raises(DatasetError, match="8 digits"):
        reader.load("../../etc")


def test_missing_image(tree_copy):
    sid = tree_copy.ids[0]
    img = tree_copy.obman_root / "train" / "rgb" / f"{sid}.jpg"
    img.unlink()
    reader = ObManReader(tree_copy.config())
    with pytest.raises(DatasetError) as err:
        reader.load(sid)
    _check_msg(err, sid, img)
    assert reader.load(sid, with_image=False).image is None


def test_missing_shapenet_model(tree_copy):
    sid = sample_of_model(tree_copy, "mug")
    folder = tree_copy.model_dir("mug")
    (folder / "model_normalized.obj").unlink()
    with pytest.raises(DatasetError) as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, folder / "model_normalized.obj")


def test_corrupt_obj(tree_copy):
    sid = sample_of_model(tree_copy, "mug")
    obj = tree_copy.model_dir("mug") / "model_normalized.obj"
    lines = obj.read_text().splitlines()
    lines[10] = "v 0.1 zero 0.3"
    obj.write_text("\n".join(lines))
    with pytest.raises(DatasetError, match="line 11") as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, obj)


def test_obj_face_index_out_of_range(tree_copy):
    sid = sample_of_model(tree_copy, "bowl")
    obj = tree_copy.model_dir("bowl") / "model_normalized.obj"
    obj.write_text(obj.read_text() + "f 1/1/1 2/2/2 99999/1/1\n")
    with pytest.raises(MeshError, match="out of range") as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, obj)


def test_cache_face_index_out_of_range(tree_copy):
    sid = sample_of_model(tree_copy, "remote")
    pkl = tree_copy.model_dir("remote") / "model_normalized.pkl"
    v, f = read_model_cache(str(pkl))
    f = f.copy()
    f[0, 0] = len(v)
    pkl.write_bytes(pickle.dumps({"vertices": v.astype(np.float32), "faces": f}, protocol=3))
    with pytest.raises(MeshError) as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, pkl)


def test_corrupt_cache(tree_copy):
    sid = sample_of_model(tree_copy, "remote")
    pkl = tree_copy.model_dir("remote") / "model_normalized.pkl"
    pkl.write_bytes(pkl.read_bytes()[:-30])
    with pytest.raises(DatasetError) as err:
        ObManReader(tree_copy.config()).load(sid)
    _check_msg(err, sid, pkl)
    pkl.write_bytes(pickle.dumps([1, 2, 3], protocol=3))
    with pytest.raises(DatasetError, match="'vertices'"):
        ObManReader(tree_copy.config()).load(sid)


# ============================================================================ OBJ parser
def _obj(tmp_path, text) -> str:
    p = tmp_path / "m.obj"
    p.write_text(text)
    return str(p)


def test_obj_parser_tokens_quads_groups(tmp_path):
    text = """mtllib m.mtl
o first
g first
usemtl a
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
f 1/1/1 2/1/1 3/1/1 4/1/1
o second
v 0 0 1
v 1 0 1
v 1 1 1 1.0
v 0 1 1
v 0.5 1.5 1
f -5//1 -4//1 -3//1
f 5/1 6/1 7/1 9 8
s off
l 1 2
f 1 2
"""
    v, f = parse_obj(_obj(tmp_path, text))
    assert v.shape == (9, 3) and v.dtype == np.float64 and f.dtype == np.int64
    assert f.tolist() == [[0, 1, 2], [2, 3, 0],  # quad (0,1,2),(2,3,0)
                          [4, 5, 6],  # negative = relative to the vertices read so far
                          [4, 5, 6], [4, 6, 8], [4, 8, 7]]  # pentagon as a fan


def test_obj_parser_errors(tmp_path):
    with pytest.raises(MeshError, match="out of range"):
        parse_obj(_obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"))
    with pytest.raises(MeshError, match="out of range"):
        parse_obj(_obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"))
    with pytest.raises(MeshError, match="out of range"):
        parse_obj(_obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n"))
    with pytest.raises(DatasetError, match="line 2"):
        parse_obj(_obj(tmp_path, "v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n"))
    with pytest.raises(DatasetError, match="line 4"):
        parse_obj(_obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"))
    with pytest.raises(MeshError, match="empty"):
        parse_obj(_obj(tmp_path, "v 0 0 0\n"))
    with pytest.raises(MeshError, match="NaN"):
        parse_obj(_obj(tmp_path, "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"))
    with pytest.raises(DatasetError, match="not found"):
        parse_obj(str(tmp_path / "nope.obj"))


# ============================================================================ generator
def test_generator_layout_and_meta_types(obman_tree):
    split = obman_tree.obman_root / "train"
    for sub, ext in [("rgb", "jpg"), ("rgb_hand", "jpg"), ("rgb_obj", "jpg"),
                     ("segm", "png"), ("depth", "png"), ("meta", "pkl")]:
        names = sorted(os.listdir(split / sub))
        assert names == [f"{s}.{ext}" for s in obman_tree.ids], sub
    assert (obman_tree.mano_root / "MANO_RIGHT.pkl").is_file()
    sid = obman_tree.ids[0]
    im = Image.open(split / "rgb" / f"{sid}.jpg")
    assert im.format == "JPEG" and im.size == (256, 256)
    segm = np.array(Image.open(split / "segm" / f"{sid}.png"))
    assert segm.shape == (256, 256, 3) and segm.dtype == np.uint8
    full, hand, obj = segm[..., 2], segm[..., 1], segm[..., 0]  # cv2 order reversed by PIL
    assert set(np.unique(full)) <= {0, 22, 24, 100} and 100 in full and 24 in full
    assert set(np.unique(hand)) <= {0, 22, 24} and set(np.unique(obj)) <= {0, 100}
    depth = np.array(Image.open(split / "depth" / f"{sid}.png"))
    assert depth.shape == (256, 256, 3) and (depth.reshape(-1, 3).max(axis=0) == 255).all()

    pickle_bytes = meta_path(obman_tree, sid).read_bytes()
    assert pickle_bytes[:2] == b"\x80\x03"  # protocol 3
    globals_ = {a for op, a, _ in pickletools.genops(pickle_bytes) if op.name == "GLOBAL"}
    assert "numpy.core.multiarray _reconstruct" in globals_  # like numpy-1 written files
    m = read_meta_unsafe(meta_path(obman_tree, sid))
    types = {"side": str, "obj_path": str, "class_id": str, "sample_id": str, "bg_path": str,
             "body_tex": str, "obj_scale": float, "z": float, "grasp_quality": float,
             "grasp_epsilon": float, "grasp_volume": float, "obj_visibility_ratio": float,
             "hand_pose": list, "hand_global_rot": list, "hand_trans": list,
             "depth_min": float, "depth_max": float}
    for k, t in types.items():
        assert isinstance(m[k], t), k
    assert len(m["hand_pose"]) == 48 and len(m["hand_global_rot"]) == 3
    assert len(m["hand_trans"]) == 3
    arrays = {"coords_3d": ((21, 3), np.float32), "coords_2d": ((21, 2), np.float32),
              "verts_3d": ((778, 3), np.float32), "affine_transform": ((4, 4), np.float32),
              "pca_pose": ((45,), np.float64), "trans": ((3,), np.float32),
              "pose": ((156,), np.float32), "shape": ((10,), np.float32),
              "mano_pose": ((45,), np.float32), "sh_coeffs": ((9,), np.float64)}
    for k, (shape, dtype) in arrays.items():
        assert m[k].shape == shape and m[k].dtype == dtype, k
    assert np.array_equal(m["mano_pose"], m["pca_pose"].astype(np.float32))
    assert m["side"] == "right" and 0.5 <= m["z"] <= 0.8
    assert m["depth_min"] > m["depth_max"]  # ObMan's swapped keys
    assert m["obj_depth_min"] > m["obj_depth_max"]
    assert m["obj_path"].startswith("/sequoia/data2/dataset/shapenet/ShapeNetCore.v2/")
    # Blender frame: the hand is in front of the camera at negative z; coords_2d = K extr X
    assert (m["verts_3d"][:, 2] < 0).all()
    X = blender_to_cv(m["coords_3d"])
    uv = X @ OBMAN_INTRINSICS.T
    np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], m["coords_2d"], atol=1e-3)
    # middle MCP at the image centre, z metres away (ObMan centres the hand like this)
    np.testing.assert_allclose(X[9], [0, 0, m["z"]], atol=1e-6)


def test_generator_models(obman_tree):
    assert set(MODEL_NAMES) <= set(obman_tree.models)
    synsets = {"02946921", "03797390", "02880940", "02876657", "04074963", "03593526",
               "03624134", "02942699"}
    assert {m.class_id for m in obman_tree.models.values()} == synsets
    assert obman_tree.models["bottle"].n_vertices > 32767
    assert obman_tree.models["bowl"].expected_rejected
    assert sum(m.has_cache for m in obman_tree.models.values()) >= 1
    for name, m in obman_tree.models.items():
        obj = obman_tree.model_dir(name) / "model_normalized.obj"
        text = obj.read_text()
        assert text.count("mtllib") == 1 and "\nvt " in text and "\nvn " in text
        assert "/" in text.split("\nf ", 1)[1].split()[0]  # f a/b/c tokens
        v, f = parse_obj(str(obj))
        diag = np.linalg.norm(v.max(0) - v.min(0))
        assert diag == pytest.approx(1.0, abs=1e-5)  # unit-diagonal bbox at the origin
        np.testing.assert_allclose(0.5 * (v.max(0) + v.min(0)), 0, atol=1e-5)
        # as stored, closed only when there are no twins or flipped faces to repair
        assert mesh_topology(v, f).is_closed == (m.closed and not m.twin_faces
                                                 and not m.flipped_faces), name
        assert mesh_topology(*reference_mesh(name)).is_closed == m.reference_closed, name
    quads = [ln for ln in (obman_tree.model_dir("remote") / "model_normalized.obj")
             .read_text().splitlines() if ln.startswith("f ") and len(ln.split()) == 5]
    assert quads


def test_generator_double_sided_ground_truth(obman_tree):
    cfg = DoubleSidedConfig(views=20, resolution=100)
    for name, m in obman_tree.models.items():
        v, f = parse_obj(str(obman_tree.model_dir(name) / "model_normalized.obj"))
        assert double_sided_test(v, f, cfg).rejected == m.expected_rejected, name


def test_generator_contact(obman_tree, obman_reader):
    for sid in obman_tree.ids:
        s = obman_reader.load(sid, with_image=False)
        truth = obman_tree.samples[sid]
        assert 0.0 <= truth.contact_gap <= 3e-3
        d_hand = signed_distance(s.object_vertices, s.object_faces, s.hand_vertices).min()
        d_obj = signed_distance(s.hand_vertices, s.hand_faces, s.object_vertices).min()
        gap = min(d_hand, d_obj)
        assert -2e-4 < gap < 3.2e-3, (sid, truth.model, gap)
        np.testing.assert_allclose(np.cbrt(np.linalg.det(s.object_transform[:3, :3])),
                                   truth.obj_scale, rtol=1e-5)


def test_generator_deterministic(obman_tree, tmp_path):
    a = write_synthetic_obman(tmp_path / "a", n_samples=4, seed=0,
                              mano_root=obman_tree.mano_root)
    b = write_synthetic_obman(tmp_path / "b", n_samples=4, seed=0,
                              mano_root=obman_tree.mano_root)
    c = write_synthetic_obman(tmp_path / "c", n_samples=4, seed=1,
                              mano_root=obman_tree.mano_root)
    assert a.ids == b.ids == c.ids == obman_tree.ids[:4]
    for sid in a.ids:
        for sub, ext in [("meta", "pkl"), ("rgb", "jpg"), ("segm", "png"), ("depth", "png")]:
            pa = a.obman_root / "train" / sub / f"{sid}.{ext}"
            pb = b.obman_root / "train" / sub / f"{sid}.{ext}"
            assert pa.read_bytes() == pb.read_bytes(), (sid, sub)
        # the shared tree used the same seed and models: same meta bytes
        assert meta_path(a, sid).read_bytes() == meta_path(obman_tree, sid).read_bytes()
        assert meta_path(a, sid).read_bytes() != meta_path(c, sid).read_bytes()


def test_generator_options(obman_tree, tmp_path):
    t = write_synthetic_obman(tmp_path, n_samples=3, split="val", seed=3, id_gap_every=0,
                              mano_root=obman_tree.mano_root, with_images=False,
                              models=("remote",))
    assert t.ids == ["00000000", "00000001", "00000002"]
    assert not (t.obman_root / "val" / "rgb").exists()
    reader = ObManReader(t.config())
    assert reader.split == "val" and reader.sample_ids() == t.ids
    s = reader.load(t.ids[0], with_image=False)
    assert s.object_model_id == obman_tree.models["remote"].model_key
    with pytest.raises(ValueError):
        write_synthetic_obman(tmp_path, n_samples=1, models=("teapot",),
                              mano_root=obman_tree.mano_root)
