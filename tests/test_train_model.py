"""sdfprep.train.models, mano_layer, losses, config: the AlignSDF network (paper's model g and
its hand-only baseline c), the differentiable MANO layer against the numpy forward pass, the
pose-aligned decoder inputs, the object-translation geometry, the loss weights."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from sdfprep.errors import ConfigError  # noqa: E402
from sdfprep.mano import mano_forward  # noqa: E402
from sdfprep.train.config import TrainConfig, load_config_file  # noqa: E402
from sdfprep.train.losses import alignsdf_losses  # noqa: E402
from sdfprep.train.mano_layer import ManoLayer, batch_rodrigues  # noqa: E402
from sdfprep.train.models import (  # noqa: E402
    AlignSDF,
    ImageEncoder,
    heatmap_to_translation,
    soft_argmax_3d,
)

from .mano_fixtures import random_pose  # noqa: E402

S = 5.25  # a scale factor for the synthetic tests (network units = metres * S / 2)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread (before the module's fixtures: results depend on the thread count);
    on 2 shared cores OpenMP spinning makes 2 threads ~5x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _config(**kw):
    base = dict(image_size=32, scale_factor=S, decoder_dropout=0.0)
    base.update(kw)
    return TrainConfig(**base)


def _batch(B=2, H=40, W=48, n=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[60.0, 0.0, W / 2], [0.0, 62.0, H / 2], [0.0, 0.0, 1.0]]).expand(B, 3, 3)
    return {"image": torch.randn(B, 3, H, W, generator=g),
            "camera_intrinsics": K.clone(),
            "wrist_cam": torch.tensor([[0.02, -0.01, 0.6]]).expand(B, 3).clone(),
            "hand_points": torch.randn(B, n, 5, generator=g) * 0.1,
            "obj_points": torch.randn(B, n, 5, generator=g) * 0.1,
            "joints_wrist": torch.randn(B, 21, 3, generator=g) * 0.05,
            "object_translation_wrist": torch.randn(B, 3, generator=g) * 0.05,
            "index": torch.arange(B)}


# =============================================================================== MANO layer
@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("pose_format,ncomps,flat", [
    ("pca", 15, False), ("pca", 45, True), ("axisang", 45, False), ("axisang", 45, True)])
def test_mano_layer_equals_numpy_forward(models, side, pose_format, ncomps, flat):
    """Vertices, joints and full pose agree with sdfprep.mano.mano_forward: <= 1e-6 m in
    float32 (the training dtype) and 1e-10 m in float64, for PCA and 48-value axis-angle
    poses, with betas and translations, including a zero pose (Taylor branch)."""
    model = models[side]
    rng = np.random.default_rng(1)
    pose = random_pose(rng, 6, ncomps=ncomps)
    pose[0] = 0.0  # zero global rotation and articulation
    pose[1, :3] = [1e-6, -2e-6, 5e-7]  # below the Taylor threshold
    betas = rng.normal(0.0, 1.0, (6, 10))
    trans = rng.normal(0.0, 0.3, (6, 3))
    ref = mano_forward(model, pose, betas, trans, pose_format=pose_format, flat_hand_mean=flat)
    for dtype, tol in ((torch.float64, 1e-10), (torch.float32, 1e-6)):
        layer = ManoLayer(model, pose_format=pose_format, ncomps=ncomps, flat_hand_mean=flat,
                          dtype=dtype)
        out = layer(torch.tensor(pose, dtype=dtype), torch.tensor(betas, dtype=dtype),
                    torch.tensor(trans, dtype=dtype))
        for name in ("vertices", "joints", "native_joints", "full_pose"):
            got = getattr(out, name).double().numpy()
            err = np.abs(got - getattr(ref, name)).max()
            assert err <= tol, (name, dtype, err)
        # the rotation pivot: the shaped rest wrist, i.e. the posed wrist minus trans
        assert np.abs(out.rest_wrist.double().numpy() + trans
                      - ref.native_joints[:, 0]).max() <= tol


def test_mano_layer_gradients_flow(right_model):
    """Finite, non-zero gradients of joints and vertices w.r.t. pose (also at the zero pose,
    where |r| has no derivative) and betas; float64 gradcheck against finite differences."""
    layer = ManoLayer(right_model, pose_format="pca", ncomps=15, dtype=torch.float64)
    pose = torch.zeros(2, 18, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        pose[1] = torch.linspace(-0.5, 0.5, 18, dtype=torch.float64)
    betas = torch.full((2, 10), 0.1, dtype=torch.float64, requires_grad=True)
    out = layer(pose, betas)
    (out.joints.square().sum() + out.vertices.sum()).backward()
    for g in (pose.grad, betas.grad):
        assert torch.isfinite(g).all() and (g.abs().sum(1) > 0).all()
    small = ManoLayer(right_model, pose_format="pca", ncomps=3, dtype=torch.float64)
    p = torch.tensor([[0.0, 0.0, 0.0, 0.3, -0.2, 0.1], [0.4, -0.3, 0.2, 0.0, 0.5, -0.4]],
                     dtype=torch.float64, requires_grad=True)
    b = torch.tensor([[0.5, -0.3], [0.0, 0.2]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p, b: small(p, b).joints, (p, b), eps=1e-6,
                                    atol=1e-6)


def test_rodrigues_is_exact_and_smooth_at_zero():
    r = torch.tensor([[0.0, 0.0, 0.0], [1e-5, 0.0, 0.0], [0.3, -1.2, 2.0], [np.pi, 0.0, 0.0]],
                     dtype=torch.float64, requires_grad=True)
    R = batch_rodrigues(r)
    from scipy.spatial.transform import Rotation

    ref = Rotation.from_rotvec(r.detach().numpy()).as_matrix()
    assert np.abs(R.detach().numpy() - ref).max() < 1e-14
    R.sum().backward()
    assert torch.isfinite(r.grad).all()
    # d(R)/dr at 0 is the skew map: sum of all entries of [r]_x is 0, so the gradient is 0
    assert r.grad[0].abs().max() < 1e-12


# =============================================================================== model
def test_model_g_shapes_and_pose_aligned_decoder_inputs(right_model):
    """Model (g): the hand decoder sees [x, R_0^T x] (the wrist's rotation removed), the object
    decoder [x, x - t_o S/2]; outputs (B, N) in (-1, 1); the 21 joints start at the wrist."""
    torch.manual_seed(0)
    net = AlignSDF(_config(), right_model).eval()
    b = _batch()
    seen = {}
    net.hand_decoder.register_forward_hook(lambda m, a, o: seen.__setitem__("hand", a))
    net.obj_decoder.register_forward_hook(lambda m, a, o: seen.__setitem__("obj", a))
    with torch.no_grad():
        out = net(b)
    enc = out["encoding"]
    assert out["hand_sdf"].shape == (2, 16) and out["obj_sdf"].shape == (2, 16)
    assert out["hand_sdf"].abs().max() < 1
    assert enc.joints_wrist.shape == (2, 21, 3) and enc.vertices_wrist.shape == (2, 778, 3)
    assert enc.joints_wrist[:, 0].abs().max() == 0
    assert enc.object_translation_wrist.shape == (2, 3)
    x = b["hand_points"][..., :3]
    R = enc.global_rotation
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-5)
    latent, feats = seen["hand"]
    assert torch.equal(latent, enc.latent)
    want = torch.einsum("bji,bnj->bni", R, x)  # R_0^T x for every point
    assert torch.allclose(feats[..., :3], x) and torch.allclose(feats[..., 3:], want,
                                                                  atol=1e-6)
    xo = b["obj_points"][..., :3]
    t_net = enc.object_translation_wrist * S / 2
    _, feats_o = seen["obj"]
    assert torch.allclose(feats_o[..., 3:], xo - t_net[:, None], atol=1e-6)
    # the canonical input is what the hand decoder gets: rotating the query points with the
    # wrist rotation changes only the first half of its input
    with torch.no_grad():
        moved = torch.einsum("bij,bnj->bni", R, x)
        net.hand_sdf(enc, moved)
    assert torch.allclose(seen["hand"][1][..., 3:], x, atol=1e-6)


def test_decoder_sizes_are_alignsdf_config(right_model):
    """Five linear layers 262 -> 512 -> 250 -> (250 + 262) 512 -> 512 -> 1, weight-normalised
    hidden layers (80k_1e2d_mlp5.json: dims 512 x 4, latent_in [2], weight_norm)."""
    net = AlignSDF(TrainConfig(scale_factor=S), right_model)
    for dec in (net.hand_decoder, net.obj_decoder):
        shapes = [tuple(lin.weight.shape) for lin in dec.layers]
        assert shapes == [(512, 262), (250, 512), (512, 512), (512, 512), (1, 512)]
        assert [hasattr(lin, "parametrizations") for lin in dec.layers] == [True] * 4 + [False]
    assert net.latent.out_features == 256
    assert net.hand_branch.pose_reg.out_features == 3 + 15
    assert net.object_branch.volume.out_channels == 64
    # 256 x 256 input: 8 x 8 ResNet features, 64 x 64 heatmap
    feat = net.encoder(torch.zeros(1, 3, 256, 256))
    assert feat.shape[-2:] == (8, 8)
    assert net.object_branch.deconv(feat).shape[-2:] == (64, 64)


def test_model_c_is_hand_only(right_model):
    torch.manual_seed(0)
    net = AlignSDF(_config(variant="c"), right_model).eval()
    assert net.obj_decoder is None and net.object_branch is None
    b = _batch()
    with torch.no_grad():
        out = net(b)
    assert out["obj_sdf"] is None and out["encoding"].object_translation_wrist is None
    losses = alignsdf_losses(out, b, net.config)
    assert "obj_sdf" not in losses and "translation" not in losses
    field = net.sdf_field({k: v[0] for k, v in b.items()})
    h, o = field(np.zeros((5, 3), np.float32))
    assert h.shape == (5,) and o is None


def test_sdf_field_matches_forward_and_units(right_model):
    """model.sdf_field(batch)(points) = the decoders at those points (chunked), numpy in ->
    numpy out, tensors in -> tensors out, (N, 3) for one image; predictions exposed."""
    torch.manual_seed(0)
    net = AlignSDF(_config(), right_model).eval()
    b = _batch(B=2, n=40)
    with torch.no_grad():
        out = net(b)
    field = net.sdf_field(b, chunk=7)
    h, o = field(b["hand_points"][..., :3].numpy())
    assert isinstance(h, np.ndarray) and h.shape == (2, 40) and h.dtype == np.float32
    assert np.allclose(h, out["hand_sdf"].numpy(), atol=1e-6)
    h2, o2 = field(b["obj_points"][..., :3])
    assert isinstance(o2, torch.Tensor) and torch.allclose(o2, out["obj_sdf"], atol=1e-6)
    assert field.joints_wrist.shape == (2, 21, 3) and field.scale_factor == S
    assert np.allclose(field.object_translation_wrist,
                       out["encoding"].object_translation_wrist.numpy())
    one = net.sdf_field({k: v[1] for k, v in b.items()})
    h1, o1 = one(b["hand_points"][1, :, :3].numpy())
    assert h1.shape == (40,) and np.allclose(h1, h[1], atol=1e-5)
    with pytest.raises(ValueError):
        field(np.zeros((3, 5, 3), np.float32))


def test_heatmap_geometry_back_projects_to_the_voxel_pixel():
    """A peaked heatmap gives its voxel: soft-argmax = the index; the translation, added to
    the wrist and projected, lands on the voxel's pixel centre at the voxel's depth."""
    D, Hh, Wh = 64, 16, 16
    logits = torch.full((1, D, Hh, Wh), -1e4, dtype=torch.float64)
    logits[0, 40, 3, 11] = 0.0
    c = soft_argmax_3d(logits)
    assert torch.allclose(c, torch.tensor([[11.0, 3.0, 40.0]], dtype=torch.float64))
    K = torch.tensor([[[480.0, 0.0, 130.0], [0.0, 470.0, 120.0], [0.0, 0.0, 1.0]]],
                     dtype=torch.float64)
    wrist = torch.tensor([[0.05, -0.02, 0.7]], dtype=torch.float64)
    t = heatmap_to_translation(c, (D, Hh, Wh), K, wrist, (256, 256), 0.28)
    p = (t + wrist)[0]
    uv = (K[0] @ p / p[2])[:2]
    assert torch.allclose(uv, torch.tensor([(11 + 0.5) * 16 - 0.5, (3 + 0.5) * 16 - 0.5],
                                           dtype=torch.float64))
    assert abs(float(p[2]) - (0.7 + (2 * 40.5 / 64 - 1) * 0.28)) < 1e-12


def test_resizing_keeps_projections_consistent(right_model):
    """Images of another size are resized and the intrinsics follow (pixel centres)."""
    net = AlignSDF(_config(image_size=32), right_model)
    b = _batch(B=1, H=40, W=48)
    img, K = net._network_input(b["image"], b["camera_intrinsics"])
    assert img.shape[-2:] == (32, 32)
    X = torch.tensor([0.03, -0.02, 0.5])
    u0 = b["camera_intrinsics"][0] @ X / X[2]
    u1 = K[0] @ X / X[2]
    assert torch.allclose(u1[0], (u0[0] + 0.5) * 32 / 48 - 0.5)
    assert torch.allclose(u1[1], (u0[1] + 0.5) * 32 / 40 - 0.5)


def test_backbone_weights_file_and_no_download(tmp_path, monkeypatch):
    """A user-given ResNet-18 state dict is loaded (fc ignored, prefixes stripped); nothing
    is ever fetched; a wrong file is a ConfigError naming it."""
    import torch.hub
    import torchvision

    def no_download(*a, **k):
        raise AssertionError("a download was attempted")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_download)
    torch.manual_seed(3)
    src = torchvision.models.resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in src.state_dict().items()}}, path)
    enc = ImageEncoder(path)
    assert torch.equal(enc.layer4[1].conv2.weight, src.layer4[1].conv2.weight)
    assert torch.equal(enc.bn1.running_var, src.bn1.running_var)
    bad = tmp_path / "bad.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, bad)
    with pytest.raises(ConfigError, match="bad.pth"):
        ImageEncoder(bad)
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match="junk.pth"):
        ImageEncoder(tmp_path / "junk.pth")
    ImageEncoder(None)


# =============================================================================== losses
def test_losses_are_the_papers_weighted_terms(right_model):
    torch.manual_seed(0)
    cfg = _config(hand_sdf_weight=0.7, obj_sdf_weight=0.3, joints_weight=2.0,
                  shape_reg_weight=1e-3, pose_reg_weight=1e-2, translation_weight=5.0)
    net = AlignSDF(cfg, right_model)
    b = _batch()
    out = net(b)
    L = alignsdf_losses(out, b, cfg)
    enc = out["encoding"]

    def l1(p, t):
        return (p.clamp(-0.05, 0.05) - t.clamp(-0.05, 0.05)).abs().mean()

    hand = l1(out["hand_sdf"], b["hand_points"][..., 3])
    obj = l1(out["obj_sdf"], b["obj_points"][..., 4])
    assert torch.allclose(L["hand_sdf"], hand) and torch.allclose(L["obj_sdf"], obj)
    assert torch.allclose(L["joints"], ((enc.joints_wrist - b["joints_wrist"]) ** 2).mean())
    assert torch.allclose(L["translation"], ((enc.object_translation_wrist
                                              - b["object_translation_wrist"]) ** 2).mean())
    assert torch.allclose(L["shape_reg"], (enc.betas ** 2).mean())
    assert torch.allclose(L["pose_reg"], (enc.hand_pose ** 2).mean())
    want = (0.7 * hand + 0.3 * obj + 2.0 * L["joints"] + 1e-3 * L["shape_reg"]
            + 1e-2 * L["pose_reg"] + 5.0 * L["translation"])
    assert torch.allclose(L["total"], want) and torch.allclose(L["sdf"], 0.7 * hand + 0.3 * obj)
    # on all points, each loss uses its own column of both blocks
    out2 = net(b, all_points=True)
    L2 = alignsdf_losses(out2, b, cfg, all_points=True)
    both = torch.cat([b["hand_points"], b["obj_points"]], 1)
    assert torch.allclose(L2["obj_sdf"], l1(out2["obj_sdf"], both[..., 4]))
    L["total"].backward()
    assert net.hand_branch.pose_reg.weight.grad.abs().sum() > 0
    assert net.object_branch.volume.weight.grad.abs().sum() > 0


# =============================================================================== config
def test_config_defaults_are_the_papers():
    c = TrainConfig()
    assert (c.lr, c.batch_size, c.lr_factor, c.image_size, c.latent_size) == (
        1e-4, 256, 0.5, 256, 256)
    assert c.loss_weights() == {"hand_sdf": 0.5, "obj_sdf": 0.5, "joints": 0.5,
                                "shape_reg": 5e-7, "pose_reg": 5e-5, "translation": 0.5}
    o = c.resolved("obman", 7.0)
    d = c.resolved("dexycb", 6.2)
    assert (o.epochs, o.lr_interval, o.rotation_deg, o.all_points_from_epoch) == (
        1600, 600, 45.0, 1200)
    assert (d.epochs, d.lr_interval, d.rotation_deg, d.scale_factor) == (800, 300, 15.0, 6.2)
    assert c.identity_hash() == c.replace(epochs=3, workers=0).identity_hash()
    assert c.identity_hash() != c.replace(lr=2e-4).identity_hash()


def test_config_files_and_validation(tmp_path):
    (tmp_path / "a.yaml").write_text("variant: c\nepochs: 3\ndecoder_dims: [64, 64, 300, 64]\n"
                                     "decoder_latent_in: [3]\npose_reg_weight: 5e-7\n")
    c = TrainConfig.from_dict(load_config_file(tmp_path / "a.yaml"))
    assert c.variant == "c" and c.decoder_dims == (64, 64, 300, 64)
    assert c.pose_reg_weight == 5e-7  # PyYAML alone reads 5e-7 as a string
    (tmp_path / "b.json").write_text(json.dumps({"lr": 1e-3, "batch_size": 4}))
    assert TrainConfig.from_dict(load_config_file(tmp_path / "b.json")).lr == 1e-3
    (tmp_path / "c.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match="mapping"):
        load_config_file(tmp_path / "c.json")
    with pytest.raises(ConfigError, match="unknown setting"):
        TrainConfig.from_dict({"learning_rate": 1.0})
    for bad in ({"variant": "x"}, {"lr": -1.0}, {"epochs": 0}, {"batch_size": 2.5},
                {"decoder_latent_in": [9]}, {"device": "tpu"}, {"lr": float("nan")},
                {"all_points_from_epoch": "never"}):
        with pytest.raises(ConfigError):
            TrainConfig.from_dict(bad)
