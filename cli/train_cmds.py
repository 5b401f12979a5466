"""``sdfprep train``: train AlignSDF on a build (thin: parse, progress bar, call the library)."""

from __future__ import annotations

import logging
import sys

import click

from sdfprep.errors import ConfigError

log = logging.getLogger("sdfprep.cli")


def _weights(values) -> dict:
    """``("hand_sdf=0.5", ...)`` -> ``{"hand_sdf_weight": 0.5, ...}``."""
    from sdfprep.train.config import LOSS_NAMES

    out = {}
    for item in values:
        name, sep, val = item.partition("=")
        name = name.strip().removesuffix("_weight")
        if not sep or name not in LOSS_NAMES:
            raise ConfigError(f"--weight {item!r}: expected NAME=VALUE with NAME one of "
                              f"{', '.join(LOSS_NAMES)}")
        try:
            out[f"{name}_weight"] = float(val)
        except ValueError:
            raise ConfigError(f"--weight {item!r}: {val!r} is not a number") from None
    return out


class _TrainProgress:
    """A tqdm bar over all steps of the run (loss in the postfix) on a terminal; otherwise
    one log line per epoch."""

    def __init__(self):
        self.bar = None
        self.tty = sys.stderr.isatty()

    def __call__(self, ev: dict) -> None:
        if ev.get("epoch_done"):
            if not self.tty:
                log.info("epoch %d/%d: loss %.6f (sdf %.6f), %.1f samples/s",
                         ev["epoch"] + 1, ev["epochs"], ev["total"], ev["sdf"],
                         ev.get("samples_per_s") or 0.0)
            return
        if not self.tty:
            return
        if self.bar is None:
            from tqdm import tqdm

            total = ev["epochs"] * ev["steps"]
            self.bar = tqdm(total=total, initial=ev["epoch"] * ev["steps"] + ev["step"] - 1,
                            desc="train", unit="step", dynamic_ncols=True)
        self.bar.update(1)
        self.bar.set_postfix_str(f"epoch {ev['epoch'] + 1}/{ev['epochs']} loss "
                                 f"{ev['loss']:.5f} sdf {ev['sdf']:.5f} lr {ev['lr']:.2g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@click.command("train")
@click.argument("build", type=click.Path(exists=True))
@click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False),
              help="Run directory: checkpoints, metrics.jsonl, loss_curve.png, config.json. "
                   "Rerun the same command to resume after a kill.")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False),
              default=None, help="TrainConfig settings as JSON or YAML (flags override them).")
@click.option("--mano-root", type=click.Path(exists=True), default=None,
              help="MANO_RIGHT.pkl (or .npz) or its folder; needed to start a run.")
@click.option("--variant", type=click.Choice(["g", "c"]), default=None,
              help="g: the full model (hand + object); c: the hand-only baseline. [g]")
@click.option("--epochs", type=int, default=None, help="Total epochs. [1600 ObMan, 800 DexYCB]")
@click.option("--batch-size", type=int, default=None, help="Samples per step. [256]")
@click.option("--lr", type=float, default=None, help="Initial Adam learning rate. [1e-4]")
@click.option("--lr-interval", type=int, default=None,
              help="Epochs between learning-rate decays. [600 ObMan, 300 DexYCB]")
@click.option("--lr-factor", type=float, default=None, help="Learning-rate decay factor. [0.5]")
@click.option("--weight", "weights", multiple=True, metavar="NAME=VALUE",
              help="A loss weight (repeatable): hand_sdf, obj_sdf, joints, shape_reg, "
                   "pose_reg, translation. [0.5, 0.5, 0.5, 5e-7, 5e-5, 0.5]")
@click.option("--image-size", type=int, default=None, help="Network input side, pixels. [256]")
@click.option("--backbone-weights", type=click.Path(exists=True, dir_okay=False), default=None,
              help="ResNet-18 state dict to start from (nothing is downloaded). [random]")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default=None, help="[cpu]")
@click.option("--seed", type=int, default=None, help="[0]")
@click.option("--workers", type=int, default=None, help="DataLoader worker processes. [4]")
@click.option("--limit", type=int, default=None, help="Only the first N kept samples.")
@click.option("--threads", type=int, default=None,
              help="torch CPU threads (torch.set_num_threads); 1 is often fastest on shared "
                   "cores. [torch's default]")
@click.option("--checkpoint-every", type=int, default=1, show_default=True,
              help="Epochs between checkpoints (the last epoch always writes one).")
@click.option("--stop-after", type=int, default=None,
              help="Stop once this many epochs are done (resumable), e.g. to share a machine.")
@click.option("--overwrite", is_flag=True,
              help="Start again in a run directory that holds a run of other settings.")
def train(build, run_dir, config_file, mano_root, variant, epochs, batch_size, lr, lr_interval,
          lr_factor, weights, image_size, backbone_weights, device, seed, workers, limit,
          threads, checkpoint_every, stop_after, overwrite) -> None:
    """Train the AlignSDF model (paper's model g, or hand-only c) on an sdfprep BUILD."""
    from sdfprep.train.config import TrainConfig, load_config_file
    from sdfprep.train.trainer import train as run_training

    settings = load_config_file(config_file) if config_file else {}
    flags = {"mano_root": mano_root, "variant": variant, "epochs": epochs,
             "batch_size": batch_size, "lr": lr, "lr_interval": lr_interval,
             "lr_factor": lr_factor, "image_size": image_size,
             "backbone_weights": backbone_weights, "device": device, "seed": seed,
             "workers": workers, "limit": limit}
    settings.update({k: v for k, v in flags.items() if v is not None})
    settings.update(_weights(weights))
    config = TrainConfig.from_dict(settings, source=config_file or "train options")
    if threads is not None:
        if threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {threads}")
        import torch

        torch.set_num_threads(threads)
    progress = _TrainProgress()
    try:
        result = run_training(build, run_dir, config, progress=progress,
                              stop_after_epoch=stop_after, overwrite=overwrite,
                              checkpoint_every=checkpoint_every)
    finally:
        progress.close()
    last = result.history[-1] if result.history else None
    state = "finished" if result.finished else "stopped (rerun the command to resume)"
    click.echo(f"{result.run_dir}: {result.epochs_done}/{result.epochs} epochs, {state}"
               + (f"; last epoch loss {last['total']:.6f} (sdf {last['sdf']:.6f})"
                  if last else ""))
