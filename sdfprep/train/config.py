"""``TrainConfig``: every setting of a training run (model, losses, optimiser, data, run).

Defaults follow the AlignSDF paper (ECCV 2022) and its public configuration
``experiments/obman/80k_1e2d_mlp5.json`` (zerchen/AlignSDF): ResNet-18, 256 x 256 images,
256-d image features, SDF decoders of five fully connected layers (512, 512 - 262, 512, 512,
1, the input re-injected before the third, weight normalisation and dropout 0.2 on the
hidden layers, tanh output), 15 MANO PCA components, a 64^3 volumetric heatmap; loss weights
0.5 (hand and object SDF, joints, translation), 5e-7 (shape), 5e-5 (pose); Adam, batch 256,
learning rate 1e-4 halved every 600 epochs for 1600 epochs on ObMan (300 / 800 on DexYCB).

Settings that depend on the dataset are ``None`` or ``"auto"`` until
:meth:`TrainConfig.resolved` fills them from the build (:class:`HandObjectSDFDataset`'s
dataset name and scale factor); a run stores the resolved values in ``config.json``.

No torch here: the config can be read, validated and hashed without it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path

from .._records import read_json, show
from .._yaml import YamlLimits, load_bounded_yaml
from ..errors import ConfigError

#: Per dataset: (epochs, learning-rate interval in epochs, first epoch (0-based) of the SDF
#: losses on all points): the paper's schedules and AlignSDF's ``AdditionalLossStart - 1``.
DATASET_SCHEDULES = {"obman": (1600, 600, 1200), "dexycb": (800, 300, 600)}
#: Loss-weight names (the ``<name>_weight`` fields), as ``--weight NAME=VALUE`` takes them.
LOSS_NAMES = ("hand_sdf", "obj_sdf", "joints", "shape_reg", "pose_reg", "translation")
#: Fields that may change when a run is resumed (they do not change what is computed, or,
#: for ``epochs``, only how long it runs).
RUNTIME_FIELDS = ("epochs", "device", "workers", "snapshot_every", "mano_root",
                  "backbone_weights")
#: Largest config file read (bytes): a config is a few hundred bytes.
MAX_CONFIG_BYTES = 1 << 20
#: What a YAML config may hold, checked on the parser's events before any value is built (a
#: 494-byte alias bomb otherwise builds a value whose repr, in a validation message, runs for
#: gigabytes). A config has ~40 settings and three short lists, nests two deep, has no
#: aliases; its longest scalars are paths (PATH_MAX is 4096).
CONFIG_YAML_LIMITS = YamlLimits(max_bytes=MAX_CONFIG_BYTES, max_aliases=64, max_nodes=10_000,
                                max_depth=8, max_scalar_chars=4096)
#: Nesting depth of a JSON config (``json.loads`` recurses once per level).
CONFIG_JSON_MAX_DEPTH = 8
#: Characters of a value quoted in a validation message.
MESSAGE_VALUE_CHARS = 80


def shown(value) -> str:
    """``repr(value)`` bounded in cost and to :data:`MESSAGE_VALUE_CHARS` characters, for
    messages about values read from a file."""
    return show(value, MESSAGE_VALUE_CHARS)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of a training run (:func:`sdfprep.train.trainer.train`).

    Model
    -----
    variant : {"g", "c"}
        The paper's full model (g): ResNet-18, MANO branch, object-translation branch, hand
        and object SDF decoders on pose-aligned points; or its hand-only baseline (c): the
        MANO branch and the hand SDF decoder only.
    mano_root : str or None
        MANO right-hand model (a folder with ``MANO_RIGHT.pkl`` / ``.npz``, or the file),
        needed to start a run (not to resume or load one: the model arrays are saved in the
        checkpoints).
    backbone_weights : str or None
        A ResNet-18 state dict file (e.g. torchvision's ImageNet weights, downloaded by
        you) loaded into the image encoder; None = random initialisation. Nothing is ever
        downloaded.
    image_size : int
        Side of the square network input, pixels (images are resized to it, intrinsics
        adjusted). Paper: 256.
    latent_size : int
        Image feature size fed to the SDF decoders (256).
    decoder_dims : tuple of int
        Widths of the decoders' hidden layers (512, 512, 512, 512).
    decoder_latent_in : tuple of int
        Hidden layers whose input is concatenated with the decoder input (DeepSDF; (2,)).
    decoder_dropout : float
        Dropout probability after every hidden layer (0.2).
    decoder_weight_norm : bool
        Weight normalisation of the hidden layers (True).
    mano_ncomps : int
        MANO PCA components regressed (15).
    mano_hidden : tuple of int
        Widths of the MANO regressor's hidden layers (512, 512).
    heatmap_depth : int
        Depth bins of the object-centre heatmap (64; its 2D size is the image size / 4).
    depth_range_m : float
        Half-range of the heatmap's depth axis around the wrist depth, metres (0.28).
    scale_factor : float or None
        Dataset scale factor S (network units = metres * S / 2); None = the build's.

    Losses (each term is multiplied by its ``*_weight``)
    ------
    hand_sdf_weight, obj_sdf_weight : float
        Clamped L1 of the SDFs, network units (0.5 each).
    joints_weight : float
        Mean squared error of the 21 wrist-relative joints, metres^2 (0.5).
    shape_reg_weight : float
        Mean square of the predicted betas (5e-7).
    pose_reg_weight : float
        Mean square of the predicted articulation relative to the MANO mean (5e-5).
    translation_weight : float
        Mean squared error of the wrist-relative object translation, metres^2 (0.5).
    clamp : float
        SDF clamp, network units (0.05).
    all_points_from_epoch : int, "auto" or None
        From this (0-based) epoch on, each SDF loss uses the points of both meshes' blocks
        (AlignSDF's ``AdditionalLossStart - 1``: "auto" = 1200 ObMan, 600 DexYCB); before
        it, and always with None, the hand loss uses the hand blocks and the object loss the
        object blocks.

    Optimisation
    ------------
    epochs : int or None
        Total epochs (None: 1600 ObMan, 800 DexYCB).
    batch_size : int
        Samples per step (256).
    lr : float
        Initial Adam learning rate (1e-4).
    lr_interval : int or None
        Epochs between learning-rate decays (None: 600 ObMan, 300 DexYCB).
    lr_factor : float
        Decay factor (0.5).

    Data
    ----
    n_pos, n_neg : int
        Points per block drawn per sample (500 + 500 per mesh).
    augment : bool
        The paper's random in-plane rotation.
    rotation_deg : float or None
        Its half-range (None: 45 ObMan, 15 DexYCB).
    far_filter : float or None
        The Dataset's far-point filter (2.0 normalised units).
    limit : int or None
        Train on the first ``limit`` kept samples only (manifest order).
    resample : bool
        New point windows and augmentation angles every epoch (the Dataset's draws of that
        epoch); False reuses epoch 0's draws every epoch: a fixed set of points, for
        over-fitting checks.

    Run
    ---
    seed : int
        Seed of the initialisation, the data draws and order, dropout.
    device : {"cpu", "cuda"}
    workers : int
        DataLoader worker processes (0: load in the main process).
    snapshot_every : int or None
        Also keep ``checkpoints/epoch-NNNNN.pt`` every this many epochs (AlignSDF: 500).
    """

    variant: str = "g"
    mano_root: str | None = None
    backbone_weights: str | None = None
    image_size: int = 256
    latent_size: int = 256
    decoder_dims: tuple = (512, 512, 512, 512)
    decoder_latent_in: tuple = (2,)
    decoder_dropout: float = 0.2
    decoder_weight_norm: bool = True
    mano_ncomps: int = 15
    mano_hidden: tuple = (512, 512)
    heatmap_depth: int = 64
    depth_range_m: float = 0.28
    scale_factor: float | None = None

    hand_sdf_weight: float = 0.5
    obj_sdf_weight: float = 0.5
    joints_weight: float = 0.5
    shape_reg_weight: float = 5e-7
    pose_reg_weight: float = 5e-5
    translation_weight: float = 0.5
    clamp: float = 0.05
    all_points_from_epoch: int | str | None = "auto"

    epochs: int | None = None
    batch_size: int = 256
    lr: float = 1e-4
    lr_interval: int | None = None
    lr_factor: float = 0.5

    n_pos: int = 500
    n_neg: int = 500
    augment: bool = True
    rotation_deg: float | None = None
    far_filter: float | None = 2.0
    limit: int | None = None
    resample: bool = True

    seed: int = 0
    device: str = "cpu"
    workers: int = 4
    snapshot_every: int | None = 500

    def __post_init__(self):
        for name in ("decoder_dims", "decoder_latent_in", "mano_hidden"):
            v = getattr(self, name)
            if isinstance(v, (list, tuple)):
                object.__setattr__(self, name, tuple(v))
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid field."""
        def bad(name, why):
            raise ConfigError(f"train config: {name} = {shown(getattr(self, name))}: {why}")

        def integer(name, lo, none_ok=False):
            v = getattr(self, name)
            if v is None and none_ok:
                return
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                bad(name, f"must be an integer >= {lo}" + (" or null" if none_ok else ""))

        def number(name, lo=0.0, strict=False, none_ok=False, hi=None):
            v = getattr(self, name)
            if v is None and none_ok:
                return
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(name, "must be a finite number" + (" or null" if none_ok else ""))
            if v < lo or (strict and v == lo) or (hi is not None and v > hi):
                bad(name, f"must be {'>' if strict else '>='} {lo}"
                    + (f" and <= {hi}" if hi is not None else ""))

        if self.variant not in ("g", "c"):
            bad("variant", "must be 'g' (the full model) or 'c' (hand only)")
        if self.device not in ("cpu", "cuda"):
            bad("device", "must be 'cpu' or 'cuda'")
        for name in ("mano_root", "backbone_weights"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, str):
                bad(name, "must be a path (string) or null")
        integer("image_size", 32)
        integer("latent_size", 1)
        integer("mano_ncomps", 1)
        if self.mano_ncomps > 45:
            bad("mano_ncomps", "MANO has 45 PCA components")
        integer("heatmap_depth", 2)
        integer("batch_size", 1)
        integer("n_pos", 1)
        integer("n_neg", 1)
        integer("seed", 0)
        integer("workers", 0)
        integer("epochs", 1, none_ok=True)
        integer("lr_interval", 1, none_ok=True)
        integer("limit", 1, none_ok=True)
        integer("snapshot_every", 1, none_ok=True)
        for name in ("decoder_dims", "mano_hidden"):
            v = getattr(self, name)
            if not v or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 1
                                for d in v):
                bad(name, "must be a non-empty list of positive integers")
        li = self.decoder_latent_in
        if not all(isinstance(i, int) and not isinstance(i, bool)
                   and 1 <= i <= len(self.decoder_dims) for i in li):
            bad("decoder_latent_in", f"indices must be in 1..{len(self.decoder_dims)}")
        for i in li:
            if self.decoder_dims[i - 1] <= self.latent_size + 6:
                bad("decoder_dims", f"layer {i - 1} feeds a skip connection and must be wider "
                    f"than latent_size + 6 = {self.latent_size + 6}")
        number("decoder_dropout", 0.0, hi=0.99)
        if not isinstance(self.decoder_weight_norm, bool):
            bad("decoder_weight_norm", "must be true or false")
        for name in ("augment", "resample"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "must be true or false")
        number("depth_range_m", 0.0, strict=True)
        number("scale_factor", 0.0, strict=True, none_ok=True)
        for name in LOSS_NAMES:
            number(f"{name}_weight", 0.0)
        number("clamp", 0.0, strict=True)
        number("lr", 0.0, strict=True)
        number("lr_factor", 0.0, strict=True, hi=1.0)
        number("rotation_deg", 0.0, none_ok=True, hi=180.0)
        number("far_filter", 0.0, strict=True, none_ok=True)
        a = self.all_points_from_epoch
        if not (a is None or a == "auto" or (isinstance(a, int) and not isinstance(a, bool)
                                              and a >= 0)):
            bad("all_points_from_epoch", "must be an integer >= 0, 'auto' or null")

    # ------------------------------------------------------------------ derived
    def resolved(self, dataset: str, scale_factor: float) -> TrainConfig:
        """A copy with the dataset-dependent settings filled in.

        Parameters
        ----------
        dataset : str
            The build's dataset name (``"obman"``, ``"dexycb"``; others use ObMan's values).
        scale_factor : float
            The build's scale factor S, used when ``scale_factor`` is None.
        """
        epochs, interval, all_from = DATASET_SCHEDULES.get(dataset, DATASET_SCHEDULES["obman"])
        rot = {"dexycb": 15.0}.get(dataset, 45.0)
        return dataclasses.replace(
            self,
            epochs=self.epochs if self.epochs is not None else epochs,
            lr_interval=self.lr_interval if self.lr_interval is not None else interval,
            all_points_from_epoch=(all_from if self.all_points_from_epoch == "auto"
                                   else self.all_points_from_epoch),
            rotation_deg=self.rotation_deg if self.rotation_deg is not None else rot,
            scale_factor=float(self.scale_factor if self.scale_factor is not None
                               else scale_factor))

    def loss_weights(self) -> dict:
        """``{name: weight}`` for :data:`LOSS_NAMES`."""
        return {n: float(getattr(self, f"{n}_weight")) for n in LOSS_NAMES}

    def to_dict(self) -> dict:
        """Plain JSON-able dict (tuples as lists)."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    def identity_hash(self) -> str:
        """sha256 of the settings that change what a run computes (all but
        :data:`RUNTIME_FIELDS`): a run resumes only under the same hash."""
        d = {k: v for k, v in self.to_dict().items() if k not in RUNTIME_FIELDS}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "train config") -> TrainConfig:
        """Build from a dict, refusing unknown keys (ConfigError naming them)."""
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: expected a mapping of settings, found "
                              f"{type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted({k if isinstance(k, str) else shown(k) for k in d} - names)
        if unknown:
            raise ConfigError(f"{source}: unknown setting(s) {shown(unknown)} (known: "
                              f"{sorted(names)})")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ConfigError(f"{source}: {str(exc)[:200]}") from None

    def replace(self, **changes) -> TrainConfig:
        """A validated copy with ``changes`` (unknown names: ConfigError)."""
        return type(self).from_dict({**self.to_dict(), **changes})


def _yaml_loader():
    """PyYAML's SafeLoader, also reading ``5e-7`` and ``1e4`` as floats (YAML 1.2; YAML 1.1
    wants a dot, ``5.0e-7``, and PyYAML reads ``5e-7`` as a string)."""
    import re

    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"""),
        list("-+0123456789."))
    return Loader


def load_config_file(path) -> dict:
    """Settings from a JSON (``.json``) or YAML (``.yaml``, ``.yml``) file, as a dict.

    Both are read bounded: at most :data:`MAX_CONFIG_BYTES`; a YAML file within
    :data:`CONFIG_YAML_LIMITS` (aliases, nodes with aliases followed, depth, scalar length,
    checked on the parser's events before anything is built); JSON through
    :func:`sdfprep._records.read_json`, nested at most :data:`CONFIG_JSON_MAX_DEPTH` deep
    (checked before parsing, without recursion).

    Raises
    ------
    ConfigError
        Missing, too large, beyond those limits, unparsable, or not a mapping; naming the file.
    """
    p = Path(os.fspath(path))
    if p.suffix.lower() in (".yaml", ".yml"):
        d = load_bounded_yaml(p, "config file", CONFIG_YAML_LIMITS, loader=_yaml_loader(),
                              kind="train config", error=ConfigError)
    else:
        d = read_json(p, "config file", limit=MAX_CONFIG_BYTES, max_depth=CONFIG_JSON_MAX_DEPTH,
                      error=ConfigError)
    if d is None:
        d = {}
    if not isinstance(d, dict):
        raise ConfigError(f"{p}: a config file holds a mapping of settings, found "
                          f"{type(d).__name__}")
    return d


__all__ = ["TrainConfig", "load_config_file", "shown", "LOSS_NAMES", "DATASET_SCHEDULES",
           "RUNTIME_FIELDS"]
