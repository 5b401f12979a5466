"""MANO module: loading without chumpy, forward pass vs smplx, closing, labels, Procrustes.

Everything runs on the synthetic stand-in of :mod:`sdfprep.synthetic.mano`, written to a
temporary folder (real MANO data is licensed and never used here).
"""

from __future__ import annotations

import pickle
import pickletools
import shutil
import sys

import numpy as np
import pytest
import trimesh

from sdfprep.errors import MeshError, ModelFileError
from sdfprep.mano import (
    JOINT21_NAMES,
    close_wrist,
    convert_mano,
    find_boundary_loops,
    hand_part_labels,
    load_mano,
    mano_forward,
    mirror_pose,
    pca_to_axisang,
    recover_global_rotation,
    rodrigues,
)
from sdfprep.synthetic.mano import (
    make_synthetic_mano,
    synthetic_hand_mesh,
    synthetic_pickle_bytes,
    synthetic_shapedirs_stored,
)

from .mano_fixtures import MIRROR, REAL_PICKLE_GLOBALS, random_pose

SIDES = ("right", "left")


# ----------------------------------------------------------------------------- file format
@pytest.mark.parametrize("side", SIDES)
def test_synthetic_pickle_references_exactly_the_real_globals(mano_dir, side):
    data = (mano_dir / f"MANO_{side.upper()}.pkl").read_bytes()
    globals_, opcodes = set(), set()
    for op, arg, _ in pickletools.genops(data):
        opcodes.add(op.name)
        if op.name in ("GLOBAL", "STACK_GLOBAL", "INST"):
            globals_.add(arg)
    assert globals_ == REAL_PICKLE_GLOBALS
    assert data[:2] == b"\x80\x02"  # protocol 2
    assert not opcodes & {"BINUNICODE", "SHORT_BINUNICODE", "UNICODE"}  # py2 strings only
    with pytest.raises(UnicodeDecodeError):  # like the real file: needs latin1
        _ascii_load_without_chumpy(data)


def _ascii_load_without_chumpy(data):
    class U(pickle.Unpickler):
        def find_class(self, module, name):
            if module.startswith("chumpy"):
                return type(name, (), {"__setstate__": lambda s, st: None})
            if module == "scipy.sparse.csc":
                return type(name, (), {"__setstate__": lambda s, st: None})
            return super().find_class(module, name)

    import io

    return U(io.BytesIO(data)).load()


def test_synthetic_is_deterministic():
    """The same bytes in another interpreter (another hash seed), not only twice in this one."""
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib\n"
            "from sdfprep.synthetic.mano import synthetic_pickle_bytes\n"
            "print(hashlib.sha256(synthetic_pickle_bytes('right')).hexdigest(),"
            " hashlib.sha256(synthetic_pickle_bytes('left', False)).hexdigest())\n")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.split()
    here = [hashlib.sha256(synthetic_pickle_bytes("right")).hexdigest(),
            hashlib.sha256(synthetic_pickle_bytes("left", False)).hexdigest()]
    assert out == here
    assert here[0] != here[1]


def test_synthetic_structure_matches_real_mano():
    d = make_synthetic_mano("right")
    assert d["v_template"].shape == (778, 3) and d["v_template"].dtype == np.float64
    assert d["f"].shape == (1538, 3) and d["f"].dtype == np.uint32
    assert d["kintree_table"].dtype == np.int64
    assert d["kintree_table"][0].tolist() == [4294967295, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11,
                                              0, 13, 14]
    assert d["J_regressor"].format == "csc" and d["J_regressor"].shape == (16, 778)
    np.testing.assert_allclose(np.asarray(d["J_regressor"].sum(axis=1)).ravel(), 1.0)
    np.testing.assert_allclose(d["weights"].sum(axis=1), 1.0)
    np.testing.assert_allclose(d["J"], d["J_regressor"] @ d["v_template"])
    assert d["posedirs"].shape == (778, 3, 135) and 0 < np.abs(d["posedirs"]).max() < 0.01
    # PCA rows orthogonal, non-unit and decreasing norms; non-zero mean
    c = d["hands_components"]
    gram = c @ c.T
    norms = np.sqrt(np.diag(gram))
    np.testing.assert_allclose(gram - np.diag(np.diag(gram)), 0.0, atol=1e-12)
    assert np.all(np.diff(norms) < 0) and not np.allclose(norms, 1.0)
    assert np.abs(d["hands_mean"]).max() > 0.1
    # topology: a disc (chi = 1) with one 16-vertex wrist loop; a sphere once closed
    f = d["f"].astype(np.int64)
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1),
                      axis=0)
    assert 778 - len(edges) + 1538 == 1
    assert np.unique(f).size == 778
    loops = find_boundary_loops(f)
    assert [len(loop) for loop in loops] == [16]
    # a real hand's size, in metres
    v = d["v_template"]
    assert 0.15 < np.ptp(v[:, 0]) < 0.22


@pytest.mark.parametrize("side", SIDES)
def test_left_right_relation_like_the_real_pair(side):
    right, left = make_synthetic_mano("right"), make_synthetic_mano("left")
    np.testing.assert_array_equal(left["v_template"], right["v_template"] * MIRROR)
    np.testing.assert_array_equal(left["f"], right["f"][:, ::-1])
    np.testing.assert_array_equal(left["weights"], right["weights"])
    np.testing.assert_array_equal(left["J_regressor"].toarray(), right["J_regressor"].toarray())
    np.testing.assert_array_equal(left["shapedirs"], right["shapedirs"])  # the real left bug
    np.testing.assert_allclose(left["hands_mean"], mirror_pose(right["hands_mean"]))
    np.testing.assert_allclose(left["hands_components"], mirror_pose(right["hands_components"]))
    assert not np.allclose(left["posedirs"], right["posedirs"])


# ----------------------------------------------------------------------------- loading
def test_loading_needs_no_chumpy(mano_dir):
    assert int(np.__version__.split(".")[0]) >= 2
    sys.modules.pop("chumpy", None)
    model = load_mano(mano_dir / "MANO_RIGHT.pkl", "right")
    assert "chumpy" not in sys.modules
    assert not any(k.startswith("chumpy") for k in sys.modules)
    assert model.side == "right" and model.faces.dtype == np.int64
    assert model.parents[0] == -1 and model.J_regressor.shape == (16, 778)


def test_shapedirs_selects_first_10_of_20_stored_components(right_model):
    x = synthetic_shapedirs_stored("right")
    assert x.shape == (778, 3, 20) and np.abs(x[:, :, 10:]).max() > 1e-3
    assert right_model.shapedirs.shape == (778, 3, 10)
    np.testing.assert_array_equal(right_model.shapedirs, x[:, :, :10])
    # taking Ch.x directly would be wrong: 20 components, and reshaping x.ravel() differs
    assert not np.array_equal(x.ravel()[: 778 * 30].reshape(778, 3, 10), right_model.shapedirs)


@pytest.mark.parametrize("side", SIDES)
def test_all_formats_load_identically(tmp_path, mano_dir, clean_mano_dir, models, side):
    ref = models[side]
    name = f"MANO_{side.upper()}"
    clean = load_mano(clean_mano_dir / f"{name}.pkl", side)
    npz = convert_mano(mano_dir / f"{name}.pkl", tmp_path / f"{name}.npz")
    from_npz = load_mano(npz, side)
    (tmp_path / "only_npz").mkdir()
    shutil.copy(npz, tmp_path / "only_npz" / f"{name}.npz")
    from_folder = load_mano(tmp_path / "only_npz", side)
    for m in (clean, from_npz, from_folder):
        for field in ("v_template", "faces", "J_regressor", "weights", "parents", "posedirs",
                      "shapedirs", "hands_components", "hands_mean"):
            np.testing.assert_array_equal(getattr(m, field), getattr(ref, field), err_msg=field)
        assert m.side == side


def test_model_arrays_are_read_only(right_model):
    with pytest.raises(ValueError):
        right_model.v_template[0, 0] = 1.0


def _assert_names(exc_info, path):
    assert str(path) in str(exc_info.value)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(ModelFileError) as e:
        load_mano(tmp_path / "nope.pkl")
    _assert_names(e, tmp_path / "nope.pkl")
    with pytest.raises(ModelFileError) as e:
        load_mano(tmp_path, "left")
    assert "MANO_LEFT" in str(e.value) and str(tmp_path) in str(e.value)


@pytest.mark.parametrize("cut", [0.5, 0.98])
def test_truncated_pickle(tmp_path, mano_dir, cut):
    data = (mano_dir / "MANO_RIGHT.pkl").read_bytes()
    bad = tmp_path / "MANO_RIGHT.pkl"
    bad.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(ModelFileError) as e:
        load_mano(bad)
    _assert_names(e, bad)


def test_garbage_and_wrong_content(tmp_path):
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(b"this is not a pickle at all")
    with pytest.raises(ModelFileError) as e:
        load_mano(junk)
    _assert_names(e, junk)
    lst = tmp_path / "list.pkl"
    lst.write_bytes(pickle.dumps([1, 2, 3], protocol=2))
    with pytest.raises(ModelFileError, match="dict") as e:
        load_mano(lst)
    _assert_names(e, lst)
    bad_npz = tmp_path / "x.npz"
    np.savez(bad_npz, a=np.zeros(3))
    with pytest.raises(ModelFileError, match="format") as e:
        load_mano(bad_npz)


def test_code_in_pickle_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    evil = tmp_path / "MANO_RIGHT.pkl"
    evil.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(ModelFileError, match="not allowed") as e:
        load_mano(evil)
    _assert_names(e, evil)


def test_missing_key_and_wrong_shape(tmp_path):
    d = make_synthetic_mano("right")
    del d["weights"]
    p = tmp_path / "MANO_RIGHT.pkl"
    p.write_bytes(pickle.dumps(d, protocol=2))
    with pytest.raises(ModelFileError, match="weights") as e:
        load_mano(p)
    _assert_names(e, p)
    d = make_synthetic_mano("right")
    d["posedirs"] = d["posedirs"][:, :, :100]
    p.write_bytes(pickle.dumps(d, protocol=2))
    with pytest.raises(ModelFileError, match="posedirs") as e:
        load_mano(p)
    _assert_names(e, p)


def test_wrong_side_is_detected(tmp_path, mano_dir):
    renamed = tmp_path / "hand.pkl"  # no side in the name: the geometry decides
    shutil.copy(mano_dir / "MANO_LEFT.pkl", renamed)
    assert load_mano(renamed, "left").side == "left"
    with pytest.raises(ModelFileError, match="left hand") as e:
        load_mano(renamed, "right")
    _assert_names(e, renamed)
    lying = tmp_path / "MANO_RIGHT.pkl"  # a left model under the right model's name
    shutil.copy(mano_dir / "MANO_LEFT.pkl", lying)
    with pytest.raises(ModelFileError) as e:
        load_mano(tmp_path, "right")
    _assert_names(e, lying)


# ----------------------------------------------------------------------------- forward
@pytest.fixture(scope="module")
def smplx_layers(clean_mano_dir):
    smplx = pytest.importorskip("smplx")
    torch = pytest.importorskip("torch")
    layers = {}
    for side in SIDES:
        for flat in (True, False):
            layers[side, flat] = smplx.MANO(
                model_path=str(clean_mano_dir), is_rhand=side == "right", use_pca=False,
                flat_hand_mean=flat, num_betas=10, dtype=torch.float64, batch_size=1)
    return torch, layers


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("flat", [True, False])
def test_forward_matches_smplx(smplx_layers, models, side, flat):
    torch, layers = smplx_layers
    model = models[side]
    rng = np.random.default_rng(7 + flat + 2 * (side == "left"))
    n = 6
    pose = random_pose(rng, n, ncomps=rng.integers(6, 46))
    betas = rng.normal(size=(n, 10))
    trans = rng.normal(size=(n, 3)) * 0.1
    ours = mano_forward(model, pose, betas, trans, pose_format="pca", flat_hand_mean=flat)
    # smplx with 45 comps disables PCA: feed it axis-angle relative to its own mean
    full = pca_to_axisang(model, pose, flat_hand_mean=flat)
    hand = full[:, 3:] - (0.0 if flat else model.hands_mean)
    with torch.no_grad():
        out = layers[side, flat](betas=torch.from_numpy(betas),
                                 global_orient=torch.from_numpy(full[:, :3]),
                                 hand_pose=torch.from_numpy(hand),
                                 transl=torch.from_numpy(trans))
    assert np.abs(out.vertices.numpy() - ours.vertices).max() < 1e-6
    assert np.abs(out.joints.numpy() - ours.native_joints).max() < 1e-6
    np.testing.assert_allclose(ours.full_pose, full)


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("flat", [True, False])
@pytest.mark.parametrize("ncomps", [6, 12])
def test_pca_pose_matches_smplx_own_pca_path(clean_mano_dir, models, side, flat, ncomps):
    """smplx's own PCA path (use_pca=True) is the independent reference for the PCA step
    (feeding smplx sdfprep's own pca_to_axisang would check that step against itself)."""
    smplx = pytest.importorskip("smplx")
    torch = pytest.importorskip("torch")
    layer = smplx.MANO(model_path=str(clean_mano_dir), is_rhand=side == "right", use_pca=True,
                       num_pca_comps=ncomps, flat_hand_mean=flat, num_betas=10,
                       dtype=torch.float64, batch_size=4)
    rng = np.random.default_rng(11 + ncomps + flat + 2 * (side == "left"))
    pose = random_pose(rng, 4, ncomps)
    betas = rng.normal(size=(4, 10))
    trans = rng.normal(size=(4, 3)) * 0.1
    ours = mano_forward(models[side], pose, betas, trans, pose_format="pca",
                        flat_hand_mean=flat)
    with torch.no_grad():
        out = layer(betas=torch.from_numpy(betas), global_orient=torch.from_numpy(pose[:, :3]),
                    hand_pose=torch.from_numpy(pose[:, 3:]), transl=torch.from_numpy(trans))
    assert np.abs(out.vertices.numpy() - ours.vertices).max() < 1e-6


def test_axisang_and_pca_agree(right_model):
    rng = np.random.default_rng(3)
    pose = random_pose(rng, 3, 12)
    a = mano_forward(right_model, pose, pose_format="pca", flat_hand_mean=False)
    b = mano_forward(right_model, a.full_pose, pose_format="axisang", flat_hand_mean=True)
    c = mano_forward(right_model, pca_to_axisang(right_model, pose, flat_hand_mean=True),
                     pose_format="axisang", flat_hand_mean=False)
    np.testing.assert_allclose(b.vertices, a.vertices, atol=1e-12)
    np.testing.assert_allclose(c.vertices, a.vertices, atol=1e-12)
    single = mano_forward(right_model, pose[1], pose_format="pca", flat_hand_mean=False)
    assert single.vertices.shape == (778, 3) and single.joints.shape == (21, 3)
    np.testing.assert_allclose(single.vertices, a.vertices[1], atol=1e-12)


def test_rodrigues_small_and_large_angles():
    rng = np.random.default_rng(0)
    r = np.concatenate([rng.normal(size=(50, 3)), 1e-10 * rng.normal(size=(5, 3)),
                        np.zeros((1, 3))])
    R = rodrigues(r)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(R, Rotation.from_rotvec(r).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("side", SIDES)
def test_joint_order_tips_and_units(models, side):
    model = models[side]
    rng = np.random.default_rng(11)
    pose = random_pose(rng, 4, 10, scale=0.4)
    betas = rng.normal(size=(4, 10))
    out = mano_forward(model, pose, betas, pose_format="pca", flat_hand_mean=False)
    tips = model.tip_vertex_ids
    assert tips == ((745, 317, 444, 556, 673) if side == "right" else (745, 317, 445, 556, 673))
    for j, vid in zip((4, 8, 12, 16, 20), tips, strict=True):
        np.testing.assert_array_equal(out.joints[:, j], out.vertices[:, vid])
    assert JOINT21_NAMES[4] == "thumb_tip" and JOINT21_NAMES[20] == "little_tip"
    # joint 0 = wrist = origin of G_0 = regressed wrist of the shaped template (no trans)
    v_shaped = model.v_template + np.einsum("vck,bk->bvc", model.shapedirs, betas)
    np.testing.assert_allclose(out.joints[:, 0], (model.J_regressor @ v_shaped)[:, 0],
                               atol=1e-12)
    # MCPs: thumb 13, index 1, middle 4, ring 10, little 7 (native)
    np.testing.assert_array_equal(out.joints[:, [1, 5, 9, 13, 17]],
                                  out.native_joints[:, [13, 1, 4, 10, 7]])
    # metres: wrist to middle fingertip of the flat hand ~ 0.1 - 0.25 m
    flat = mano_forward(model, np.zeros(48), pose_format="axisang", flat_hand_mean=True)
    length = np.linalg.norm(flat.joints[12] - flat.joints[0])
    assert 0.1 < length < 0.25
    # the tip vertices are the extreme vertices of their fingers (farthest from the DIP)
    dom = np.argmax(model.weights, axis=1)
    for dip, vid in zip((15, 3, 6, 12, 9), tips, strict=True):
        assert dom[vid] == dip
        dist = np.linalg.norm(flat.vertices[dom == dip] - flat.native_joints[dip], axis=1)
        assert dist.max() - np.linalg.norm(flat.vertices[vid] - flat.native_joints[dip]) < 1e-9


def test_translation_added_after_skinning(right_model):
    rng = np.random.default_rng(5)
    pose = random_pose(rng, 2, 8)
    t = np.array([[0.1, -0.2, 0.3], [0.0, 0.5, -0.1]])
    a = mano_forward(right_model, pose, trans=t, pose_format="pca", flat_hand_mean=True)
    b = mano_forward(right_model, pose, pose_format="pca", flat_hand_mean=True)
    np.testing.assert_allclose(a.vertices - b.vertices, np.repeat(t[:, None], 778, 1), atol=1e-12)
    np.testing.assert_allclose(a.joints - b.joints, np.repeat(t[:, None], 21, 1), atol=1e-12)


def test_left_is_the_mirror_of_right_except_shape(right_model, left_model):
    rng = np.random.default_rng(9)
    pose = random_pose(rng, 3, 20)
    right = mano_forward(right_model, pose, pose_format="pca", flat_hand_mean=False)
    lpose = np.concatenate([mirror_pose(pose[:, :3]), pose[:, 3:]], axis=1)  # PCA is mirrored
    left = mano_forward(left_model, lpose, pose_format="pca", flat_hand_mean=False)
    np.testing.assert_allclose(left.vertices, right.vertices * MIRROR, atol=1e-12)
    keep = [j for j in range(21) if j != 12]  # middle tip: vertex 445 (left) vs 444 (right)
    np.testing.assert_allclose(left.joints[:, keep], right.joints[:, keep] * MIRROR, atol=1e-12)
    assert np.abs(left.joints[:, 12] - right.joints[:, 12] * MIRROR).max() < 0.005
    betas = np.ones(10)
    rb = mano_forward(right_model, pose[0], betas, pose_format="pca", flat_hand_mean=False)
    lb = mano_forward(left_model, lpose[0], betas, pose_format="pca", flat_hand_mean=False)
    assert np.abs(lb.vertices - rb.vertices * MIRROR).max() > 1e-3  # unmirrored shapedirs


# ----------------------------------------------------------------------------- closing
@pytest.mark.parametrize("side", SIDES)
def test_closed_hand_is_watertight_and_outward(models, side):
    model = models[side]
    closed = close_wrist(model.faces)
    assert closed.shape == (1552, 3)
    np.testing.assert_array_equal(closed[:1538], model.faces)
    assert find_boundary_loops(closed) == []
    rng = np.random.default_rng(21)
    pose = random_pose(rng, 8, 15, scale=0.5)
    betas = rng.normal(size=(8, 10)) * 0.5
    out = mano_forward(model, pose, betas, pose_format="pca", flat_hand_mean=False)
    for k in range(len(pose)):
        mesh = trimesh.Trimesh(out.vertices[k], closed, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.euler_number == 2
        assert mesh.volume > 0


def test_close_wrist_orients_by_boundary_and_rejects_bad_input(right_model, left_model):
    right, left = close_wrist(right_model.faces), close_wrist(left_model.faces)
    # the left mesh has reversed winding, so its cap is reversed too
    def canon(t):
        return tuple(np.roll(t, -int(np.argmin(t))).tolist())

    assert {canon(t[::-1]) for t in right[1538:]} == {canon(t) for t in left[1538:]}
    with pytest.raises(MeshError):
        close_wrist(right)  # already closed: no loop
    with pytest.raises(MeshError):
        tip_face = np.flatnonzero(np.any(right_model.faces == 745, axis=1))[0]
        close_wrist(np.delete(right_model.faces, tip_face, axis=0))  # a second hole
    with_vertices = close_wrist(right_model.faces, right_model.v_template, cap="single_fan")
    mesh = trimesh.Trimesh(right_model.v_template, with_vertices, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


@pytest.mark.parametrize("side", SIDES)
def test_synthetic_hand_mesh(side):
    v, f = synthetic_hand_mesh(side)
    assert v.shape == (778, 3) and f.shape == (1552, 3) and f.dtype == np.int64
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert 1e-4 < mesh.volume < 6e-4  # m^3: a hand, not millimetres
    v[0] = 0.0  # callers get copies
    assert not np.array_equal(synthetic_hand_mesh(side)[0][0], v[0])


# ----------------------------------------------------------------------------- Procrustes
@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("flat", [True, False])
def test_recover_global_rotation(models, side, flat):
    from scipy.spatial.transform import Rotation

    model = models[side]
    rng = np.random.default_rng(31 + flat)
    for _ in range(4):
        rot = Rotation.random(random_state=rng.integers(1 << 31)).as_rotvec()
        hand = 0.8 * rng.normal(size=10)
        betas = rng.normal(size=10)
        trans = rng.normal(size=3) * 0.3
        posed = mano_forward(model, np.concatenate([rot, hand]), betas, trans,
                             pose_format="pca", flat_hand_mean=flat)
        fit = recover_global_rotation(model, posed.vertices, hand, betas, flat_hand_mean=flat)
        err = Rotation.from_rotvec(fit.global_rot) * Rotation.from_rotvec(rot).inv()
        assert err.magnitude() < 1e-6
        assert np.abs(fit.trans - trans).max() < 1e-9 and fit.rms < 1e-9
        again = mano_forward(model, np.concatenate([fit.global_rot, hand]), betas, fit.trans,
                             pose_format="pca", flat_hand_mean=flat)
        np.testing.assert_allclose(again.vertices, posed.vertices, atol=1e-9)
    # the wrong articulation leaves a visible residual
    bad = recover_global_rotation(model, posed.vertices, hand + 0.5, betas, flat_hand_mean=flat)
    assert bad.rms > 1e-4


# ----------------------------------------------------------------------------- labels
@pytest.mark.parametrize("side", SIDES)
def test_part_labels(models, side):
    model = models[side]
    lab = hand_part_labels(model)
    assert lab.shape == (1552, 2) and lab.dtype == np.int8
    coarse, fine = lab[:, 0], lab[:, 1]
    assert set(coarse.tolist()) == set(range(6))
    assert set(fine.tolist()) == set(range(16))
    assert np.all(coarse[1538:] == 0) and np.all(fine[1538:] == 0)  # wrist cap = palm
    # fine = 3 * finger + segment + 1 is consistent with coarse = finger + 1
    fingers = np.where(fine > 0, (fine - 1) // 3 + 1, 0)
    np.testing.assert_array_equal(fingers, coarse)
    faces = close_wrist(model.faces)
    for vid, expected in zip(model.tip_vertex_ids, (1, 4, 7, 10, 13), strict=True):
        assert set(fine[np.any(faces == vid, axis=1)].tolist()) == {expected}
    # left and right label the same faces identically (same weights, same face order)
    other = hand_part_labels(load_mano_like(model))
    np.testing.assert_array_equal(other, lab)


def load_mano_like(model):
    from sdfprep.mano import model_from_dict

    side = "left" if model.side == "right" else "right"
    return model_from_dict(make_synthetic_mano(side), source="<synthetic>", side=side)


def test_cleaned_file_with_20_components_and_dense_regressor(tmp_path, caplog):
    d = make_synthetic_mano("left")
    d["shapedirs"] = synthetic_shapedirs_stored("left")
    d["J_regressor"] = d["J_regressor"].toarray()
    p = tmp_path / "MANO_LEFT.pkl"
    p.write_bytes(pickle.dumps(d, protocol=4))
    with caplog.at_level("WARNING", logger="sdfprep.mano.model"):
        m = load_mano(p, "left")
    assert "20 components" in caplog.text
    np.testing.assert_array_equal(m.shapedirs, d["shapedirs"][:, :, :10])


def test_truncated_npz(tmp_path, mano_dir):
    npz = convert_mano(mano_dir / "MANO_RIGHT.pkl", tmp_path / "MANO_RIGHT.npz")
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 3])
    with pytest.raises(ModelFileError) as e:
        load_mano(npz, "right")
    _assert_names(e, npz)


# ----------------------------------------------------------------------------- mutation kills
# Contracts the smplx comparisons above do not reach (found by mutation testing, issue 17:
# docs/testing.md, "Mutation testing"); each names the mutant class it kills.
def test_rodrigues_batch_shapes_and_no_float_warnings():
    """Any leading shape (mano_forward passes (B, 16, 3)), small angles included; a zero
    rotation raises no 0/0 warning; float32 input is computed in float64."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    r = np.concatenate([rng.normal(size=(50, 3)), 1e-10 * rng.normal(size=(5, 3)),
                        np.zeros((1, 3))])
    flat = rodrigues(r)
    with np.errstate(all="raise"):  # the safe divisor for theta < 1e-8
        batched = rodrigues(r.reshape(7, 8, 3))
    assert batched.shape == (7, 8, 3, 3) and batched.dtype == np.float64
    np.testing.assert_array_equal(batched.reshape(-1, 3, 3), flat)  # the small-angle stack axis
    np.testing.assert_allclose(flat, Rotation.from_rotvec(r).as_matrix(), atol=1e-12)
    r32 = rng.normal(size=(20, 3)).astype(np.float32)
    np.testing.assert_allclose(rodrigues(r32), rodrigues(r32.astype(np.float64)), rtol=0,
                               atol=1e-15)


def test_pca_pose_lengths_single_pose_and_messages(right_model):
    rng = np.random.default_rng(12)
    pose = random_pose(rng, 3, 45)  # all 45 components are allowed
    full = pca_to_axisang(right_model, pose, flat_hand_mean=True)
    np.testing.assert_allclose(full[:, 3:], pose[:, 3:] @ right_model.hands_components)
    single = pca_to_axisang(right_model, pose[1], flat_hand_mean=False)  # no batch axis
    assert single.shape == (48,)
    np.testing.assert_allclose(single, pca_to_axisang(right_model, pose, flat_hand_mean=False)[1])
    # n = 0: only the global rotation, the hand at its mean
    glob = pca_to_axisang(right_model, pose[0, :3], flat_hand_mean=False)
    np.testing.assert_allclose(glob, np.concatenate([pose[0, :3], right_model.hands_mean]))
    with pytest.raises(ValueError, match="got 49"):
        pca_to_axisang(right_model, np.zeros(49), flat_hand_mean=True)
    with pytest.raises(ValueError, match="got 47"):
        mano_forward(right_model, np.zeros(47), pose_format="axisang", flat_hand_mean=True)
    with pytest.raises(ValueError, match="pose_format"):
        mano_forward(right_model, np.zeros(48), pose_format="rotmat", flat_hand_mean=True)
    with pytest.raises(ValueError, match="at most 10 betas, got 11"):
        mano_forward(right_model, np.zeros(48), np.zeros(11), pose_format="axisang",
                     flat_hand_mean=True)


def test_forward_defaults_and_single_pose_outputs(right_model):
    rng = np.random.default_rng(13)
    pose = random_pose(rng, 12, 10)
    betas = rng.normal(size=(12, 10))  # a batch larger than the number of betas
    batch = mano_forward(right_model, pose, betas, pose_format="pca", flat_hand_mean=False)
    default = mano_forward(right_model, pose, betas, flat_hand_mean=False)  # pca is the default
    np.testing.assert_array_equal(default.vertices, batch.vertices)
    one = mano_forward(right_model, pose[2], betas[2], flat_hand_mean=False)
    for got, want in zip(one, batch, strict=True):
        np.testing.assert_allclose(got, want[2], atol=1e-12)


def test_kabsch_reflection_float32_and_rotmat_batches():
    from scipy.spatial.transform import Rotation

    from sdfprep.mano import kabsch, rotmat_to_axisang

    rng = np.random.default_rng(14)
    src = rng.normal(size=(30, 3))
    # the best orthogonal fit of a mirrored cloud is a reflection: kabsch must stay proper
    R, _ = kabsch(src, src * np.array([-1.0, 1.0, 1.0]))
    assert np.linalg.det(R) == pytest.approx(1.0)
    rot = Rotation.random(random_state=3).as_matrix()
    dst = (src @ rot.T + 0.1).astype(np.float32)
    R32, t32 = kabsch(src.astype(np.float32), dst)
    R64, t64 = kabsch(src.astype(np.float32).astype(np.float64), dst.astype(np.float64))
    np.testing.assert_allclose(R32, R64, rtol=0, atol=1e-13)  # computed in float64
    np.testing.assert_allclose(t32, t64, rtol=0, atol=1e-13)
    rv = Rotation.random(8, random_state=5).as_rotvec().reshape(2, 4, 3)
    back = rotmat_to_axisang(rodrigues(rv))
    assert back.shape == (2, 4, 3)
    np.testing.assert_allclose(back, rv, atol=1e-12)


@pytest.mark.parametrize("side", SIDES)
def test_recover_global_rotation_defaults_axisang_and_residuals(models, side):
    from scipy.spatial.transform import Rotation

    model = models[side]
    rng = np.random.default_rng(15)
    rot = Rotation.random(random_state=6).as_rotvec()
    hand, betas, trans = 0.8 * rng.normal(size=10), rng.normal(size=10), rng.normal(size=3)
    posed = mano_forward(model, np.concatenate([rot, hand]), betas, trans,
                         flat_hand_mean=True)
    fit = recover_global_rotation(model, posed.vertices, hand, betas)  # ObMan's flat default
    assert fit.rms < 1e-9 and np.abs(fit.trans - trans).max() < 1e-9
    # axis-angle articulation (45 values relative to the mean) goes through the same path
    full = pca_to_axisang(model, np.concatenate([rot, hand]), flat_hand_mean=False)
    posed_aa = mano_forward(model, full, betas, trans, pose_format="axisang",
                            flat_hand_mean=True)
    fit_aa = recover_global_rotation(model, posed_aa.vertices, full[3:] - model.hands_mean,
                                     betas, pose_format="axisang", flat_hand_mean=False)
    assert fit_aa.rms < 1e-9
    # the residuals are per-vertex distances of the fitted hand from the target
    bad_hand = hand + 0.5
    bad = recover_global_rotation(model, posed.vertices, bad_hand, betas)
    refit = mano_forward(model, np.concatenate([bad.global_rot, bad_hand]), betas, bad.trans,
                         flat_hand_mean=True)
    d = np.linalg.norm(refit.vertices - posed.vertices, axis=1)
    assert bad.rms == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-9)
    assert bad.max_error == pytest.approx(d.max(), rel=1e-9)


def test_boundary_loops_of_small_meshes_and_face_checks():
    """Loops of hand-made meshes (a quad whose directed-edge keys collide under a wrong
    vertex count), and the face array checks."""
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    (loop,) = find_boundary_loops(quad)
    assert loop.tolist() == [0, 1, 2, 3] and loop.dtype == np.int64
    (tri,) = find_boundary_loops(np.array([[4, 6, 5]]))  # one face is a mesh
    assert tri.tolist() == [4, 6, 5]
    two = find_boundary_loops(np.array([[5, 6, 7], [0, 2, 1]]))
    assert [t.tolist() for t in two] == [[0, 2, 1], [5, 6, 7]]
    for bad in (np.zeros((0, 3), np.int64), np.arange(3), np.zeros((2, 4), np.int64),
                np.zeros((2, 3)), np.array([[0, 1, -2]])):
        with pytest.raises(MeshError):
            find_boundary_loops(bad)


def test_single_fan_apex_has_the_best_worst_triangle():
    """cap="single_fan" with vertices: the apex whose fan's worst triangle is the best shaped
    (2 area / sum of squared edges, a scale-free quality), checked by brute force over every
    apex on irregular loops."""
    rng = np.random.default_rng(16)
    apexes = []
    for n in (6, 7, 8, 9, 10, 11, 12, 13):
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.5, 1.5, n)
        ring = np.stack([rad * np.cos(ang), rad * np.sin(ang), 0.1 * rng.normal(size=n)], 1)
        v = np.vstack([ring, [[0.0, 0.0, 2.0]]])  # vertex n: the cone's tip
        faces = np.array([(k, (k + 1) % n, n) for k in range(n)])  # boundary runs k -> k+1
        closed = close_wrist(faces, v, cap="single_fan")
        cap = closed[len(faces):]
        assert len(cap) == n - 2 and find_boundary_loops(closed) == []

        def worst(apex, n=n, v=v):
            qs = []
            for k in range(1, n - 1):
                p = v[[apex, (apex + k) % n, (apex + k + 1) % n]]
                area2 = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
                qs.append(area2 / sum(np.sum((p[i] - p[i - 1]) ** 2) for i in range(3)))
            return min(qs)

        scores = [worst(a) for a in range(n)]
        (apex,) = set.intersection(*(set(t.tolist()) for t in cap))
        assert scores[apex] >= max(scores) - 1e-12
        if scores[apex] > sorted(scores)[-2] + 1e-9:  # no two fans share the worst triangle
            apexes.append(apex)
        fan0 = close_wrist(faces, cap="single_fan")[len(faces):]
        assert set.intersection(*(set(t.tolist()) for t in fan0)) == {0}
    assert len(set(apexes)) > 3  # not the default apex (the smallest id) every time


def test_reference_cap_tie_takes_the_forward_arc():
    """Apexes opposite on an even loop: both arcs are as long; the first apex fans over the
    forward arc (rows worked out by hand from the docstring's rule: (apex, q, p) for each
    boundary half-edge p -> q)."""
    from sdfprep.mano.topology import _two_fan

    rows = _two_fan(np.arange(8), 0, 4)
    assert rows.dtype == np.int64
    assert rows.tolist() == [[0, 2, 1], [0, 3, 2], [0, 4, 3], [4, 0, 7], [4, 7, 6], [4, 6, 5]]
