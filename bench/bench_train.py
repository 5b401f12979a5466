"""Training throughput of AlignSDF model (g) on the CPU: samples/s per optimisation step.

What is timed (same run, same tiled shard, the paper's sizes unless changed: 256 x 256 images,
500 + 500 points per mesh; batch ``--batch``):

* ``dataset alone``: ``HandObjectSDFDataset[(epoch, i)]`` with images (decode, rotation,
  normalisation, points, targets) in the main process: the cost of the data per sample;
* ``loader, 2 workers``: a ``DataLoader(num_workers=2)`` over it, iterated without training;
* ``step, compute only``: forward + backward + Adam on one pre-loaded batch, repeated;
* ``train, 0 / 2 workers``: :func:`sdfprep.train.trainer.train` epochs (data + steps, no
  checkpoint inside the timed epoch), the Dataset in the main process or in 2 workers.

Ratios: ``train / step`` is the share of the step rate the data path lets through;
``train / dataset`` says how many times faster the data path is than training needs.

A small synthetic ObMan build (or ``--out`` an existing build, with ``--mano-root``) is tiled
into one shard of ``--samples`` samples stored as builds store them.

Run:  .venv/bin/python bench/bench_train.py [--samples 48] [--batch 8] [--epochs 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import synthetic_build, tile_shard  # noqa: E402


def bench_dataset(ds, reads: int) -> float:
    ds[(10_000, 0)]
    t = time.perf_counter()
    for j in range(reads):
        ds[(j, j % len(ds))]
    return reads / (time.perf_counter() - t)


def bench_loader(ds, reads: int, batch: int, workers: int = 2) -> float:
    import torch

    sampler = [(j, j % len(ds)) for j in range(reads + batch)]
    loader = torch.utils.data.DataLoader(ds, batch_size=batch, sampler=sampler,
                                         num_workers=workers, prefetch_factor=2)
    it = iter(loader)
    next(it)  # workers started
    t = time.perf_counter()
    n = 0
    for b in it:
        n += len(b["index"])
    return n / (time.perf_counter() - t)


def bench_step(ds, cfg, mano, batch: int, steps: int) -> float:
    import torch

    from sdfprep.train.losses import alignsdf_losses
    from sdfprep.train.models import AlignSDF
    from sdfprep.train.trainer import make_optimizer

    torch.manual_seed(0)
    model = AlignSDF(cfg, mano).train()
    opt = make_optimizer(model, cfg.lr)
    b = torch.utils.data.default_collate([ds[(0, i % len(ds))] for i in range(batch)])

    def step():
        out = model(b)
        loss = alignsdf_losses(out, b, cfg)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * batch / (time.perf_counter() - t)


def bench_train(shard, run, cfg, epochs: int) -> float:
    from sdfprep.train.trainer import train

    r = train([shard], run, cfg, checkpoint_every=10_000)
    rates = [h["samples_per_s"] for h in r.history[1:]]  # epoch 0 warms up
    return float(np.median(rates))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="an existing build output directory")
    ap.add_argument("--mano-root", help="MANO_RIGHT.pkl or folder (default: the synthetic one)")
    ap.add_argument("--samples", type=int, default=48, help="samples in the tiled shard")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--epochs", type=int, default=2, help="train epochs (the first warms up)")
    ap.add_argument("--image-size", type=int, default=256)
    ap.add_argument("--points", type=int, default=500, help="points per block (n_pos = n_neg)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the main process")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(args.threads)
    from sdfprep.mano import load_mano
    from sdfprep.train import HandObjectSDFDataset
    from sdfprep.train.config import TrainConfig

    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        out = Path(args.out) if args.out else synthetic_build(tmp)
        mano_root = args.mano_root or (tmp / "data" / "mano")
        src = sorted((out / "shards").glob("shard-*.h5"))[0]
        scale = json.loads((out / "scale_factors.json").read_text())["scale_factor"]
        shard = tmp / "tiled.h5"
        tile_shard(src, shard, args.samples)
        n = args.points
        cfg = TrainConfig(mano_root=str(mano_root), image_size=args.image_size, n_pos=n,
                          n_neg=n, batch_size=args.batch, epochs=args.epochs,
                          scale_factor=scale, workers=0, snapshot_every=None)
        ds = HandObjectSDFDataset([shard], n_pos=n, n_neg=n, scale_factor=scale)
        rcfg = cfg.resolved(ds.dataset_name, scale)
        print(f"source shard: {src}; tiled to {args.samples} samples; model (g), image "
              f"{args.image_size}^2, {n} + {n} points per mesh, batch {args.batch}; "
              f"torch threads {args.threads}; cpu count {os.cpu_count()}; torch "
              f"{torch.__version__}")
        dsr = bench_dataset(ds, min(4 * args.samples, 300))
        ldr = bench_loader(ds, min(8 * args.samples, 400), args.batch)
        stp = bench_step(ds, rcfg, load_mano(mano_root, "right"), args.batch, 3)
        tr0 = bench_train(shard, tmp / "run0", cfg, args.epochs)
        tr2 = bench_train(shard, tmp / "run2", cfg.replace(workers=2), args.epochs)
    print(f"\n{'what':34s} {'samples/s':>10s}")
    for name, v in (("dataset alone (1 process)", dsr), ("loader, 2 workers (no training)", ldr),
                    ("step, compute only", stp), ("train, dataset in main process", tr0),
                    ("train, DataLoader 2 workers", tr2)):
        print(f"{name:34s} {v:10.2f}")
    print(f"\nratios: train(2 workers) / step = {tr2 / stp:.2f}; train(0 workers) / step = "
          f"{tr0 / stp:.2f}; dataset alone / train(2 workers) = {dsr / tr2:.1f}x; "
          f"loader(2 workers) / train(2 workers) = {ldr / tr2:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
