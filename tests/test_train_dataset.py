"""sdfprep.train.HandObjectSDFDataset on a synthetic ObMan build: shapes, conversions,
labels, draws, determinism, augmentation consistency, DataLoader workers, pickling."""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

torch = pytest.importorskip("torch")
h5py = pytest.importorskip("h5py")

from sdfprep.errors import ConfigError  # noqa: E402
from sdfprep.train import EpochSampler, HandObjectSDFDataset, sdf_l1_loss  # noqa: E402
from sdfprep.train.augment import (  # noqa: E402
    image_map,
    left_multiply_z,
    project,
    rotate_image,
    rotate_points_2d,
    rotation_z,
)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    from sdfprep.demo import build_synthetic_obman
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig

    _, out, _ = build_synthetic_obman(tmp_path_factory.mktemp("train"), 8, BuildConfig(
        shard_size=4, double_sided=DoubleSidedConfig(views=20, resolution=100)))
    return out


def _stored(build, ds, i):
    """Raw stored arrays of item i (independent h5py reads)."""
    k, row = int(ds.index.shard[i]), int(ds.index.row[i])
    f = h5py.File(ds.index.shard_paths[k], "r")
    ranges = f["block_rows"][row]
    q = float(f.attrs["point_quantum"])  # metres per stored unit (plain h5py, no sdfprep)
    blocks = [(f["points"][s:e].astype(np.float64) * q, f["point_labels"][s:e])
              for s, e in ranges]
    s = {n: f["samples"][n][row] for n in f["samples"]}
    img = f["images"][f["images_offsets"][row]:f["images_offsets"][row + 1]].tobytes()
    f.close()
    return blocks, s, img


def _scale(build):
    return json.loads((build / "scale_factors.json").read_text())["scale_factor"]


def test_shapes_dtypes_and_ids(build):
    ds = HandObjectSDFDataset(build)
    m = json.loads((build / "manifest.json").read_text())
    kept = [i for i, st in zip(m["samples"]["id"], m["samples"]["status"], strict=True)
            if st == "kept"]
    assert list(ds.sample_ids) == kept and len(ds) == len(kept)
    assert ds.scale_factor == pytest.approx(_scale(build))
    x = ds[0]
    expect = {"image": ((3, 256, 256), torch.float32),
              "hand_points": ((1000, 5), torch.float32), "obj_points": ((1000, 5), torch.float32),
              "hand_labels": ((1000,), torch.int64), "obj_labels": ((1000,), torch.int64),
              "joints_wrist": ((21, 3), torch.float32), "joints_net": ((21, 3), torch.float32),
              "joints_cam": ((21, 3), torch.float32), "mano_pose": ((48,), torch.float32),
              "mano_betas": ((10,), torch.float32),
              "object_translation_wrist": ((3,), torch.float32),
              "object_translation_net": ((3,), torch.float32),
              "camera_intrinsics": ((3, 3), torch.float32), "wrist_cam": ((3,), torch.float32),
              "rotation": ((3, 3), torch.float32), "index": ((), torch.int64)}
    for key, (shape, dt) in expect.items():
        assert tuple(x[key].shape) == shape and x[key].dtype == dt, key
    assert x["sample_id"] == kept[0]
    ds2 = HandObjectSDFDataset(build, n_pos=100, n_neg=50, image=False)
    y = ds2[1]
    assert "image" not in y and y["hand_points"].shape == (150, 5)
    assert y["obj_points"].shape == (150, 5)


def test_conversion_labels_and_windows(build):
    S = _scale(build)
    ds = HandObjectSDFDataset(build, augment=False, far_filter=None, image=False,
                              return_indices=True)
    for i in range(len(ds)):
        x = ds[i]
        blocks, s, _ = _stored(build, ds, i)
        r = float(s["norm_radius"])
        for mesh, b0 in (("hand", 0), ("obj", 2)):
            idx = x[f"{mesh}_index"].numpy()
            for half, j in ((slice(0, 500), b0), (slice(500, 1000), b0 + 1)):
                pts, lab = blocks[j]
                sel = idx[half]
                # a contiguous window of the block, wrapping at most once, starting at a
                # multiple of the window size (the block is cut into windows from its start)
                assert np.all(np.diff(sel) % len(pts) == 1)
                assert sel[0] % 500 == 0
                got = x[f"{mesh}_points"].numpy()[half].astype(np.float64)
                want = pts[sel] * S / 2  # wrist-frame metres -> network units
                np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
                labels = x[f"{mesh}_labels"].numpy()[half]
                if mesh == "hand":
                    ref = lab[sel, 0].astype(np.int64)
                    ref[np.abs(pts[sel, 3]) > 0.05 * r] = -1
                    np.testing.assert_array_equal(labels, ref)
                else:
                    assert np.all(labels == -1)
            # positives first, then negatives, of the mesh's own SDF
            col = 3 if mesh == "hand" else 4
            assert np.all(x[f"{mesh}_points"][:500, col].numpy() >= 0)
            assert np.all(x[f"{mesh}_points"][500:, col].numpy() <= 0)
        np.testing.assert_allclose(x["joints_net"].numpy(), s["joints_wrist"] * S / 2, rtol=1e-6)
        np.testing.assert_allclose(x["joints_wrist"].numpy(), s["joints_wrist"], rtol=1e-6)
        np.testing.assert_allclose(x["object_translation_net"].numpy(),
                                   s["object_translation_wrist"] * S / 2, rtol=1e-6)
        np.testing.assert_allclose(x["wrist_cam"].numpy(), s["wrist_cam"], rtol=1e-6)
        np.testing.assert_array_equal(x["mano_pose"].numpy(), s["mano_pose"])
        np.testing.assert_array_equal(x["camera_intrinsics"].numpy(), s["camera_intrinsics"])


def test_label_options_scale_override_far_filter(build):
    base = HandObjectSDFDataset(build, augment=False, image=False, return_indices=True)
    S = base.scale_factor
    ov = HandObjectSDFDataset(build, augment=False, image=False, scale_factor=7.018621123357809)
    a, b = base[2], ov[2]
    np.testing.assert_allclose(b["hand_points"].numpy(),
                               a["hand_points"].numpy() * (7.018621123357809 / S), rtol=1e-5)
    near = HandObjectSDFDataset(build, augment=False, image=False, object_labels="nearest",
                                label_clamp=None, return_indices=True)
    y = near[2]
    assert (y["obj_labels"] >= 0).all() and (y["hand_labels"] >= 0).all()
    # each object point's label is the stored coarse part of its nearest hand triangle
    blocks, _, _ = _stored(build, near, 2)
    idx = y["obj_index"].numpy()
    want = np.concatenate([blocks[2][1][idx[:500], 0], blocks[3][1][idx[500:], 0]])
    np.testing.assert_array_equal(y["obj_labels"].numpy(), want.astype(np.int64))
    assert len(np.unique(want)) >= 3  # several hand parts: not a constant
    tight = HandObjectSDFDataset(build, augment=False, image=False, far_filter=0.05)
    z = tight[2]
    r = float(z["norm_radius"])
    limit = 0.05 * r * S / 2
    for key in ("hand_points", "obj_points"):
        assert z[key].shape == (1000, 5)
        assert (z[key][:, 3:].abs() < limit * (1 + 1e-5)).all()
    big = HandObjectSDFDataset(build, augment=False, image=False, n_pos=25000, n_neg=10)
    w = big[0]  # more than the block holds: repeated cyclically
    assert w["hand_points"].shape == (25010, 5)
    assert torch.unique(w["hand_points"][:25000], dim=0).shape[0] < 25000


def test_determinism(build):
    ds = HandObjectSDFDataset(build, seed=3)
    a = ds[1]
    b = HandObjectSDFDataset(build, seed=3)[1]
    for k in a:
        if torch.is_tensor(a[k]):
            assert torch.equal(a[k], b[k]), k
    ds.set_epoch(1)
    c = ds[1]
    assert not torch.equal(a["hand_points"], c["hand_points"])
    assert torch.equal(ds[(0, 1)]["hand_points"], a["hand_points"])  # (epoch, index)
    d = HandObjectSDFDataset(build, seed=4)[1]
    assert not torch.equal(a["hand_points"], d["hand_points"])


def test_augmentation_consistency(build):
    plain = HandObjectSDFDataset(build, augment=False, normalize=False, rotation_deg=45)
    aug = HandObjectSDFDataset(build, augment=True, normalize=False, rotation_deg=45)
    angles = []
    for i in range(len(aug)):
        x, y = plain[i], aug[i]
        R = y["rotation"].numpy().astype(np.float64)
        angle = float(y["angle"])
        angles.append(angle)
        np.testing.assert_allclose(R, rotation_z(angle), atol=1e-6)
        K = y["camera_intrinsics"].numpy().astype(np.float64)
        # a rotated joint still projects onto the rotated image
        uv0 = project(x["joints_cam"].numpy(), K)
        uv1 = project(y["joints_cam"].numpy(), K)
        c = K[:2, 2]
        ca, sa = np.cos(angle), np.sin(angle)
        expect = (uv0 - c) @ np.array([[ca, -sa], [sa, ca]]).T + c  # about the principal point
        np.testing.assert_allclose(uv1, expect, atol=1e-3)
        np.testing.assert_allclose(rotate_points_2d(uv0, K, R), expect, atol=1e-3)
        # camera-frame joints = rotated wrist + rotated wrist-frame joints
        np.testing.assert_allclose(y["joints_cam"].numpy(),
                                   y["wrist_cam"].numpy() + y["joints_wrist"].numpy(), atol=2e-6)
        # same windows, rotated points, unchanged SDFs
        for key in ("hand_points", "obj_points"):
            p0, p1 = x[key].numpy().astype(np.float64), y[key].numpy().astype(np.float64)
            np.testing.assert_allclose(p1[:, :3], p0[:, :3] @ R.T, atol=1e-6)
            np.testing.assert_array_equal(p1[:, 3:], p0[:, 3:])
        np.testing.assert_allclose(y["object_translation_wrist"].numpy(),
                                   R @ x["object_translation_wrist"].numpy(), atol=1e-6)
        np.testing.assert_allclose(Rotation.from_rotvec(y["mano_pose"][:3].numpy()).as_matrix(),
                                   R @ Rotation.from_rotvec(x["mano_pose"][:3].numpy()).as_matrix(),
                                   atol=1e-5)
        np.testing.assert_array_equal(y["mano_pose"][3:].numpy(), x["mano_pose"][3:].numpy())
        # the image is warped by the same map (pixels: 0..1 without normalisation)
        img0 = (x["image"].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        np.testing.assert_allclose(y["image"].numpy().transpose(1, 2, 0) * 255,
                                   rotate_image(img0, K, R).astype(np.float64), atol=1.01)
    assert max(abs(a) for a in angles) <= np.radians(45) and len(set(angles)) == len(angles)


def test_rotate_image_moves_a_dot_to_the_rotated_projection():
    K = np.array([[480.0, 0, 128], [0, 480.0, 128], [0, 0, 1]])
    p = np.array([[0.03, -0.05, 0.6]])
    u, v = project(p, K)[0]
    img = np.zeros((256, 256), np.uint8)
    img[int(round(v)), int(round(u))] = 255
    for deg in (-45.0, 17.0, 90.0):
        R = rotation_z(np.radians(deg))
        out = rotate_image(img, K, R).astype(np.float64)
        ys, xs = np.nonzero(out)
        w = out[ys, xs]
        centroid = np.array([(xs * w).sum() / w.sum(), (ys * w).sum() / w.sum()])
        target = project(p @ R.T, K)[0]
        target_dot = rotate_points_2d(np.array([[round(u), round(v)]]), K, R)[0]
        assert np.linalg.norm(centroid - target_dot) < 0.5
        assert np.linalg.norm(centroid - target) < 1.5
    A = image_map(K, rotation_z(0.3))
    np.testing.assert_allclose(A[2], [0, 0, 1], atol=1e-12)


def test_left_multiply_z():
    """The hand-written per-item rotations (kept for speed) agree with scipy's."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = rng.normal(size=3)
        v *= rng.uniform(0, np.pi) / np.linalg.norm(v)
        a = rng.uniform(-np.pi, np.pi)
        Rz = Rotation.from_euler("z", a)
        np.testing.assert_allclose(rotation_z(a), Rz.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(Rotation.from_rotvec(left_multiply_z(a, v)).as_matrix(),
                                   (Rz * Rotation.from_rotvec(v)).as_matrix(), atol=1e-10)


def _collect(loader):
    out = []
    for batch in loader:
        out.append({k: v for k, v in batch.items()})
    return out


@pytest.mark.parametrize("context", ["fork", "spawn"])
def test_dataloader_workers_match_single_process(build, context):
    ds = HandObjectSDFDataset(build, seed=5)
    ds[0]  # opened in the parent first: workers must not reuse the handle
    ds.set_epoch(2)
    ref = _collect(torch.utils.data.DataLoader(ds, batch_size=2, num_workers=0))
    got = _collect(torch.utils.data.DataLoader(
        ds, batch_size=2, num_workers=2, multiprocessing_context=context))
    assert len(ref) == len(got)
    for a, b in zip(ref, got, strict=True):
        assert a["sample_id"] == b["sample_id"]
        for k in a:
            if torch.is_tensor(a[k]):
                assert torch.equal(a[k], b[k]), k


def test_epoch_sampler_persistent_workers_and_distributed(build):
    ds = HandObjectSDFDataset(build, image=False, seed=1)
    ranks = []
    for rank in range(2):
        inner = torch.utils.data.distributed.DistributedSampler(
            ds, num_replicas=2, rank=rank, shuffle=True, seed=0)
        sampler = EpochSampler(inner)
        loader = torch.utils.data.DataLoader(ds, batch_size=1, sampler=sampler, num_workers=1,
                                             persistent_workers=True)
        seen = {}
        for epoch in (0, 1):
            sampler.set_epoch(epoch)
            seen[epoch] = [(int(b["index"]), b["hand_points"].clone()) for b in loader]
        for epoch in (0, 1):
            ds.set_epoch(epoch)
            for i, pts in seen[epoch]:
                assert torch.equal(ds[i]["hand_points"], pts[0])
        ranks.append({i for i, _ in seen[0]})
    assert ranks[0] | ranks[1] == set(range(len(ds)))


def test_pickle_after_use(build):
    ds = HandObjectSDFDataset(build)
    a = ds[3]
    clone = pickle.loads(pickle.dumps(ds))
    assert clone.reader._files == {}
    b = clone[3]
    assert torch.equal(a["hand_points"], b["hand_points"]) and torch.equal(a["image"], b["image"])


def test_shard_list_source_and_scale_factor_errors(build, tmp_path):
    shards = sorted((build / "shards").glob("shard-*.h5"))
    ds = HandObjectSDFDataset(shards, image=False)
    assert ds.scale_factor == pytest.approx(_scale(build))
    assert len(ds) == len(HandObjectSDFDataset(build, image=False))
    lone = tmp_path / "a" / "b"
    lone.mkdir(parents=True)
    shutil.copy(shards[0], lone / "x.h5")
    with pytest.raises(ConfigError):
        HandObjectSDFDataset(lone / "x.h5")
    assert len(HandObjectSDFDataset(lone / "x.h5", scale_factor=7.0)) > 0
    with pytest.raises(ConfigError):
        HandObjectSDFDataset(build, n_pos=0)


def test_sdf_l1_loss():
    pred = torch.tensor([0.2, -0.01, 0.0])
    target = torch.tensor([0.06, 0.03, -0.2])
    assert float(sdf_l1_loss(pred, target)) == pytest.approx((0.0 + 0.04 + 0.05) / 3)
    assert float(sdf_l1_loss(pred, target, clamp=None)) == pytest.approx((0.14 + 0.04 + 0.2) / 3)


def test_import_sdfprep_does_not_import_torch():
    code = ("import sys, sdfprep, sdfprep.train, sdfprep.store, sdfprep.export; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
