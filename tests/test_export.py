"""sdfprep.export: the AlignSDF layout, read back with an independent reimplementation of the
reference loader's arithmetic (AlignSDF `utils/sdf_utils.py::unpack_sdf_samples`: row assembly and
`filter_dist`; `utils/data.py::SDFSamples.__getitem__`: the move to the wrist frame) against the
Dataset's values."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

from sdfprep.errors import ConfigError, MissingDependencyError  # noqa: E402
from sdfprep.export import export, export_alignsdf  # noqa: E402

KEYS4 = ("pos", "neg", "lab_pos", "lab_neg", "lab_pos_other", "lab_neg_other")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from sdfprep.demo import build_synthetic_obman
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig

    tmp = tmp_path_factory.mktemp("export")
    syn, out, _ = build_synthetic_obman(tmp, 6, BuildConfig(
        shard_size=3, double_sided=DoubleSidedConfig(views=20, resolution=100)))
    to = tmp / "alignsdf" / "obman" / "train"
    result = export_alignsdf(out, to)
    return out, to, result, syn


def _kept(out):
    m = json.loads((out / "manifest.json").read_text())
    return [(i, s, r) for i, st, s, r in zip(m["samples"]["id"], m["samples"]["status"],
                                            m["samples"]["shard"], m["samples"]["row"], strict=True)
            if st == "kept"]


def _reference_loader(to, sid, S, cam_extr):
    """Independent reimplementation of the reference loader's arithmetic, float32 like torch:
    row assembly (step 2), NaN removal and far filter (step 3, returned as masks), conversion
    to the wrist frame and network units (step 6), labels (step 5)."""
    h = np.load(to / "sdf_hand" / f"{sid}.npz")
    o = np.load(to / "sdf_obj" / f"{sid}.npz")
    nrm = np.load(to / "norm" / f"{sid}.npz")
    with open(to / "meta" / f"{sid}.pkl", "rb") as f:
        meta = pickle.load(f)
    scale, offset = nrm["scale"].astype(np.float32), nrm["offset"].astype(np.float32)
    root = (cam_extr.astype(np.float32) @ meta["coords_3d"].astype(np.float32).T).T[0]
    out = {}
    for mesh, z in (("hand", h), ("obj", o)):
        for name in ("pos", "neg"):
            own, other = z[name], z[f"{name}_other"]
            if mesh == "hand":  # [pos | pos_other] = x, y, z, sdf_hand, sdf_obj
                rows = np.concatenate([own, other], axis=1)
                lab = z[f"lab_{name}"][:, 0].astype(np.int64)
                lab[np.abs(rows[:, 3]) > 0.05] = -1  # clamp in normalised units
            else:  # [xyz, pos_other, sdf] = x, y, z, sdf_hand, sdf_obj
                rows = np.concatenate([own[:, :3], other, own[:, 3:]], axis=1)
                lab = np.full(len(rows), -1, np.int64)
            keep = ~np.isnan(rows[:, 3]) & (np.abs(rows[:, 3]) < 2.0) & (np.abs(rows[:, 4]) < 2.0)
            xyz = rows[:, :3] / scale - offset  # camera frame, metres
            xyz = (xyz - root) * np.float32(S)
            sdf = rows[:, 3:] / scale * np.float32(S)
            out[f"{mesh}_{name}"] = (np.concatenate([xyz, sdf], axis=1) / 2, lab, keep)
    return out, meta


def test_layout_keys_dtypes(built):
    out, to, result, _ = built
    kept = _kept(out)
    assert result["samples"] == len(kept)
    f0 = h5py.File(out / "shards" / "shard-00000.h5", "r")
    for sid, shard, row in kept:
        for mesh in ("sdf_hand", "sdf_obj"):
            z = np.load(to / mesh / f"{sid}.npz")
            assert set(z.files) == {"pos", "neg", "pos_other", "neg_other", "lab_pos",
                                    "lab_neg", "lab_pos_other", "lab_neg_other"}
            np_, nn = len(z["pos"]), len(z["neg"])
            assert np_ + nn == 20000
            assert z["pos"].shape == (np_, 4) and z["pos"].dtype == np.float32
            assert z["neg"].shape == (nn, 4) and z["neg"].dtype == np.float32
            assert z["pos_other"].shape == (np_, 1) and z["neg_other"].dtype == np.float32
            for k in ("lab_pos", "lab_pos_other"):
                assert z[k].shape == (np_, 4) and z[k].dtype == np.int32
            assert (z["pos"][:, 3] >= 0).all() and (z["neg"][:, 3] <= 0).all()
            assert np.abs(z["pos"][:, :3]).max() < 2.0  # normalised frame
            own = "lab_pos" if mesh == "sdf_hand" else "lab_pos_other"
            zero = "lab_pos_other" if mesh == "sdf_hand" else "lab_pos"
            assert (z[zero] == 0).all() and (z[own][:, 2] == 0).all()
            assert z[own][:, 0].max() <= 5 and set(np.unique(z[own][:, 3])) <= {0, 1}
        nrm = np.load(to / "norm" / f"{sid}.npz")
        assert nrm["offset"].shape == (3,) and nrm["offset"].dtype == np.float32
        assert nrm["scale"].shape == (1,) and nrm["scale"].dtype == np.float32
        if shard == 0:
            o = f0["images_offsets"]
            assert ((to / "rgb" / f"{sid}.jpg").read_bytes()
                    == f0["images"][o[row]:o[row + 1]].tobytes())
    ids = [k[0] for k in kept]
    split = json.loads(open(result["splits"]["alignsdf"]).read())
    assert split == {"obman": {}, "train": ids}
    assert json.loads(open(result["splits"]["gsdf"]).read()) == ids
    names = json.loads(open(result["splits"]["filenames"]).read())["filenames"]
    assert names[0] == f"data/obman/train/rgb/{ids[0]}.jpg"


def test_meta_matches_the_original_obman_meta(built):
    out, to, _, syn = built
    for sid, _, _ in _kept(out):
        with open(to / "meta" / f"{sid}.pkl", "rb") as f:
            meta = pickle.load(f)
        assert meta["coords_3d"].shape == (21, 3) and meta["obj_corners_3d"].shape == (9, 3)
        assert meta["obj_rest_corners_3d"].shape == (9, 3) and meta["hand_pose"].shape == (45,)
        assert meta["affine_transform"].shape == (4, 4) and "cam_intr" not in meta
        with open(syn.obman_root / "train" / "meta" / f"{sid}.pkl", "rb") as f:
            orig = pickle.load(f)
        # raw Blender frame, as ObMan's own meta (the loader applies cam_extr)
        np.testing.assert_allclose(meta["coords_3d"], orig["coords_3d"], atol=2e-6)
        np.testing.assert_allclose(meta["affine_transform"], orig["affine_transform"], atol=2e-6)


def test_round_trip_against_the_dataset(built):
    torch = pytest.importorskip("torch")
    from sdfprep.train import HandObjectSDFDataset

    out, to, _, _ = built
    ds = HandObjectSDFDataset(out, augment=False, image=False, return_indices=True)
    S = ds.scale_factor
    E = np.diag([1.0, -1.0, -1.0])
    tol = 1e-6 * S / 2 + 1e-6  # 1 um storage precision, float32 arithmetic
    for i in range(len(ds)):
        sid = ds.sample_ids[i]
        ref, _ = _reference_loader(to, sid, S, E)
        x = ds[i]
        for mesh in ("hand", "obj"):
            idx = x[f"{mesh}_index"].numpy()
            got = x[f"{mesh}_points"].numpy()
            labels = x[f"{mesh}_labels"].numpy()
            for half, name in ((slice(0, 500), "pos"), (slice(500, 1000), "neg")):
                pts, lab, keep = ref[f"{mesh}_{name}"]
                sel = idx[half]
                # the Dataset's far filter kept only what the reference keeps
                assert keep[sel].all()
                np.testing.assert_allclose(got[half], pts[sel], atol=tol, rtol=0)
                np.testing.assert_array_equal(labels[half], lab[sel])
        assert torch.is_tensor(x["hand_points"])


def test_formats_and_errors(built, tmp_path):
    out, _, _, _ = built
    with pytest.raises(ConfigError):
        export(out, tmp_path / "x", format="deepsdf")
    try:
        import lmdb  # noqa: F401
    except ImportError:
        with pytest.raises(MissingDependencyError):
            export(out, tmp_path / "x", format="gsdf-lmdb")
    else:
        r = export(out, tmp_path / "lmdb", format="gsdf-lmdb", limit=2)
        assert r["samples"] == 2
    r = export(out, tmp_path / "small", images=False, limit=1)
    assert r["samples"] == 1 and not (tmp_path / "small" / "rgb").exists()


def test_gsdf_lmdb_matches_the_npz_export(built, tmp_path):
    """The LMDB packing (AlignSDF `tools/create_lmdb.py`) holds the npz files' rows: pos then
    neg, padded."""
    lmdb = pytest.importorskip("lmdb", reason="gsdf-lmdb export needs the lmdb package")
    out, to, _, _ = built
    r = export(out, tmp_path / "lmdb", format="gsdf-lmdb", limit=2)
    info = json.loads((tmp_path / "lmdb" / "sdf_hand.lmdb" / "meta_info.json").read_text())
    assert info["dim"] == 6 and len(info["keys"]) == r["samples"] == 2
    sid = info["keys"][0]
    env = lmdb.open(str(tmp_path / "lmdb" / "sdf_hand.lmdb"), readonly=True, lock=False)
    with env.begin() as txn:
        v = np.frombuffer(txn.get(sid.encode()), np.float32).reshape(20000, 6)
    env.close()
    z = np.load(to / "sdf_hand" / f"{sid}.npz")
    npos, nneg = info["pos_num"][0], info["neg_num"][0]
    assert (npos, nneg) == (len(z["pos"]), len(z["neg"]))
    # hand rows: [x, y, z, sdf_hand (own), sdf_obj (other), coarse label]
    np.testing.assert_allclose(v[:npos, :4], z["pos"], atol=1e-6)
    np.testing.assert_allclose(v[:npos, 4], z["pos_other"][:, 0], atol=1e-6)
    np.testing.assert_array_equal(v[:npos, 5], z["lab_pos"][:, 0])
    np.testing.assert_allclose(v[npos:npos + nneg, :4], z["neg"], atol=1e-6)
    assert not v[npos + nneg:].any()
    norm = np.load(to / "norm" / f"{sid}.npz")
    env = lmdb.open(str(tmp_path / "lmdb" / "norm.lmdb"), readonly=True, lock=False)
    with env.begin() as txn:
        nv = np.frombuffer(txn.get(sid.encode()), np.float32)
    env.close()
    np.testing.assert_allclose(nv, np.concatenate([norm["offset"], norm["scale"]]), rtol=1e-6)
