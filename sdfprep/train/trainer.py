"""The training loop: :func:`train` (resumable, seeded) and :func:`load_run`.

A run directory::

    RUN/config.json              the resolved TrainConfig, the build, the config's identity hash
    RUN/checkpoints/latest.pt    model, optimiser, scheduler, torch RNG states, epoch, history
                                 (written under a unique temporary name, then renamed)
    RUN/checkpoints/epoch-NNNNN.pt   snapshots every ``snapshot_every`` epochs (weights only)
    RUN/metrics.jsonl            one JSON line per finished epoch (mean losses, lr, speed)
    RUN/loss_curve.png           the loss curves, redrawn at every checkpoint

Determinism: the model is initialised from ``seed``; an epoch's sample order is a pure
function of ``(seed, epoch)`` and each item of ``(seed, epoch, index)`` (the Dataset's draws),
so DataLoader workers change nothing; dropout draws from torch's global generator, whose
state is checkpointed. Rerunning the same command after a kill resumes from the last
checkpoint and ends with the same weights as an uninterrupted run (tested on the CPU, with
the same torch thread count: reductions split over another number of threads round
differently; CUDA kernels may not be bitwise deterministic).

The library never prints: it logs to ``logging.getLogger(__name__)`` and reports steps to an
optional ``progress`` callable (the CLI draws a tqdm bar with it).
"""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from .. import __version__
from .._files import Target, atomic_write, atomic_write_json, is_empty_dir
from .._optional import require
from .._records import field as typed
from .._records import read_json, show
from ..errors import ConfigError, TrainingError
from ._torchfile import check_torch_file
from .config import TrainConfig
from .losses import TERMS, alignsdf_losses

torch = require("torch")

log = logging.getLogger(__name__)

RUN_FORMAT = "sdfprep-train-run"
CHECKPOINT_FORMAT = "sdfprep-train-checkpoint"
FORMAT_VERSION = 1
#: What ``overwrite=True`` deletes from a run directory (nothing else is touched).
RUN_FILES = ("config.json", "metrics.jsonl", "loss_curve.png")
RUN_DIRS = ("checkpoints",)
#: Largest run ``config.json`` read back (bytes): the build may be a list of shard files.
RUN_CONFIG_MAX_BYTES = 16 << 20
#: Metrics of each epoch (besides the loss terms) in metrics.jsonl and the history.
_STEP_KEYS = ("total", "sdf") + TERMS


@dataclasses.dataclass
class TrainResult:
    """What :func:`train` did.

    run_dir : Path
    epochs_done : int, epochs finished and checkpointed (all of them when ``finished``)
    epochs : int, the run's total
    resumed_from : int, epochs already done when this call started (0: a fresh run)
    finished : bool, all epochs are done
    history : list of dict, one per finished epoch (the lines of metrics.jsonl)
    config : TrainConfig, resolved
    """

    run_dir: Path
    epochs_done: int
    epochs: int
    resumed_from: int
    finished: bool
    history: list
    config: TrainConfig


class _EpochOrder(torch.utils.data.Sampler):
    """Yields ``(draw_epoch, index)``: a permutation of ``range(n)`` that is a pure function
    of ``(seed, epoch)``; ``draw_epoch`` (whose Dataset draws the item uses) is the epoch, or
    0 every epoch when not ``resample``."""

    def __init__(self, n: int, seed: int, resample: bool = True):
        self.n, self.seed, self.epoch = int(n), int(seed), 0
        self.resample = bool(resample)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def order(self, epoch: int) -> np.ndarray:
        """The epoch's sample order, (n,) int64."""
        return np.random.default_rng([self.seed, int(epoch), 0x7A1]).permutation(self.n)

    def __iter__(self):
        e = self.epoch
        d = e if self.resample else 0
        return ((d, int(i)) for i in self.order(e))

    def __len__(self) -> int:
        return self.n


# ============================================================================ run directory
def _source_key(build):
    """The build directory (or shard files) as absolute path strings."""
    if isinstance(build, (str, os.PathLike)):
        return str(Path(os.fspath(build)).resolve())
    return [str(Path(os.fspath(b)).resolve()) for b in build]


def _run_meta(cfg: TrainConfig, build, dataset) -> dict:
    return {"format": RUN_FORMAT, "format_version": FORMAT_VERSION,
            "sdfprep_version": __version__, "build": _source_key(build),
            "dataset": dataset.dataset_name, "samples": len(dataset),
            "identity_hash": cfg.identity_hash(), "config": cfg.to_dict()}


def _read_json(path: Path, what: str) -> dict:
    """A run's JSON record (``config.json``) through the bounded reader (at most
    :data:`RUN_CONFIG_MAX_BYTES`, UTF-8, nested at most 32 deep, no duplicate keys, no
    NaN), checked: an object whose ``format`` is a string and ``build`` a path string or a
    list of them. ConfigError naming the file and field otherwise."""
    d = read_json(path, what, limit=RUN_CONFIG_MAX_BYTES, constants=False, error=ConfigError)
    if not isinstance(d, dict):
        raise ConfigError(f"{path}: {what} is not a JSON object")
    where = str(path)
    typed(d, "format", str, where=where, error=ConfigError, default=None, none=True)
    typed(d, "identity_hash", str, where=where, error=ConfigError, default=None, none=True)
    typed(d, "config", dict, where=where, error=ConfigError, default=None, none=True)
    build = d.get("build")
    if not (build is None or isinstance(build, str)
            or (isinstance(build, list) and all(isinstance(b, str) for b in build))):
        raise ConfigError(f"{where}: field 'build' must be a path or a list of paths, not "
                          f"{show(build)}")
    return d


def _prepare_run_dir(run: Path, meta: dict, overwrite: bool) -> bool:
    """Create or check the run directory; True when it holds a run to resume."""
    cfg_path = run / "config.json"
    if cfg_path.exists():
        old = _read_json(cfg_path, "run config")
        if old.get("format") != RUN_FORMAT:
            raise ConfigError(f"{cfg_path}: not an sdfprep training run")
        same = (old.get("identity_hash") == meta["identity_hash"]
                and old.get("build") == meta["build"])
        if not same and not overwrite:
            what = ("build" if old.get("build") != meta["build"] else "configuration")
            raise ConfigError(f"{run}: this run was started with a different {what} "
                              f"({old.get('build')}); resume it with the same settings, or "
                              "pass --overwrite to start again, or choose another --out")
        if same and not overwrite:
            return (run / "checkpoints" / "latest.pt").exists()
    elif not is_empty_dir(run):
        raise ConfigError(f"{run}: directory is not empty and holds no training run "
                          "(config.json); choose an empty or new --out")
    if overwrite:
        for name in RUN_FILES:
            (run / name).unlink(missing_ok=True)
        for name in RUN_DIRS:
            shutil.rmtree(run / name, ignore_errors=True)
    return False


def _torch_save_bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _load_checkpoint(path: Path, device) -> dict:
    check_torch_file(path, "checkpoint", TrainingError)
    try:
        ck = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise TrainingError(f"{path}: checkpoint does not exist") from None
    except Exception as exc:  # truncated, corrupt, or holding objects weights_only refuses
        raise TrainingError(f"{path}: unreadable checkpoint ({exc})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise TrainingError(f"{path}: not an sdfprep training checkpoint")
    if ck.get("format_version") != FORMAT_VERSION:
        raise TrainingError(f"{path}: checkpoint format version {ck.get('format_version')}, "
                            f"this sdfprep reads {FORMAT_VERSION}")
    return ck


def _write_metrics(run: Path, history: list) -> None:
    text = "".join(json.dumps(h, sort_keys=True) + "\n" for h in history)
    atomic_write(run / "metrics.jsonl", text.encode("utf-8"), root=run)


def _append_metrics(run: Path, entry: dict) -> None:
    # appended in place (a link or hard link there is refused, never written through)
    Target(run).append_text("metrics.jsonl", json.dumps(entry, sort_keys=True) + "\n")


def plot_loss_curve(history: list, path) -> None:
    """Write the loss curves of ``history`` (metrics.jsonl entries) as a PNG (Agg backend,
    no pyplot state), atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    epochs = [h["epoch"] + 1 for h in history]
    for key, label in (("total", "total (weighted)"), ("sdf", "SDF (weighted)"),
                       ("hand_sdf", "hand SDF L1"), ("obj_sdf", "object SDF L1"),
                       ("joints", "joints MSE (m$^2$)"),
                       ("translation", "translation MSE (m$^2$)")):
        ys = [h.get(key) for h in history]
        if any(y is not None and y > 0 for y in ys):
            ax.plot(epochs, [np.nan if y is None or y <= 0 else y for y in ys], label=label,
                    lw=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("mean loss per sample")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write(path, buf.getvalue())


# ============================================================================ model set-up
def _device(cfg: TrainConfig):
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but torch sees no CUDA device "
                          f"(torch {torch.__version__}); use device 'cpu'")
    return torch.device(cfg.device)


def _build_model(cfg: TrainConfig, mano_model, device):
    from .models import AlignSDF

    return AlignSDF(cfg, mano_model).to(device)


def _load_mano_for(cfg: TrainConfig):
    from ..mano import load_mano

    if cfg.mano_root is None:
        raise ConfigError("a new training run needs the MANO right-hand model: set mano_root "
                          "(--mano-root) to MANO_RIGHT.pkl or its folder")
    return load_mano(cfg.mano_root, side="right")


def make_optimizer(model, lr: float):
    """Adam (the paper's optimiser); the fused kernel where torch has one (3x faster on the
    CPU, the same update up to rounding; a run keeps one kind, it is in its checkpoints)."""
    try:
        return torch.optim.Adam(model.parameters(), lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # no fused kernel for this device/dtype
        return torch.optim.Adam(model.parameters(), lr=lr)


def _rng_state(device) -> dict:
    st = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(st: dict, device, path) -> None:
    """Restore the RNG states :func:`_resume_state` checked the types of; a state torch
    refuses (a tensor of the wrong size) is a TrainingError naming the checkpoint."""
    try:
        torch.set_rng_state(st["torch"].cpu())
        if device.type == "cuda" and "cuda" in st:
            torch.cuda.set_rng_state_all([s.cpu() for s in st["cuda"]])
    except (RuntimeError, ValueError, TypeError) as exc:
        raise TrainingError(f"{path}: field 'rng' is not a torch RNG state "
                            f"({show(str(exc), 120)})") from None


def _is_byte_state(t) -> bool:
    return isinstance(t, torch.Tensor) and t.dtype == torch.uint8 and t.dim() == 1


def _resume_state(ck: dict, path) -> tuple[list, int]:
    """The checked resume fields of a training checkpoint: ``(history, epoch)``.

    ``epoch`` (epochs done) must be an integer in ``[0, config.epochs]`` of the config the
    checkpoint was saved with, and equal to the length of ``history``, a list of one metrics
    object per finished epoch (``epoch`` 0, 1, ..., numbers or null elsewhere); ``rng`` an
    object holding the torch generator state (a 1-D uint8 tensor; ``cuda``, when present,
    a list of them); ``model``, ``optimizer`` and ``scheduler`` objects. So a checkpoint
    edited to claim 10**12 epochs is refused instead of reporting the run finished.

    Raises
    ------
    TrainingError
        Naming the checkpoint and the field.
    """
    where = str(path)
    for name in ("model", "optimizer", "scheduler", "config"):
        if not isinstance(ck.get(name), dict):
            raise TrainingError(f"{where}: field {name!r} is missing or not a mapping "
                                f"({show(type(ck.get(name)).__name__)})")
    epochs = typed(ck["config"], "epochs", int, where=f"{where}: config", min=1,
                   error=TrainingError)
    epoch = typed(ck, "epoch", int, where=where, min=0, max=epochs, error=TrainingError)
    history = ck.get("history")
    if not isinstance(history, list) or len(history) != epoch:
        raise TrainingError(f"{where}: field 'history' must list the {epoch} finished epochs, "
                            f"found {show(history)}")
    for i, h in enumerate(history):
        if not (isinstance(h, dict) and h.get("epoch") == i and not isinstance(h["epoch"], bool)
                and all(isinstance(k, str) and (v is None or isinstance(v, (int, float, str)))
                        for k, v in h.items())):
            raise TrainingError(f"{where}: history[{i}] is not the metrics of epoch {i} "
                                f"({show(h)})")
    rng = ck.get("rng")
    if not (isinstance(rng, dict) and _is_byte_state(rng.get("torch"))
            and (("cuda" not in rng) or (isinstance(rng["cuda"], list)
                                         and all(_is_byte_state(t) for t in rng["cuda"])))):
        raise TrainingError(f"{where}: field 'rng' is missing or not a torch RNG state "
                            f"({show(rng)})")
    return list(history), epoch


# ============================================================================ the loop
def train(build, run_dir, config: TrainConfig | None = None, *, progress=None,
          stop_after_epoch: int | None = None, overwrite: bool = False,
          checkpoint_every: int = 1) -> TrainResult:
    """Train AlignSDF (model g or c) on an sdfprep build, or resume a run.

    Parameters
    ----------
    build : path or sequence of paths
        An sdfprep build output directory, or shard files (what
        :class:`HandObjectSDFDataset` accepts; shard files need ``config.scale_factor``
        unless their build's ``scale_factors.json`` is two levels up).
    run_dir : path
        The run directory (created). If it holds a run with the same build and the same
        identity hash (:meth:`TrainConfig.identity_hash`), training resumes from its
        ``checkpoints/latest.pt``; ``epochs``, ``device``, ``workers``, ``snapshot_every``
        may differ.
    config : TrainConfig, optional
        Default ``TrainConfig()``; dataset-dependent values are resolved from the build.
    progress : callable, optional
        Called after every step with a dict: ``epoch`` (0-based), ``epochs``, ``step``
        (1-based within the epoch), ``steps`` (per epoch), ``loss`` (total, float), ``sdf``
        (float), ``lr``; and once per epoch with ``"epoch_done": True`` and the epoch's
        metrics.
    stop_after_epoch : int, optional
        Return once this many epochs are done and checkpointed, as if killed there (the
        run resumes by calling again); None runs to ``config.epochs``.
    overwrite : bool
        Start again in a run directory that holds another run (its checkpoints, metrics and
        config are deleted; other files stay).
    checkpoint_every : int
        Epochs between ``latest.pt`` writes (the last epoch, and the one ``stop_after_epoch``
        names, always write one); a resume repeats the epochs since the last.

    Returns
    -------
    TrainResult

    Raises
    ------
    ConfigError
        Invalid settings, a run directory holding another run or other files, no MANO model
        for a new run, CUDA requested but missing.
    DatasetError, ModelFileError
        From the Dataset and the MANO loader.
    TrainingError
        A non-finite loss, an unreadable checkpoint.
    """
    from .dataset import HandObjectSDFDataset

    config = config if config is not None else TrainConfig()
    if checkpoint_every < 1:
        raise ConfigError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if stop_after_epoch is not None and stop_after_epoch < 1:
        raise ConfigError(f"stop_after_epoch must be >= 1, got {stop_after_epoch}")
    dataset = HandObjectSDFDataset(
        build, n_pos=config.n_pos, n_neg=config.n_neg, scale_factor=config.scale_factor,
        augment=config.augment, rotation_deg=config.rotation_deg,
        far_filter=config.far_filter, image=True, seed=config.seed)
    cfg = config.resolved(dataset.dataset_name, dataset.scale_factor)
    device = _device(cfg)
    run = Path(os.fspath(run_dir))
    meta = _run_meta(cfg, build, dataset)
    resume = _prepare_run_dir(run, meta, overwrite)
    # checked before the first epoch: a checkpoints/ that is a link is refused, not written
    target = Target(run)
    if os.path.lexists(run / "checkpoints"):
        target.dir("checkpoints", create=False)

    torch.manual_seed(cfg.seed)
    if resume:
        ck = _load_checkpoint(run / "checkpoints" / "latest.pt", device)
        resumed = _resume_state(ck, run / "checkpoints" / "latest.pt")
        model = _build_model(dataclasses.replace(cfg, backbone_weights=None), None, device)
        model.config = cfg
    else:
        model = _build_model(cfg, _load_mano_for(cfg), device)
    optimizer = make_optimizer(model, cfg.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=cfg.lr_interval,
                                                gamma=cfg.lr_factor)
    history: list = []
    start = 0
    if resume:
        try:
            model.load_state_dict(ck["model"])
            optimizer.load_state_dict(ck["optimizer"])
            scheduler.load_state_dict(ck["scheduler"])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise TrainingError(f"{run / 'checkpoints' / 'latest.pt'}: does not fit this "
                                f"model ({exc})") from None
        _set_rng_state(ck["rng"], device, run / "checkpoints" / "latest.pt")
        history, start = resumed
        _write_metrics(run, history)  # drop lines of epochs after the checkpoint
        log.info("resuming %s at epoch %d of %d", run, start, cfg.epochs)
    else:
        (run / "metrics.jsonl").unlink(missing_ok=True)
        log.info("new run %s: model (%s), %d samples of %s, %d epochs", run, cfg.variant,
                 len(dataset), meta["build"], cfg.epochs)
    atomic_write_json(run / "config.json", meta, indent=1, sort_keys=True)

    n = len(dataset) if cfg.limit is None else min(cfg.limit, len(dataset))
    sampler = _EpochOrder(n, cfg.seed, cfg.resample)
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.workers,
        persistent_workers=cfg.workers > 0, pin_memory=device.type == "cuda",
        generator=torch.Generator().manual_seed(cfg.seed), drop_last=False)
    steps = len(loader)
    last = cfg.epochs if stop_after_epoch is None else min(cfg.epochs, stop_after_epoch)
    try:
        for epoch in range(start, last):
            entry = _run_epoch(model, optimizer, loader, sampler, cfg, epoch, steps, progress)
            scheduler.step()
            history.append(entry)
            _append_metrics(run, entry)
            done = epoch + 1
            if done % checkpoint_every == 0 or done == last:
                _save_checkpoint(run, model, optimizer, scheduler, cfg, done, history, device)
            if progress is not None:
                progress({"epoch_done": True, "epochs": cfg.epochs, **entry})
    finally:
        if cfg.workers > 0:
            del loader  # shuts the persistent workers down
    epochs_done = start if last <= start else last
    return TrainResult(run_dir=run, epochs_done=epochs_done, epochs=cfg.epochs,
                       resumed_from=start, finished=epochs_done >= cfg.epochs,
                       history=history, config=cfg)


def _run_epoch(model, optimizer, loader, sampler, cfg, epoch, steps, progress) -> dict:
    """One epoch of optimisation; returns its metrics entry."""
    sampler.set_epoch(epoch)
    all_points = cfg.all_points_from_epoch is not None and epoch >= cfg.all_points_from_epoch
    lr = float(optimizer.param_groups[0]["lr"])
    model.train()
    sums = dict.fromkeys(_STEP_KEYS, 0.0)
    seen = 0
    t0 = time.perf_counter()
    for step, batch in enumerate(loader, 1):
        out = model(batch, all_points=all_points)
        losses = alignsdf_losses(out, batch, cfg, all_points=all_points)
        total = losses["total"]
        if not torch.isfinite(total):
            raise TrainingError(f"epoch {epoch}, step {step}: non-finite loss "
                                f"({ {k: float(v) for k, v in losses.items()} })")
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        b = int(batch["index"].shape[0])
        seen += b
        vals = {k: float(v.detach()) for k, v in losses.items()}
        for k in _STEP_KEYS:
            if k in vals:
                sums[k] += vals[k] * b
        if progress is not None:
            progress({"epoch": epoch, "epochs": cfg.epochs, "step": step, "steps": steps,
                      "loss": vals["total"], "sdf": vals["sdf"], "lr": lr})
    seconds = time.perf_counter() - t0
    entry = {"epoch": epoch, "lr": lr, "samples": seen, "seconds": round(seconds, 4),
             "samples_per_s": round(seen / seconds, 3) if seconds > 0 else None,
             "all_points": all_points}
    for k in _STEP_KEYS:
        if k in ("obj_sdf", "translation") and cfg.variant == "c":
            continue
        entry[k] = sums[k] / max(seen, 1)
    log.info("epoch %d/%d: loss %.6f (sdf %.6f), lr %.3g, %.1f samples/s", epoch + 1,
             cfg.epochs, entry["total"], entry["sdf"], lr, entry["samples_per_s"] or 0.0)
    return entry


def _save_checkpoint(run, model, optimizer, scheduler, cfg, done, history, device) -> None:
    ck = {"format": CHECKPOINT_FORMAT, "format_version": FORMAT_VERSION,
          "sdfprep_version": __version__, "epoch": done, "config": cfg.to_dict(),
          "model": model.state_dict(), "optimizer": optimizer.state_dict(),
          "scheduler": scheduler.state_dict(), "rng": _rng_state(device),
          "history": history}
    data = _torch_save_bytes(ck)
    d = Target(run).dir("checkpoints")
    atomic_write(d / "latest.pt", data)
    if cfg.snapshot_every and done % cfg.snapshot_every == 0:
        # Weights only (~70 MB for (g) instead of ~210 MB): a snapshot is for evaluating or
        # reconstructing at that epoch (load_run), resuming always starts from latest.pt,
        # whose Adam moments take two thirds of its size.
        snapshot = {k: ck[k] for k in ("format", "format_version", "sdfprep_version", "epoch",
                                       "config", "model")}
        snapshot["weights_only"] = True
        atomic_write(d / f"epoch-{done:05d}.pt", _torch_save_bytes(snapshot))
    _write_metrics(run, history)
    try:
        plot_loss_curve(history, run / "loss_curve.png")
    except ImportError as exc:  # matplotlib is optional for training itself
        log.warning("loss curve not drawn (%s); pip install matplotlib", exc)
    log.debug("checkpoint %s at epoch %d", d / "latest.pt", done)


# ============================================================================ loading
def load_run(run_dir, device: str = "cpu", checkpoint: str = "latest"):
    """The trained model of a run directory, in eval mode, and its config.

    Parameters
    ----------
    run_dir : path
        A directory written by :func:`train` (``sdfprep train``).
    device : str
        Where the model goes (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...).
    checkpoint : str
        ``"latest"`` or a snapshot's epoch (``"500"`` = ``checkpoints/epoch-00500.pt``), or a
        checkpoint file's path.

    Returns
    -------
    (AlignSDF, TrainConfig)
        The model (its MANO arrays come from the checkpoint: no model file needed) and the
        run's resolved config. ``model.sdf_field(batch)`` gives the SDFs as a function of
        query points (see :meth:`AlignSDF.sdf_field`).

    Raises
    ------
    ConfigError
        Not a run directory, an unreadable config.
    TrainingError
        Missing or unreadable checkpoint, or one that does not fit the model.
    """
    run = Path(os.fspath(run_dir))
    cfg_path = run / "config.json"
    if not cfg_path.exists():
        raise ConfigError(f"{run}: not a training run (no config.json)")
    meta = _read_json(cfg_path, "run config")
    if meta.get("format") != RUN_FORMAT:
        raise ConfigError(f"{cfg_path}: not an sdfprep training run")
    cfg = TrainConfig.from_dict(meta.get("config", {}), source=str(cfg_path))
    if str(checkpoint) == "latest":
        path = run / "checkpoints" / "latest.pt"
    elif str(checkpoint).isdigit():
        path = run / "checkpoints" / f"epoch-{int(checkpoint):05d}.pt"
    else:
        path = Path(os.fspath(checkpoint))
    dev = torch.device(device)
    ck = _load_checkpoint(path, "cpu")
    model = _build_model(dataclasses.replace(cfg, backbone_weights=None), None,
                         torch.device("cpu"))
    model.config = cfg
    if not isinstance(ck.get("model"), dict):
        raise TrainingError(f"{path}: field 'model' is missing or not a mapping")
    try:
        model.load_state_dict(ck["model"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise TrainingError(f"{path}: does not fit the run's model ({exc})") from None
    return model.to(dev).eval(), cfg


__all__ = ["train", "load_run", "TrainResult", "plot_loss_curve", "make_optimizer"]
