"""``export(format="gsdf")``: the folder gSDF's own loaders open, read back by an independent
reimplementation of their loading logic and checked against the build read with raw h5py.

The loader below follows zerchen/gSDF@05101b5: ``datasets/obman/obman.py`` and
``datasets/dexycb/dexycb.py`` (``__init__`` paths, ``load_data``: split file -> annotation ->
image ``file_name`` -> sample key and paths), ``datasets/sdf_dataset.py``
(``unpack_sdf_lmdb``: ``meta['keys'].index(key)``, ``pos_num``/``neg_num``/``dim``;
``unpack_sdf``: the npz row assembly; the train-mode move ``xyz / sdf_scale - sdf_offset -
hand_joints_3d[0]``), ``datasets/base_dataset.py`` (``load_img_lmdb``) and the box and key
construction of ``preprocess/cocoify_obman.py`` / ``cocoify_dexycb.py`` (re-derived here from
the build, not taken from sdfprep). It uses json, lmdb, numpy, PIL and h5py only.
"""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")
lmdb = pytest.importorskip("lmdb", reason="the gsdf export writes LMDBs (pip install lmdb)")

from sdfprep.datasets.dexycb import DexYCBReader  # noqa: E402
from sdfprep.datasets.obman import ObManReader  # noqa: E402
from sdfprep.errors import ConfigError, DatasetError  # noqa: E402
from sdfprep.export import export  # noqa: E402
from sdfprep.geometry.double_sided import DoubleSidedConfig  # noqa: E402
from sdfprep.pipeline.config import BuildConfig  # noqa: E402
from sdfprep.pipeline.run import run_build  # noqa: E402

from .dexycb_fixtures import small_reader  # noqa: E402

#: The DexYCB toolkit's ``_SUBJECTS`` (gSDF ``datasets/dexycb/toolkit/dex_ycb.py``).
GSDF_SUBJECTS = (
    "20200709-subject-01", "20200813-subject-02", "20200820-subject-03",
    "20200903-subject-04", "20200908-subject-05", "20200918-subject-06",
    "20200928-subject-07", "20201002-subject-08", "20201015-subject-09",
    "20201022-subject-10",
)
CHEAP = BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(views=20, resolution=80),
                    contact_threshold=0.005)


# ----------------------------------------------------------------------------- builds
@pytest.fixture(scope="module")
def obman_gsdf(obman_tree, tmp_path_factory):
    class FirstFour(ObManReader):
        def sample_ids(self):
            return super().sample_ids()[:4]

    tmp = tmp_path_factory.mktemp("gsdf_obman")
    run_build(FirstFour(obman_tree.config()), CHEAP, tmp / "build")
    result = export(tmp / "build", tmp / "obman", format="gsdf")
    assert result["samples"] >= 2
    return tmp / "build", tmp / "obman", result


@pytest.fixture(scope="module")
def dexycb_gsdf(dexycb_small, tmp_path_factory):
    tree = dexycb_small

    class Grasped(DexYCBReader):
        """Right hands in contact, from two cameras (keys differ in serial and frame)."""

        def sample_ids(self):
            out, serials = [], set()
            for sid in super().sample_ids():
                r = self.ref(sid)
                if r.mano_side == "right" and tree.kind(r.subject, r.sequence, r.serial,
                                                        r.frame) == "contact":
                    if len(out) < 2 or r.serial not in serials:
                        out.append(sid)
                        serials.add(r.serial)
                if len(out) == 3:
                    break
            return out

    tmp = tmp_path_factory.mktemp("gsdf_dexycb")
    run_build(Grasped(small_reader(tree).config), CHEAP, tmp / "build")
    result = export(tmp / "build", tmp / "dexycb", format="gsdf", mano_root=tree.mano_root)
    assert result["samples"] == 3
    return tmp / "build", tmp / "dexycb", result, tree


# ----------------------------------------------------------------------------- raw build
def raw_samples(build) -> dict:
    """Per kept sample id: its shard's raw arrays (h5py only): blocks (4 x (n, 5) float64
    metres, wrist frame), labels (4 x (n, 3)), per-sample fields, meta_json, image bytes."""
    m = json.loads((build / "manifest.json").read_text())
    files = {s["index"]: s["file"] for s in m["shards"]}
    out = {}
    c = m["samples"]
    for sid, st, k, row in zip(c["id"], c["status"], c["shard"], c["row"], strict=True):
        if st != "kept":
            continue
        with h5py.File(build / files[k], "r") as f:
            q = float(f.attrs["point_quantum"])
            br = f["block_rows"][row]
            jo, io_ = f["meta_json_offsets"], f["images_offsets"]
            out[sid] = {
                "blocks": [f["points"][s:e].astype(np.float64) * q for s, e in br],
                "labels": [f["point_labels"][s:e] for s, e in br],
                "fields": {n: f["samples"][n][row] for n in f["samples"]},
                "meta": json.loads(bytes(f["meta_json"][jo[row]:jo[row + 1]]).decode()),
                "image": bytes(f["images"][io_[row]:io_[row + 1]]),
            }
    return out


# ----------------------------------------------------------------------------- gSDF's loader
def gsdf_load(root, dataset: str, data_split: str) -> list[dict]:
    """``<dataset>(data_split).load_data()``: the split file's ids -> annotations -> images
    -> sample key and the paths the loader would open (train stage)."""
    if dataset == "obman":
        stage = data_split.split("_")[0]
        img_src, seg = root / "data" / stage / "rgb", root / "data" / stage
        sdf_hand, sdf_obj = seg / "sdf_hand", seg / "sdf_obj"
        lmdbs = {n: root / "data" / stage / f"{n}.lmdb" for n in ("rgb", "sdf_hand", "sdf_obj")}
    else:
        stage = "_".join(data_split.split("_")[:-1])
        setup = stage.split("_")[-1]
        img_src = None
        sdf_hand = root / "data" / "sdf_data" / "sdf_hand"
        sdf_obj = root / "data" / "sdf_data" / "sdf_obj"
        lmdbs = {n: root / "data" / f"{n}_{setup}.lmdb" for n in ("rgb", "sdf_hand", "sdf_obj")}
    split = [int(i) for i in json.loads((root / "splits" / f"{data_split}.json").read_text())]
    coco = json.loads((root / f"{dataset}_{stage}.json").read_text())
    anns = {a["id"]: a for a in coco["annotations"]}
    imgs = {im["id"]: im for im in coco["images"]}
    f32 = ("hand_joints_3d", "hand_poses", "obj_transform", "obj_corners_3d",
           "obj_rest_corners_3d", "obj_center_3d", "sdf_scale", "sdf_offset")
    out = []
    for aid in split:
        ann = anns[aid]
        key = imgs[ann["image_id"]]["file_name"]
        s = {"id": key, "aid": aid, "bbox": ann["bbox"], "lmdb": lmdbs,
             "sdf_hand_path": sdf_hand / f"{key}.npz", "sdf_obj_path": sdf_obj / f"{key}.npz",
             **{f: np.array(ann[f], dtype=np.float32) for f in f32}}
        if dataset == "obman":
            s["img_path"] = img_src / f"{key}.jpg"
            s.update(fx=480.0, fy=480.0, cx=128.0, cy=128.0, ycb_id=0)
        else:
            subject = GSDF_SUBJECTS[int(key.split("_")[0]) - 1]
            video = "_".join(key.split("_")[1:3])
            cam = key.split("_")[-2]
            frame = key.split("_")[-1].rjust(6, "0")
            s["img_path"] = root / "data" / subject / video / cam / f"color_{frame}.jpg"
            s.update(fx=ann["fx"], fy=ann["fy"], cx=ann["cx"], cy=ann["cy"],
                     ycb_id=ann["ycb_id"])
            s["hand_shapes"] = np.array(ann["hand_shapes"], dtype=np.float32)
            s["hand_trans"] = np.array(ann["hand_trans"], dtype=np.float32)
        out.append(s)
    return out


def unpack_sdf_lmdb(db, key):
    """``SDFDataset.unpack_sdf_lmdb`` up to the split into pos / neg rows (6 columns)."""
    meta = json.loads((db / "meta_info.json").read_text())
    env = lmdb.open(str(db), readonly=True, lock=False, readahead=False, meminit=False)
    try:
        with env.begin(write=False) as txn:
            buf = txn.get(key.encode("ascii"))
    finally:
        env.close()
    index = meta["keys"].index(key)  # the lookup that failed on 8-digit DexYCB keys
    pos_num, neg_num = meta["pos_num"][index], meta["neg_num"][index]
    npz = np.array(np.frombuffer(buf, dtype=np.float32))
    npz = npz.reshape((-1, meta["dim"]))[:pos_num + neg_num, :]
    return npz[:pos_num], npz[pos_num:]


def unpack_sdf(path, hand: bool):
    """``SDFDataset.unpack_sdf``'s row assembly: [x, y, z, sdf_hand, sdf_obj] and labels."""
    z = np.load(path)
    out = []
    for name in ("pos", "neg"):
        own, other = z[name], z[f"{name}_other"]
        if hand:
            rows, lab = np.concatenate([own, other], 1), z[f"lab_{name}"][:, 0]
        else:
            rows = np.concatenate([own[:, :3], other, own[:, 3:4]], 1)
            lab = z[f"lab_{name}_other"][:, 0]
        out.append((rows, lab))
    return out


def load_img_lmdb(db, key, size=(3, 256, 256)):
    env = lmdb.open(str(db), readonly=True, lock=False, readahead=False, meminit=False)
    try:
        with env.begin(write=False) as txn:
            buf = txn.get(key.encode("ascii"))
    finally:
        env.close()
    C, H, W = size
    return np.frombuffer(buf, dtype=np.uint8).reshape(H, W, C)  # BGR as stored


def warp_patch(img, bbox, size=256):
    """cv2.warpAffine(img, gen_trans_from_patch_cv(bbox centre, w, h, size, size, 1, 0),
    (size, size), INTER_LINEAR) in numpy: the affine solved from gSDF's three point pairs,
    bilinear at integer pixel centres, 0 outside."""
    cx, cy, w, h = bbox[0] + bbox[2] / 2, bbox[1] + bbox[3] / 2, bbox[2], bbox[3]
    src = np.array([[cx, cy], [cx, cy + h / 2], [cx + w / 2, cy]])
    dst = np.array([[size / 2, size / 2], [size / 2, size], [size, size / 2]])
    A = np.linalg.solve(np.hstack([src, np.ones((3, 1))]), dst).T  # dst = A [src; 1]
    inv = np.linalg.inv(np.vstack([A, [0, 0, 1]]))
    jj, ii = np.meshgrid(np.arange(size), np.arange(size))
    p = inv @ np.stack([jj.ravel(), ii.ravel(), np.ones(jj.size)])
    x, y = p[0], p[1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    H, W = img.shape[:2]
    out = np.zeros((x.size, img.shape[2]))
    for dx, dy, wt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                       (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        xi, yi = x0 + dx, y0 + dy
        ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        v = np.zeros((x.size, img.shape[2]))
        v[ok] = img[yi[ok], xi[ok]]
        out += wt[:, None] * v
    return out.reshape(size, size, -1)


def decode_bgr(jpg: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(jpg)) as im:
        return np.asarray(im.convert("RGB"))[:, :, ::-1]


# ----------------------------------------------------------------------------- reference boxes
def obj_vertices(path) -> np.ndarray:
    """The ``v`` lines of an OBJ file (numpy only; what trimesh keeps with process=False)."""
    rows = [ln.split()[1:4] for ln in path.read_text().splitlines() if ln.startswith("v ")]
    return np.array(rows, np.float64)


def model_file(raw, model_root):
    """The object's model file under the dataset folder ``model_root`` (ShapeNetCore.v2 for
    ObMan, the DexYCB folder), from the sample's provenance."""
    model = raw["fields"]["object_model_id"].decode()
    kind, _, name = model.partition("/")
    if kind == "ycb":
        return model_root / "models" / name / "textured_simple.obj"
    synset, _, mid = name.partition("/")
    return model_root / synset / mid / "models" / "model_normalized.obj"


def rest_box(raw, model_root):
    """lo, hi of the object's rest box, its rotation R and translation t, as ``cocoify_*``
    compute them from the mesh: ObMan ``get_obj_corners`` (the posed mesh ``mesh_obj`` =
    ``cam_extr @ affine @ v``, back through ``inv([polar(affine) with rows 1, 2 negated])``),
    DexYCB the YCB model's own box and ``pose_y``'s rotation."""
    import scipy.linalg

    F = raw["fields"]
    T = F["object_transform"].astype(np.float64)  # cam_extr @ affine / pose_y
    v = obj_vertices(model_file(raw, model_root))
    if raw["fields"]["object_model_id"].decode().startswith("ycb/"):
        return v.min(0), v.max(0), T[:3, :3], T[:3, 3]
    affine = np.diag([1.0, -1.0, -1.0, 1.0]) @ T  # ObMan's meta affine_transform (Blender)
    A = affine.copy()
    A[:3, :3] = scipy.linalg.polar(A[:3, :3])[0]
    A[1, :] *= -1
    A[2, :] *= -1
    mesh_obj = v @ T[:3, :3].T + T[:3, 3]
    homo = np.linalg.inv(A) @ np.c_[mesh_obj, np.ones(len(v))].T
    rest = (homo[:3] / homo[3]).T
    return rest.min(0), rest.max(0), A[:3, :3], A[:3, 3]


def expected_object(raw, dataset, model_root):
    lo, hi, R, t = rest_box(raw, model_root)
    if dataset == "obman":  # get_obj_corners: corner 0 = origin, then z, x, y with y fastest
        rest = np.array([[x, y, z] for z in (lo[2], hi[2]) for x in (lo[0], hi[0])
                         for y in (lo[1], hi[1])])
        origin = t
    else:  # trimesh.bounds.corners of the model box, centred on the box centre
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        rest = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
        c = (lo + hi) / 2
        rest, origin = rest - c, R @ c + t
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, origin
    return {"obj_transform": T, "obj_center_3d": origin, "obj_rest_corners_3d": rest,
            "obj_corners_3d": (R @ rest.T).T + origin}


def expected_dexycb_bbox(raw, corners, crop=True):
    """cocoify_dexycb's box (joint_2d and object corners projected with the original camera,
    -10 / +20 px, process_bbox), mapped into the pixels of the embedded crop (``crop``)."""
    meta = raw["meta"]
    K = np.array(meta["intrinsics_full"])
    c2 = np.stack([K[0, 0] * corners[:, 0] / corners[:, 2] + K[0, 2],
                   K[1, 1] * corners[:, 1] / corners[:, 2] + K[1, 2]], 1)
    pts = np.concatenate([np.array(meta["joint_2d"]), c2])
    tl, br = pts.min(0), pts.max(0)
    bbox = np.concatenate([tl - 10, br - tl + 20])
    w, h = bbox[2], bbox[3]
    cx, cy = bbox[0] + w / 2, bbox[1] + h / 2
    if w > h:
        h = w
    elif w < h:
        w = h
    bbox = np.array([cx - w * 1.25 / 2, cy - h * 1.25 / 2, w * 1.25, h * 1.25])
    if not crop:
        return bbox
    a = meta["crop_size"] / meta["crop_out_size"]
    return np.concatenate([(bbox[:2] - np.array(meta["crop_origin"])) / a, bbox[2:] / a])


# ----------------------------------------------------------------------------- tests
def _check_sdf(s, raw, key):
    """Both SDF stores, through the loader's arithmetic, against the raw blocks."""
    scale, offset, root = s["sdf_scale"], s["sdf_offset"], s["hand_joints_3d"][0]
    for mesh, b0, hand in (("sdf_hand", 0, True), ("sdf_obj", 2, False)):
        lpos, lneg = unpack_sdf_lmdb(s["lmdb"][mesh], key)
        files = unpack_sdf(s[f"{mesh}_path"], hand)
        for j, rows, (frows, flab) in ((0, lpos, files[0]), (1, lneg, files[1])):
            block, labels = raw["blocks"][b0 + j], raw["labels"][b0 + j]
            assert len(rows) == len(block) == len(frows)
            np.testing.assert_array_equal(rows[:, :5], frows)  # LMDB == npz assembly
            np.testing.assert_array_equal(rows[:, 5], flab)
            np.testing.assert_array_equal(rows[:, 5], labels[:, 0])
            xyz = rows[:, :3] / scale - offset - root  # train mode: camera frame -> wrist
            np.testing.assert_allclose(xyz, block[:, :3], atol=5e-6)
            np.testing.assert_allclose(rows[:, 3:5] / scale, block[:, 3:5], atol=2e-6)


def test_obman_loads_as_gsdf_loads_it(obman_gsdf, obman_tree):
    build, root, result = obman_gsdf
    shapenet_root = obman_tree.shapenet_root
    raw = raw_samples(build)
    assert result["gsdf_split"] == f"sdfprep{len(raw)}" and result["stage"] == "train"
    samples = gsdf_load(root, "obman", f"train_{result['gsdf_split']}")
    assert sorted(s["id"] for s in samples) == sorted(raw)
    for s in samples:
        key, r = s["id"], raw[s["id"]]
        F = r["fields"]
        assert s["aid"] == int(key)
        np.testing.assert_allclose(s["hand_joints_3d"], F["joints_cam"], atol=1e-7)
        np.testing.assert_allclose(s["hand_poses"], F["mano_pose"], atol=1e-6)
        np.testing.assert_allclose(s["sdf_scale"], [1 / F["norm_radius"]], rtol=1e-6)
        np.testing.assert_allclose(s["sdf_offset"], -(F["norm_centre"] + F["wrist_cam"]),
                                   atol=1e-6)
        for name, v in expected_object(r, "obman", shapenet_root).items():
            np.testing.assert_allclose(s[name], v, atol=2e-6, err_msg=name)
        assert s["bbox"] == [0, 0, 256, 256]
        np.testing.assert_allclose(F["camera_intrinsics"][[0, 1, 0, 1], [0, 1, 2, 2]],
                                   [s["fx"], s["fy"], s["cx"], s["cy"]])
        _check_sdf(s, r, key)
        assert s["img_path"].read_bytes() == r["image"]
        np.testing.assert_array_equal(load_img_lmdb(s["lmdb"]["rgb"], key),
                                      decode_bgr(r["image"]))
        norm = np.load(root / "data" / "train" / "norm" / f"{key}.npz")
        np.testing.assert_array_equal(norm["scale"], s["sdf_scale"])
        np.testing.assert_array_equal(norm["offset"], s["sdf_offset"])


def test_dexycb_loads_as_gsdf_loads_it(dexycb_gsdf):
    build, root, result, tree = dexycb_gsdf
    raw = raw_samples(build)
    assert result["stage"] == "train_s0" and result["gsdf_split"] == f"s0_sdfprep{len(raw)}"
    samples = gsdf_load(root, "dexycb", f"train_{result['gsdf_split']}")
    assert sorted(s["aid"] for s in samples) == sorted(int(i) for i in raw)
    for s in samples:
        sid = f"{s['aid']:08d}"
        r = raw[sid]
        F, meta = r["fields"], r["meta"]
        # the key as cocoify_dexycb builds it from the image path
        subject = int(meta["subject"].split("-")[-1])
        assert s["id"] == "_".join([str(subject), meta["sequence"], meta["serial"],
                                    str(meta["frame"])])
        assert s["img_path"].is_file() and s["img_path"].read_bytes() == r["image"]
        assert s["img_path"].parts[-4:-1] == (meta["subject"], meta["sequence"],
                                               meta["serial"])
        np.testing.assert_allclose(s["hand_joints_3d"], F["joints_cam"], atol=1e-7)
        np.testing.assert_allclose(s["hand_poses"], F["mano_pose"], atol=1e-6)
        np.testing.assert_allclose(s["hand_shapes"], F["mano_betas"], atol=1e-7)
        labels = np.load(tree.root / meta["subject"] / meta["sequence"] / meta["serial"]
                         / f"labels_{meta['frame']:06d}.npz")
        np.testing.assert_allclose(s["hand_trans"], labels["pose_m"][0, 48:51], atol=2e-6)
        assert s["ycb_id"] == meta["ycb_id"]
        K = F["camera_intrinsics"]
        assert (s["fx"], s["fy"], s["cx"], s["cy"]) == pytest.approx(
            (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        np.testing.assert_allclose(s["sdf_scale"], [1 / F["norm_radius"]], rtol=1e-6)
        np.testing.assert_allclose(s["sdf_offset"], -(F["norm_centre"] + F["wrist_cam"]),
                                   atol=1e-6)
        exp = expected_object(r, "dexycb", tree.root)
        for name, v in exp.items():
            np.testing.assert_allclose(s[name], v, atol=2e-6, err_msg=name)
        np.testing.assert_allclose(s["obj_center_3d"], s["obj_corners_3d"].mean(0), atol=1e-6)
        bbox = np.array(s["bbox"])
        np.testing.assert_allclose(bbox, expected_dexycb_bbox(r, exp["obj_corners_3d"]),
                                   atol=1e-6)
        # everything gSDF crops around projects inside the box, with the annotation's camera
        pts = np.concatenate([s["hand_joints_3d"], s["obj_corners_3d"]])
        uv = np.stack([s["fx"] * pts[:, 0] / pts[:, 2] + s["cx"],
                       s["fy"] * pts[:, 1] / pts[:, 2] + s["cy"]], 1)
        assert np.all(uv >= bbox[:2]) and np.all(uv <= bbox[:2] + bbox[2:])
        assert bbox[2] == pytest.approx(bbox[3])
        _check_sdf(s, r, s["id"])
        patch = load_img_lmdb(s["lmdb"]["rgb"], s["id"]).astype(np.float64)
        ref = warp_patch(decode_bgr(r["image"]).astype(np.float64), bbox)
        assert np.abs(patch - ref).max() <= 1.0 + 1e-6  # uint8 rounding only


def test_dexycb_from_the_original_images_is_what_cocoify_writes(dexycb_gsdf, tmp_path):
    """``dexycb_root``: the original 640 x 480 files copied byte for byte to gSDF's paths, the
    original camera, the box in original pixels (cocoify_dexycb's, re-derived here), the
    image LMDB's patch cut from the original; every other field as in the crop export. The
    crop export's patch shows the same picture (the crop is the original resampled)."""
    build, crop_root, crop_result, tree = dexycb_gsdf
    raw = raw_samples(build)
    to = tmp_path / "dexycb"
    result = export(build, to, format="gsdf", mano_root=tree.mano_root, dexycb_root=tree.root)
    samples = gsdf_load(to, "dexycb", f"train_{result['gsdf_split']}")
    crop = {s["id"]: s for s in gsdf_load(crop_root, "dexycb",
                                          f"train_{crop_result['gsdf_split']}")}
    assert len(samples) == 3 and {s["id"] for s in samples} == set(crop)
    for s in samples:
        r, c = raw[f"{s['aid']:08d}"], crop[s["id"]]
        meta = r["meta"]
        src = (tree.root / meta["subject"] / meta["sequence"] / meta["serial"]
               / f"color_{meta['frame']:06d}.jpg")
        assert s["img_path"].read_bytes() == src.read_bytes()
        original = decode_bgr(src.read_bytes()).astype(np.float64)
        assert original.shape == (480, 640, 3)
        K = np.array(meta["intrinsics_full"])
        assert (s["fx"], s["fy"], s["cx"], s["cy"]) == pytest.approx(
            (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        bbox = np.array(s["bbox"])
        exp = expected_object(r, "dexycb", tree.root)
        np.testing.assert_allclose(bbox, expected_dexycb_bbox(r, exp["obj_corners_3d"],
                                                              crop=False), atol=1e-6)
        pts = np.concatenate([s["hand_joints_3d"], s["obj_corners_3d"]])
        uv = np.stack([s["fx"] * pts[:, 0] / pts[:, 2] + s["cx"],
                       s["fy"] * pts[:, 1] / pts[:, 2] + s["cy"]], 1)
        assert np.all(uv >= bbox[:2]) and np.all(uv <= bbox[:2] + bbox[2:])
        patch = load_img_lmdb(s["lmdb"]["rgb"], s["id"]).astype(np.float64)
        assert np.abs(patch - warp_patch(original, bbox)).max() <= 1.0 + 1e-6
        # the crop export cut the same region from the crop: the same picture, blurred
        c_patch = load_img_lmdb(c["lmdb"]["rgb"], s["id"]).astype(np.float64)
        assert np.abs(patch - c_patch).mean() <= 3.0  # measured ~1.0; 8 rows off: ~11
        for f in ("hand_joints_3d", "hand_poses", "hand_shapes", "hand_trans", "obj_transform",
                  "obj_corners_3d", "sdf_scale", "sdf_offset"):
            np.testing.assert_array_equal(s[f], c[f], err_msg=f)
        _check_sdf(s, r, s["id"])
    coco = json.loads((to / f"dexycb_{result['stage']}.json").read_text())
    assert coco["info"]["images"] == "original"


def test_dexycb_original_images_missing_or_wrong_are_refused(dexycb_gsdf, obman_gsdf,
                                                              tmp_path):
    """A root without the build's images: DatasetError before anything is written; an
    original of the wrong size (the camera would not fit it): DatasetError; an ObMan build
    or a file as the root: ConfigError; the CLI passes the flag to gsdf only."""
    from click.testing import CliRunner
    from PIL import Image
    from sdfprep.cli.main import cli

    build, _, result, tree = dexycb_gsdf
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="not found"):
        export(build, tmp_path / "a", format="gsdf", dexycb_root=empty)
    assert not (tmp_path / "a").exists()
    small = tmp_path / "small"
    for meta in (r["meta"] for r in raw_samples(build).values()):
        d = small / meta["subject"] / meta["sequence"] / meta["serial"]
        d.mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (320, 240)).save(d / f"color_{meta['frame']:06d}.jpg")
    with pytest.raises(DatasetError, match="320 x 240"):
        export(build, tmp_path / "b", format="gsdf", dexycb_root=small)
    with pytest.raises(ConfigError, match="DexYCB builds"):
        export(obman_gsdf[0], tmp_path / "c", format="gsdf", dexycb_root=tree.root)
    with pytest.raises(ConfigError, match="not a directory"):
        export(build, tmp_path / "d", format="gsdf", dexycb_root=tree.root / "nothing")
    runner = CliRunner()
    res = runner.invoke(cli, ["export", str(build), "--format", "gsdf", "--no-images",
                              "--to", str(tmp_path / "e"), "--dexycb-root", str(tree.root)])
    assert res.exit_code == 0, res.output
    coco = json.loads((tmp_path / "e" / f"dexycb_{result['stage']}.json").read_text())
    K = np.array(raw_samples(build)[f"{coco['annotations'][0]['id']:08d}"]["meta"]
                 ["intrinsics_full"])
    assert coco["annotations"][0]["fx"] == pytest.approx(K[0, 0])
    res = runner.invoke(cli, ["export", str(build), "--to", str(tmp_path / "f"),
                              "--split-tag", "87k"])
    assert res.exit_code == 2 and "--format gsdf only" in res.output


def test_patch_is_gsdfs_warp():
    """The image LMDB's patch is gSDF's ``generate_patch_image`` (cv2.warpAffine, bilinear,
    black border) to uint8 rounding, on noise (any half-pixel slip shows) and on boxes
    reaching past the image."""
    from PIL import Image

    from sdfprep.export_gsdf import gsdf_patch

    rgb = np.random.default_rng(0).integers(0, 256, (200, 240, 3), dtype=np.uint8)
    for bbox in ([30.3, 20.7, 140.2, 140.2], [-40.5, -30.2, 300.0, 300.0],
                 [100.25, 50.75, 60.0, 60.0]):
        got = gsdf_patch(Image.fromarray(rgb), bbox).astype(np.float64)
        ref = warp_patch(rgb[:, :, ::-1].astype(np.float64), np.array(bbox))
        assert np.abs(got - ref).max() <= 1.0 + 1e-6, bbox


def test_dexycb_test_stage_has_no_sdf_databases(dexycb_small, dexycb_gsdf, tmp_path):
    """A test stage gets what gSDF's test mode opens (annotation, split, image files), no
    SDF files or LMDBs: DexYCB's LMDB names carry no stage and would replace the train
    split's."""
    build, _, _, tree = dexycb_gsdf
    m = json.loads((build / "manifest.json").read_text())
    m["split"] = "s0_test"
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    (copy / "manifest.json").write_text(json.dumps(m))
    r = export(copy, tmp_path / "dexycb", format="gsdf", eval_meshes=False)
    assert r["stage"] == "test_s0"
    samples = gsdf_load(tmp_path / "dexycb", "dexycb", f"test_{r['gsdf_split']}")
    assert len(samples) == r["samples"] and all(s["img_path"].is_file() for s in samples)
    assert not list((tmp_path / "dexycb" / "data").glob("*.lmdb"))
    assert not (tmp_path / "dexycb" / "data" / "sdf_data" / "sdf_hand").exists()


def test_hostile_dexycb_names_are_refused_before_writing(dexycb_gsdf, tmp_path, monkeypatch):
    from sdfprep.store import ShardReader

    build = dexycb_gsdf[0]
    real = ShardReader.meta_json

    def hostile(self, k, row):
        d = real(self, k, row)
        d["sequence"] = "../../../../tmp/x"
        return d

    monkeypatch.setattr(ShardReader, "meta_json", hostile)
    with pytest.raises(DatasetError, match="YYYYMMDD_HHMMSS"):
        export(build, tmp_path / "out", format="gsdf")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("evil", ["../../evil", "/tmp/sdfprep-hostile-gsdf", "0000000a"])
def test_tampered_sample_id_is_refused_and_nothing_escapes(obman_gsdf, tmp_path, evil):
    build = tmp_path / "nest" / "build"
    shutil.copytree(obman_gsdf[0], build)
    m = json.loads((build / "manifest.json").read_text())
    m["samples"]["id"][m["samples"]["status"].index("kept")] = evil
    (build / "manifest.json").write_text(json.dumps(m))
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(DatasetError, match="8-digit"):
        export(build, tmp_path / "nest" / "obman", format="gsdf")
    assert sorted(tmp_path.rglob("*")) == before  # refused before a byte was written


def test_data_symlink_out_of_the_target_is_refused(dexycb_gsdf, tmp_path):
    """gSDF folders often link ``data/`` to the dataset: the export must not write crops over
    the real DexYCB images through it."""
    real = tmp_path / "dex-ycb"
    real.mkdir()
    to = tmp_path / "gsdf" / "dexycb"
    to.mkdir(parents=True)
    (to / "data").symlink_to(real, target_is_directory=True)
    with pytest.raises(ConfigError, match="data is a symbolic link; refusing to write"):
        export(dexycb_gsdf[0], to, format="gsdf", overwrite=True)
    assert not any(real.iterdir())


def test_other_datasets_and_bad_tags_are_refused(small_build, obman_gsdf, tmp_path):
    with pytest.raises(ConfigError, match="ObMan and DexYCB"):
        export(small_build, tmp_path / "toy", format="gsdf")
    with pytest.raises(ConfigError, match="split_tag"):
        export(obman_gsdf[0], tmp_path / "tag", format="gsdf", split_tag="87_k")
    with pytest.raises(ConfigError, match="not empty"):
        export(obman_gsdf[0], obman_gsdf[1], format="gsdf")


def test_cli_format_gsdf(obman_gsdf, tmp_path):
    from click.testing import CliRunner
    from sdfprep.cli.main import cli

    res = CliRunner().invoke(cli, ["export", str(obman_gsdf[0]), "--format", "gsdf", "--to",
                                   str(tmp_path / "obman"), "--limit", "1"])
    assert res.exit_code == 0, res.output
    assert "gSDF split 'sdfprep1'" in res.output
    assert gsdf_load(tmp_path / "obman", "obman", "train_sdfprep1")[0]["img_path"].is_file()


def test_cli_mano_root_makes_dexycb_hand_trans_exact(dexycb_gsdf, tmp_path):
    """``export --format gsdf --mano-root``: DexYCB's hand_trans is the dataset's own
    ``pose_m[48:51]``; without the flag it is null (three nulls, which gSDF reads as NaN);
    other formats refuse the flag."""
    from click.testing import CliRunner
    from sdfprep.cli.main import cli

    build, _, result, tree = dexycb_gsdf
    raw = raw_samples(build)
    runner = CliRunner()
    base = ["export", str(build), "--format", "gsdf", "--no-images"]
    trans = {}
    for name, extra in (("with", ["--mano-root", str(tree.mano_root)]), ("without", [])):
        res = runner.invoke(cli, [*base, "--to", str(tmp_path / name), *extra])
        assert res.exit_code == 0, res.output
        coco = json.loads((tmp_path / name / f"dexycb_{result['stage']}.json").read_text())
        trans[name] = {a["id"]: a["hand_trans"] for a in coco["annotations"]}
    assert len(trans["with"]) == 3 and trans["with"].keys() == trans["without"].keys()
    for aid, t in trans["with"].items():
        meta = raw[f"{aid:08d}"]["meta"]
        labels = np.load(tree.root / meta["subject"] / meta["sequence"] / meta["serial"]
                         / f"labels_{meta['frame']:06d}.npz")
        np.testing.assert_allclose(t, labels["pose_m"][0, 48:51], atol=2e-6)
    assert all(t == [None, None, None] for t in trans["without"].values())
    res = runner.invoke(cli, ["export", str(build), "--to", str(tmp_path / "a"),
                              "--mano-root", str(tree.mano_root)])
    assert res.exit_code == 2 and "--format gsdf only" in res.output


# ----------------------------------------------------------------------------- evaluation
def gsdf_eval_mesh_paths(root, dataset: str, key: str):
    """The ground-truth meshes ``<dataset>._evaluate`` opens for a test sample (obman.py:
    ``data/<stage>/mesh_hand/<id>.obj``; dexycb.py: ``data/mesh_data/mesh_hand/<id>.obj``),
    ``mesh_obj`` likewise."""
    base = root / "data" / ("test" if dataset == "obman" else "mesh_data")
    return base / "mesh_hand" / f"{key}.obj", base / "mesh_obj" / f"{key}.obj"


def _as_test_split(build, tmp_path, split):
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["split"] = split
    (copy / "manifest.json").write_text(json.dumps(m))
    return copy


@pytest.mark.parametrize("dataset", ["obman", "dexycb"])
def test_test_stage_writes_the_meshes_gsdfs_evaluate_opens(dataset, obman_gsdf, dexycb_gsdf,
                                                           obman_tree, tmp_path):
    """A test stage gets ``mesh_hand`` / ``mesh_obj`` at the paths ``_evaluate`` opens,
    loadable by trimesh (``process=False``, as gSDF loads them), in the camera frame: the
    object is the model posed with the stored transform, and the stored SDF points lie at
    their stored distances from both meshes (the meshes the build sampled)."""
    trimesh = pytest.importorskip("trimesh")
    if dataset == "obman":
        build, mano, roots = obman_gsdf[0], obman_tree.mano_root, {
            "shapenet_root": obman_tree.shapenet_root}
        models, split = obman_tree.shapenet_root, "test"
    else:
        tree = dexycb_gsdf[3]
        build, mano, roots = dexycb_gsdf[0], tree.mano_root, {"dexycb_root": tree.root}
        models, split = tree.root, "s0_test"
    copy = _as_test_split(build, tmp_path, split)
    with pytest.raises(ConfigError, match="--mano-root.*--(shapenet|dexycb)-root"):
        export(copy, tmp_path / "none", format="gsdf", images=False)
    r = export(copy, tmp_path / "gsdf", format="gsdf", images=False, mano_root=mano, **roots)
    raw = raw_samples(build)
    samples = gsdf_load(tmp_path / "gsdf", dataset, f"test_{r['gsdf_split']}")
    assert len(samples) == len(raw) >= 2
    for s in samples:
        rr = raw[f"{s['aid']:08d}"]
        hand_path, obj_path = gsdf_eval_mesh_paths(tmp_path / "gsdf", dataset, s["id"])
        hand = trimesh.load(hand_path, process=False)
        obj = trimesh.load(obj_path, process=False)
        assert hand.vertices.shape == (778, 3) and hand.faces.shape == (1552, 3)
        T = rr["fields"]["object_transform"]
        v = obj_vertices(model_file(rr, models))
        np.testing.assert_allclose(obj.vertices, v @ T[:3, :3].T + T[:3, 3], rtol=0,
                                   atol=1e-7)  # 10 digits in the file, float32 in trimesh
        wrist = rr["fields"]["wrist_cam"]
        for mesh, block, col in ((hand, 0, 3), (hand, 1, 3), (obj, 2, 4), (obj, 3, 4)):
            pts = rr["blocks"][block][:150]
            _, d, _ = trimesh.proximity.closest_point(mesh, pts[:, :3] + wrist)
            np.testing.assert_allclose(d, np.abs(pts[:, col]), rtol=0, atol=2e-5)
