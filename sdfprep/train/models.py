"""The AlignSDF network (Chen et al., ECCV 2022): model (g) and its hand-only baseline (c).

Architecture (sizes from :class:`~sdfprep.train.config.TrainConfig`, defaults = the paper and
AlignSDF's ``80k_1e2d_mlp5.json``)::

    image (3, 256, 256) ──ResNet-18──> F (512, 8, 8) ──avg──> f (512)
    f ──Linear──> latent (256)                                  image features of the decoders
    f ──[Linear 512, ReLU] x 2──> pose (3 + 15 PCA), betas (10) ──MANO layer──> joints,
        vertices (wrist-relative, metres), global rotation R_0            (hand branch)
    F ──[ConvT 4x4 /2, BN, ReLU] x 3──> (256, 64, 64) ──Conv 1x1──> heatmap (64, 64, 64)
        ──soft-argmax──> (u, v, depth) ──intrinsics, wrist──> t_o (wrist frame, metres)
                                                              (object branch, model g)
    hand SDF(x) = f_h(latent, [x, R_0^T x])        x_hc: the wrist's rotation removed
    object SDF(x) = f_o(latent, [x, x - t_o S/2])  x_oc: the object translation removed

Query points ``x`` are in the Dataset's network units: wrist frame (origin at MANO joint 0,
camera axes) times ``S / 2`` (``xyz_net = p_wrist * S / 2``); SDFs come out in the same
units (tanh output, negative inside). ``f_h``, ``f_o``: DeepSDF-style MLPs (five linear
layers 262 -> 512 -> 250 (+262 re-injected) -> 512 -> 512 -> 1, weight normalisation and
dropout on the hidden layers).

Where this differs from AlignSDF's code (also in docs/train.md): the hand decoder's inputs are
``[x, R_0^T x]`` in the wrist frame (the code feeds ``x + J_0(beta)`` and ``R_0^T x``, the
first offset by the shaped rest wrist; the paper's Eq. 3 with the origin at the wrist gives
ours); soft-argmax coordinates are voxel centres (``(i + 0.5) * stride - 0.5`` pixels, the
code uses ``i * stride``); the ResNet-18 starts from random weights unless a weights file is
given (the code loads ImageNet weights); the decoders' output layer starts at zero bias and
0.1x the default weights (predictions inside the loss clamp); images of another size are
resized in the model.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from .._optional import require
from ..errors import ConfigError
from ..mano.constants import NUM_BETAS
from ._torchfile import check_torch_file
from .mano_layer import ManoLayer

torch = require("torch")
nn = torch.nn
F = torch.nn.functional

#: Channels of ResNet-18's last stage.
RESNET18_CHANNELS = 512
#: Width of the object heatmap's deconvolution layers (AlignSDF's ``HeadNet``).
HEATMAP_CHANNELS = 256
#: Upsampling deconvolutions of the heatmap head (x2 each: 1/32 -> 1/4 of the image).
HEATMAP_DECONVS = 3
#: Factor on the default initial weights of the decoders' output layer (whose bias starts
#: at 0): initial SDFs ~0.005 network units, well inside the 0.05 clamp.
OUTPUT_INIT_SCALE = 0.1


# ============================================================================ encoder
def _load_backbone_weights(net, path) -> None:
    """Load a ResNet-18 state dict file into ``net`` (the ``fc`` layer is ignored).

    Accepts a plain state dict, or one under ``"state_dict"`` / ``"model"``; key prefixes
    ``module.``, ``backbone.``, ``encoder.`` are stripped. Read with ``weights_only=True``
    after :func:`~sdfprep.train._torchfile.check_torch_file` (no record inflating past the
    file, no legacy format).
    """
    p = Path(os.fspath(path))
    check_torch_file(p, "backbone weights file", ConfigError)
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConfigError(f"{p}: backbone weights file does not exist") from None
    except Exception as exc:  # torch raises many types for unreadable files
        raise ConfigError(f"{p}: not a readable torch weights file ({exc})") from None
    for key in ("state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(key), dict):
            obj = obj[key]
    if not isinstance(obj, dict):
        raise ConfigError(f"{p}: expected a state dict, found {type(obj).__name__}")
    sd = {}
    for k, v in obj.items():
        k = str(k)
        for prefix in ("module.", "backbone.", "encoder."):
            if k.startswith(prefix):
                k = k[len(prefix):]
        if not k.startswith("fc."):
            sd[k] = v
    want = {k: v for k, v in net.state_dict().items() if not k.startswith("fc.")}
    missing = sorted(set(want) - set(sd))
    if missing:
        raise ConfigError(f"{p}: not a ResNet-18 state dict (missing {missing[:5]}"
                          f"{' ...' if len(missing) > 5 else ''})")
    for k, v in want.items():
        if not isinstance(sd[k], torch.Tensor) or tuple(sd[k].shape) != tuple(v.shape):
            raise ConfigError(f"{p}: {k} has shape {tuple(getattr(sd[k], 'shape', ()))}, "
                              f"ResNet-18 needs {tuple(v.shape)}")
    net.load_state_dict({k: sd[k] for k in want}, strict=False)


class ImageEncoder(nn.Module):
    """torchvision's ResNet-18 without its pooling and classifier.

    Parameters
    ----------
    weights : path or None
        A ResNet-18 state dict file to start from; None = random initialisation (torchvision's
        default init, seeded by the caller). Never downloads anything.
    """

    def __init__(self, weights=None):
        super().__init__()
        tv = require("torchvision")
        net = tv.models.resnet18(weights=None)
        if weights is not None:
            _load_backbone_weights(net, weights)
        self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = (net.layer1, net.layer2,
                                                              net.layer3, net.layer4)

    def forward(self, image):
        """(B, 3, H, W) normalised image -> (B, 512, H/32, W/32) features."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(image))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


# ============================================================================ hand branch
class HandBranch(nn.Module):
    """MANO regressor (AlignSDF's ``ManoBranch``): features -> PCA pose and betas -> MANO.

    Parameters
    ----------
    in_features : int
        Size of the pooled image features (512).
    hidden : tuple of int
        Hidden widths (Linear + ReLU each); AlignSDF: (512, 512).
    ncomps : int
        PCA components (15); the pose is 3 (global axis-angle) + ncomps.
    mano_model : ManoModel or None
        The right-hand model (None: zero buffers, filled by ``load_state_dict``).
    """

    def __init__(self, in_features: int, hidden, ncomps: int, mano_model=None):
        super().__init__()
        layers, width = [], in_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.base = nn.Sequential(*layers)
        self.pose_reg = nn.Linear(width, 3 + ncomps)
        self.shape_reg = nn.Linear(width, NUM_BETAS)
        self.mano = ManoLayer(mano_model, pose_format="pca", ncomps=ncomps,
                              flat_hand_mean=False, side="right")

    def forward(self, feat):
        """(B, in_features) -> (pose (B, 3 + ncomps), betas (B, 10), ManoTorchOutput)."""
        h = self.base(feat)
        pose = self.pose_reg(h)
        betas = self.shape_reg(h)
        return pose, betas, self.mano(pose, betas)


# ============================================================================ object branch
def soft_argmax_3d(logits):
    """Expected voxel coordinates of a softmax over a whole volume.

    Parameters
    ----------
    logits : (B, D, H, W) tensor

    Returns
    -------
    (B, 3) tensor: (x, y, z) = expected (column, row, depth) index, in [0, W-1] x [0, H-1] x
    [0, D-1] (index units, voxel centres at integers).
    """
    B, D, H, W = logits.shape
    p = torch.softmax(logits.reshape(B, -1), 1).reshape(B, D, H, W)
    dev, dt = logits.device, logits.dtype
    x = (p.sum((1, 2)) * torch.arange(W, device=dev, dtype=dt)).sum(1)
    y = (p.sum((1, 3)) * torch.arange(H, device=dev, dtype=dt)).sum(1)
    z = (p.sum((2, 3)) * torch.arange(D, device=dev, dtype=dt)).sum(1)
    return torch.stack([x, y, z], 1)


class ObjectTranslationBranch(nn.Module):
    """Object centre from a volumetric heatmap (the paper's Sec. 3.2).

    Three stride-2 deconvolutions (4x4, BN, ReLU) upsample the ResNet features 8x (8x8 ->
    64x64 for a 256 image), a 1x1 convolution gives ``depth`` logits per pixel; soft-argmax
    gives the centre's pixel ``(u, v)`` and depth ``z = z_wrist + (2 (k + 0.5) / depth - 1)
    depth_range`` (``k`` the expected depth bin), back-projected with the intrinsics.

    Parameters
    ----------
    in_channels : int
        ResNet feature channels (512).
    depth : int
        Depth bins (64).
    depth_range_m : float
        Half-range of the depth axis around the wrist's depth, metres (0.28).
    """

    def __init__(self, in_channels: int, depth: int, depth_range_m: float):
        super().__init__()
        layers, c = [], in_channels
        for _ in range(HEATMAP_DECONVS):
            layers += [nn.ConvTranspose2d(c, HEATMAP_CHANNELS, 4, stride=2, padding=1,
                                          bias=False),
                       nn.BatchNorm2d(HEATMAP_CHANNELS), nn.ReLU(inplace=True)]
            c = HEATMAP_CHANNELS
        self.deconv = nn.Sequential(*layers)
        self.volume = nn.Conv2d(HEATMAP_CHANNELS, depth, 1)
        self.depth = int(depth)
        self.depth_range_m = float(depth_range_m)

    def forward(self, feat, intrinsics, wrist_cam, image_hw):
        """Wrist-relative object translation.

        Parameters
        ----------
        feat : (B, 512, h, w) ResNet features
        intrinsics : (B, 3, 3) pixels, of the network input image (``image_hw``)
        wrist_cam : (B, 3) metres, the wrist in the camera frame
        image_hw : (int, int) the network input's height and width, pixels

        Returns
        -------
        (B, 3) tensor, metres: object centre minus wrist, camera axes (the wrist frame).
        """
        logits = self.volume(self.deconv(feat))
        return heatmap_to_translation(soft_argmax_3d(logits), logits.shape[1:], intrinsics,
                                      wrist_cam, image_hw, self.depth_range_m)


def heatmap_to_translation(coords, heatmap_shape, intrinsics, wrist_cam, image_hw,
                           depth_range_m: float):
    """Wrist-relative 3D point of expected heatmap coordinates.

    Voxel ``(x, y, k)`` of a ``(D, Hh, Wh)`` heatmap over an ``(H, W)`` image is the pixel
    ``u = (x + 0.5) W / Wh - 0.5``, ``v = (y + 0.5) H / Hh - 0.5`` (the centre of the image
    cell it covers, OpenCV pixel centres) at depth ``z = z_wrist + (2 (k + 0.5) / D - 1)
    depth_range_m``; back-projected with the intrinsics, minus the wrist.

    Parameters
    ----------
    coords : (B, 3) tensor, index units (x column, y row, k depth bin)
    heatmap_shape : (D, Hh, Wh)
    intrinsics : (B, 3, 3) tensor, pixels, of the (H, W) image (skew honoured)
    wrist_cam : (B, 3) tensor, metres, camera frame
    image_hw : (H, W) pixels
    depth_range_m : float, metres

    Returns
    -------
    (B, 3) tensor, metres: the point minus the wrist (camera axes).
    """
    D, Hh, Wh = (int(d) for d in heatmap_shape)
    x, y, k = coords.unbind(1)
    u = (x + 0.5) * (image_hw[1] / Wh) - 0.5
    v = (y + 0.5) * (image_hw[0] / Hh) - 0.5
    K = intrinsics.to(coords.dtype)
    wrist = wrist_cam.to(coords.dtype)
    z = wrist[:, 2] + ((k + 0.5) * (2.0 / D) - 1.0) * depth_range_m
    yn = (v - K[:, 1, 2]) / K[:, 1, 1]
    xn = (u - K[:, 0, 2] - K[:, 0, 1] * yn) / K[:, 0, 0]
    return torch.stack([xn * z, yn * z, z], 1) - wrist


# ============================================================================ SDF decoder
class SDFDecoder(nn.Module):
    """DeepSDF-style MLP conditioned on image features: (latent, point features) -> SDF.

    Layer ``l`` maps its input to ``dims[l]`` (the last to 1); a layer listed in
    ``latent_in`` takes ``[previous, latent, point]`` (the previous layer is narrowed by the
    input size so the width stays ``dims[l - 1]``). Hidden layers: weight normalisation
    (optional), ReLU, dropout; output: tanh. The first layer's (and the skip layers') product
    with the per-image ``latent`` is computed once per image instead of once per point (the
    same function, fewer operations).

    Parameters
    ----------
    latent_size : int
        Image feature size (256).
    point_size : int
        Point feature size (6: ``[x, x_canonical]``).
    dims : tuple of int
        Hidden widths (512, 512, 512, 512).
    latent_in : tuple of int
        Layers re-fed with the input ((2,)).
    dropout : float
        Dropout probability after each hidden layer (0.2).
    weight_norm : bool
        Weight-normalise the hidden layers (True).
    """

    def __init__(self, latent_size: int, point_size: int, dims, latent_in=(2,),
                 dropout: float = 0.2, weight_norm: bool = True):
        super().__init__()
        self.latent_size, self.point_size = int(latent_size), int(point_size)
        self.latent_in = tuple(int(i) for i in latent_in)
        self.dropout = float(dropout)
        in_dim = self.latent_size + self.point_size
        dims = [int(d) for d in dims]
        self.n_hidden = len(dims)
        layers = []
        for layer in range(self.n_hidden + 1):
            width_in = in_dim if layer == 0 else dims[layer - 1]
            width_out = dims[layer] if layer < self.n_hidden else 1
            if layer + 1 in self.latent_in:
                width_out -= in_dim
            lin = nn.Linear(width_in, width_out)
            if layer == self.n_hidden:
                # Predictions start near 0, inside the loss clamp: with the default bias
                # (uniform +-1/sqrt(512) = +-0.044 network units) most start beyond the
                # 0.05 clamp, where the clamped L1 has no gradient, and training stalls.
                nn.init.zeros_(lin.bias)
                with torch.no_grad():
                    lin.weight.mul_(OUTPUT_INIT_SCALE)
            if weight_norm and layer < self.n_hidden:
                lin = nn.utils.parametrizations.weight_norm(lin)
            layers.append(lin)
        self.layers = nn.ModuleList(layers)

    def forward(self, latent, points):
        """SDF of each point.

        Parameters
        ----------
        latent : (B, latent_size) tensor
        points : (B, N, point_size) tensor

        Returns
        -------
        (B, N) tensor, in (-1, 1) (tanh), network units.
        """
        L = self.latent_size
        x = None
        for layer, lin in enumerate(self.layers):
            W, b = lin.weight, lin.bias
            if layer == 0:
                y = F.linear(points, W[:, L:]) + F.linear(latent, W[:, :L], b)[:, None]
            elif layer in self.latent_in:
                k = x.shape[-1]
                y = (F.linear(x, W[:, :k]) + F.linear(points, W[:, k + L:])
                     + F.linear(latent, W[:, k:k + L], b)[:, None])
            else:
                y = F.linear(x, W, b)
            if layer < self.n_hidden:
                y = F.relu(y)
                if self.dropout > 0:
                    y = F.dropout(y, self.dropout, self.training)
            x = y
        return torch.tanh(x[..., 0])


# ============================================================================ the model
@dataclasses.dataclass
class Encoding:
    """What the network computes once per image (batch axis B; the model's dtype).

    latent : (B, latent_size) image features of the SDF decoders
    mano_pose : (B, 3 + ncomps) predicted MANO pose: global axis-angle (radians, camera axes)
        then PCA coefficients (relative to the MANO mean)
    betas : (B, 10) predicted MANO shape
    hand_pose : (B, 45) radians, the articulation relative to the MANO mean (PCA decoded)
    full_pose : (B, 48) radians, absolute axis-angle pose (mean included)
    global_rotation : (B, 3, 3) R_0, the wrist's rotation (camera axes)
    joints_wrist : (B, 21, 3) metres, wrist frame (joint 0 at the origin), datasets' order
    vertices_wrist : (B, 778, 3) metres, wrist frame
    object_translation_wrist : (B, 3) metres, object centre minus wrist; None for model (c)
    """

    latent: torch.Tensor
    mano_pose: torch.Tensor
    betas: torch.Tensor
    hand_pose: torch.Tensor
    full_pose: torch.Tensor
    global_rotation: torch.Tensor
    joints_wrist: torch.Tensor
    vertices_wrist: torch.Tensor
    object_translation_wrist: torch.Tensor | None


class AlignSDF(nn.Module):
    """AlignSDF model (g) or its hand-only baseline (c).

    Parameters
    ----------
    config : TrainConfig
        Its model fields (``variant``, ``image_size``, ``latent_size``, ``decoder_*``,
        ``mano_ncomps``, ``mano_hidden``, ``heatmap_depth``, ``depth_range_m``,
        ``backbone_weights``) and a resolved ``scale_factor`` (S, not None).
    mano_model : ManoModel or None
        The right-hand MANO model; None gives zero MANO buffers for ``load_state_dict``.
    """

    def __init__(self, config, mano_model=None):
        super().__init__()
        if config.scale_factor is None:
            raise ConfigError("AlignSDF needs a resolved scale_factor (TrainConfig.resolved)")
        self.config = config
        self.variant = config.variant
        self.image_size = int(config.image_size)
        self.scale_factor = float(config.scale_factor)
        self.encoder = ImageEncoder(config.backbone_weights)
        self.latent = nn.Linear(RESNET18_CHANNELS, config.latent_size)
        self.hand_branch = HandBranch(RESNET18_CHANNELS, config.mano_hidden,
                                      config.mano_ncomps, mano_model)
        dec = dict(dims=config.decoder_dims, latent_in=config.decoder_latent_in,
                   dropout=config.decoder_dropout, weight_norm=config.decoder_weight_norm)
        self.hand_decoder = SDFDecoder(config.latent_size, 6, **dec)
        if self.variant == "g":
            self.object_branch = ObjectTranslationBranch(RESNET18_CHANNELS,
                                                         config.heatmap_depth,
                                                         config.depth_range_m)
            self.obj_decoder = SDFDecoder(config.latent_size, 6, **dec)
        else:
            self.object_branch = None
            self.obj_decoder = None

    @property
    def has_object(self) -> bool:
        """True for model (g) (object translation and object SDF)."""
        return self.obj_decoder is not None

    # ------------------------------------------------------------------ image
    def _network_input(self, image, intrinsics):
        """Resize to ``image_size`` (bilinear, antialiased) and adjust the intrinsics
        (pixel centres: ``u' = (u + 0.5) s - 0.5``)."""
        H, W = image.shape[-2:]
        s = self.image_size
        if (H, W) == (s, s):
            return image, intrinsics
        image = F.interpolate(image, size=(s, s), mode="bilinear", align_corners=False,
                              antialias=True)
        sx, sy = s / W, s / H
        scale = intrinsics.new_tensor([[sx, sx, sx], [sy, sy, sy], [1.0, 1.0, 1.0]])
        K = intrinsics * scale
        K = K.clone()
        K[:, 0, 2] += 0.5 * sx - 0.5
        K[:, 1, 2] += 0.5 * sy - 0.5
        return image, K

    def encode(self, image, camera_intrinsics, wrist_cam) -> Encoding:
        """Run the image encoder and the pose branches.

        Parameters
        ----------
        image : (B, 3, H, W) float tensor
            As the Dataset gives it (ImageNet-normalised RGB); resized to ``image_size``.
        camera_intrinsics : (B, 3, 3) float tensor, pixels, of ``image``
        wrist_cam : (B, 3) float tensor, metres: the wrist in the camera frame (the object
            branch's depth reference and back-projection; the Dataset's ``wrist_cam``)

        Returns
        -------
        Encoding
        """
        dev = self.latent.weight.device
        image = image.to(dev, torch.float32)
        K = camera_intrinsics.to(dev, torch.float32)
        x, K = self._network_input(image, K)
        feat = self.encoder(x)
        pooled = feat.mean((2, 3))
        pose, betas, mano = self.hand_branch(pooled)
        wrist = mano.joints[:, :1]
        t = None
        if self.object_branch is not None:
            t = self.object_branch(feat, K, wrist_cam.to(dev, torch.float32), x.shape[-2:])
        return Encoding(latent=self.latent(pooled), mano_pose=pose, betas=betas,
                        hand_pose=mano.hand_pose, full_pose=mano.full_pose,
                        global_rotation=mano.global_rotation,
                        joints_wrist=mano.joints - wrist, vertices_wrist=mano.vertices - wrist,
                        object_translation_wrist=t)

    # ------------------------------------------------------------------ SDFs
    def hand_sdf(self, enc: Encoding, points):
        """Hand SDF at ``points`` (B, N, 3) network units -> (B, N) network units.

        The decoder sees ``[x, R_0^T x]``: the points and the points with the predicted
        wrist rotation removed (the hand's canonical frame; the wrist is the origin)."""
        canonical = torch.matmul(points, enc.global_rotation)  # rows: (R_0^T x)^T = x^T R_0
        return self.hand_decoder(enc.latent, torch.cat([points, canonical], -1))

    def obj_sdf(self, enc: Encoding, points):
        """Object SDF at ``points`` (B, N, 3) network units -> (B, N) network units (model g).

        The decoder sees ``[x, x - t_o]``, ``t_o`` the predicted object translation in
        network units (``t_wrist * S / 2``)."""
        if self.obj_decoder is None:
            raise ConfigError("model (c) has no object SDF decoder")
        t = enc.object_translation_wrist * (self.scale_factor / 2.0)
        return self.obj_decoder(enc.latent, torch.cat([points, points - t[:, None]], -1))

    def forward(self, batch: dict, all_points: bool = False) -> dict:
        """Training forward pass on a collated Dataset batch.

        Parameters
        ----------
        batch : dict
            ``image``, ``camera_intrinsics``, ``wrist_cam``, ``hand_points`` (B, Nh, 5),
            ``obj_points`` (B, No, 5) (network units) as :class:`HandObjectSDFDataset` gives.
        all_points : bool
            False: the hand SDF at the hand points, the object SDF at the object points.
            True: both SDFs at all points (hand points then object points).

        Returns
        -------
        dict
            ``encoding`` (:class:`Encoding`), ``hand_sdf`` (B, Nh) or (B, Nh + No),
            ``obj_sdf`` (B, No) or (B, Nh + No) (None for model c).
        """
        dev = self.latent.weight.device
        enc = self.encode(batch["image"], batch["camera_intrinsics"], batch["wrist_cam"])
        hp = batch["hand_points"][..., :3].to(dev, torch.float32)
        op = batch["obj_points"][..., :3].to(dev, torch.float32)
        if all_points:
            both = torch.cat([hp, op], 1)
            hp = op = both
        out = {"encoding": enc, "hand_sdf": self.hand_sdf(enc, hp), "obj_sdf": None}
        if self.has_object:
            out["obj_sdf"] = self.obj_sdf(enc, op)
        return out

    def sdf_field(self, batch: dict, chunk: int = 65536) -> SDFField:
        """The SDF of each image of a batch, as a function of query points.

        ``field = model.sdf_field(batch)`` runs the image encoder and the pose branches once
        (no gradients); ``hand_sdf, obj_sdf = field(points)`` then evaluates the decoders.
        Call ``model.eval()`` first (:func:`sdfprep.train.load_run` returns the model in
        eval mode): in training mode dropout and batch statistics apply.

        Parameters
        ----------
        batch : dict
            A collated :class:`HandObjectSDFDataset` batch; only ``image`` (B, 3, H, W),
            ``camera_intrinsics`` (B, 3, 3) and ``wrist_cam`` (B, 3) are used (a single
            item's unbatched tensors are accepted too: B = 1).
        chunk : int
            Points per image evaluated at once (memory bound).

        Returns
        -------
        SDFField
            Callable: ``field(points) -> (hand_sdf, obj_sdf)``, ``points`` (B, N, 3) (or
            (N, 3) when B == 1) in network units, the normalised wrist frame
            (``xyz_net = p_wrist * S / 2``: origin at the wrist, camera axes); returns two
            (B, N) (or (N,)) float32 arrays in network units (negative inside), of the same
            kind as ``points`` (numpy in, numpy out; a tensor in, tensors on the model's
            device out); ``obj_sdf`` is None for model (c). Also holds the predicted
            ``joints_wrist`` (B, 21, 3), ``vertices_wrist`` (B, 778, 3),
            ``object_translation_wrist`` (B, 3) or None (metres, wrist frame, numpy float32),
            ``scale_factor`` (S) and ``encoding``.
        """
        image = batch["image"]
        K = batch["camera_intrinsics"]
        wrist = batch["wrist_cam"]
        if image.ndim == 3:
            image, K, wrist = image[None], K[None], wrist[None]
        with torch.no_grad():
            enc = self.encode(torch.as_tensor(image), torch.as_tensor(K), torch.as_tensor(wrist))
        return SDFField(self, enc, chunk)


class SDFField:
    """``(hand_sdf, obj_sdf) = field(points)``: see :meth:`AlignSDF.sdf_field`.

    Attributes
    ----------
    joints_wrist : (B, 21, 3) float32 numpy, metres, wrist frame (predicted MANO joints)
    vertices_wrist : (B, 778, 3) float32 numpy, metres, wrist frame (predicted MANO mesh)
    object_translation_wrist : (B, 3) float32 numpy, metres, or None (model c)
    scale_factor : float, S (network units = metres * S / 2)
    encoding : Encoding (tensors on the model's device)
    """

    def __init__(self, model: AlignSDF, enc: Encoding, chunk: int = 65536):
        self.model = model
        self.encoding = enc
        self.chunk = max(int(chunk), 1)
        self.scale_factor = model.scale_factor
        self.batch_size = int(enc.latent.shape[0])
        self.joints_wrist = enc.joints_wrist.detach().cpu().numpy().astype(np.float32)
        self.vertices_wrist = enc.vertices_wrist.detach().cpu().numpy().astype(np.float32)
        t = enc.object_translation_wrist
        self.object_translation_wrist = (None if t is None else
                                         t.detach().cpu().numpy().astype(np.float32))

    def __call__(self, points):
        """Hand and object SDF (network units) at ``points`` (B, N, 3) or (N, 3) (B = 1),
        network units, wrist frame. Returns ``(hand_sdf, obj_sdf)``, each (B, N) or (N,),
        float32, numpy for numpy input, tensors (model's device) for tensor input;
        ``obj_sdf`` is None for model (c)."""
        is_numpy = not isinstance(points, torch.Tensor)
        dev = self.model.latent.weight.device
        p = torch.as_tensor(np.asarray(points, np.float32) if is_numpy else points)
        p = p.to(dev, torch.float32)
        single = p.ndim == 2
        if single:
            p = p[None]
        if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] != self.batch_size:
            raise ValueError(f"points must be (B={self.batch_size}, N, 3)"
                             f"{' or (N, 3)' if self.batch_size == 1 else ''}, got "
                             f"{tuple(np.shape(points))}")
        hand, obj = [], []
        with torch.no_grad():
            for s in range(0, p.shape[1], self.chunk):
                q = p[:, s:s + self.chunk]
                hand.append(self.model.hand_sdf(self.encoding, q))
                if self.model.has_object:
                    obj.append(self.model.obj_sdf(self.encoding, q))
        if p.shape[1] == 0:
            hand = [p.new_zeros(p.shape[0], 0)]
            obj = [p.new_zeros(p.shape[0], 0)] if self.model.has_object else []
        h = torch.cat(hand, 1)
        o = torch.cat(obj, 1) if self.model.has_object else None
        if single:
            h = h[0]
            o = None if o is None else o[0]
        if is_numpy:
            return h.cpu().numpy(), (None if o is None else o.cpu().numpy())
        return h, o


__all__ = ["AlignSDF", "Encoding", "SDFField", "SDFDecoder", "HandBranch",
           "ObjectTranslationBranch", "ImageEncoder", "soft_argmax_3d",
           "heatmap_to_translation"]
