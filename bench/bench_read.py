"""Training-read throughput of sdfprep shards: samples/s per DataLoader worker.

What is timed, per sample (random sample order, so HDF5's chunk cache rarely helps):

* ``h5py baseline``: the same bytes the Dataset reads, with plain h5py slices: four windows
  of 500 rows of ``points`` (hand_pos, hand_neg, obj_pos, obj_neg) and two of
  ``point_labels`` (hand blocks), at a block start plus a random multiple of 500, block
  rows from an in-memory ``block_rows``;
* ``dataset points``: ``HandObjectSDFDataset(image=False)[(j, i)]`` in one process (draws,
  far filter, labels, rotation, conversion to network units, targets); read ``j`` uses
  epoch ``j``, so no two reads draw the same windows (as in training);
* ``image``: JPEG decode + in-plane rotation + normalisation of one image, separately;
* ``loader 2 workers``: ``DataLoader(num_workers=2, batch_size=32)`` over the points.

Realistic shards: a small synthetic ObMan build (or ``--out`` an existing build) is tiled
into a shard of ``--samples`` samples stored exactly as the build stores them (format 2).
For comparison, the same points are also written in the previous layout (format 1: float
scale-offset, 256-row chunks, blocks not chunk-aligned) and read with plain h5py windows at
random offsets, alternating with the format-2 baseline in the same run.

The cost of integrity: the same tiled shard with and without HDF5 Fletcher-32 checksums
(every build writes them), h5py baseline and Dataset reads alternated in the same run.

Run:  .venv/bin/python bench/bench_read.py [--out BUILD] [--samples 200] [--reads 1500]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import synthetic_build, tile_shard  # noqa: E402


def format1_shard(tiled: Path, dst_path: Path) -> None:
    """The same points in the previous layout (format 1), for the h5py comparison only:
    float32 metres under the float scale-offset filter (1 um), 256-row chunks, blocks
    back to back (not chunk-aligned), ``point_offsets`` (n, 5)."""
    with h5py.File(tiled, "r") as src, h5py.File(dst_path, "w") as dst:
        q = float(src.attrs["point_quantum"])
        ranges = src["block_rows"][()]
        P, L = src["points"][()], src["point_labels"][()]
        pts, labs, offs, at = [], [], [], 0
        for r in ranges:
            offs.append([at] + [at + int(x) for x in np.cumsum(r[:, 1] - r[:, 0])])
            for s, e in r:
                pts.append(P[s:e].astype(np.float64) * q)
                labs.append(L[s:e])
            at = offs[-1][-1]
        dst.create_dataset("point_offsets", data=np.asarray(offs, np.int64))
        dst.create_dataset("points", data=np.concatenate(pts).astype(np.float32),
                           chunks=(256, 5), scaleoffset=6)
        dst.create_dataset("point_labels", data=np.concatenate(labs), chunks=(256, 3),
                           compression="gzip", compression_opts=4, shuffle=True)


def _time_windows(P, L, order, window_starts, k: int) -> float:
    """Samples/s reading, for each sample in ``order``, ``k`` rows of ``points`` at each
    start of ``window_starts(i)`` (one per block) and of ``point_labels`` for the two hand
    blocks."""
    t = time.perf_counter()
    for i in order:
        for j, a in enumerate(window_starts(i)):
            P[a:a + k]
            if j < 2:
                L[a:a + k]
    return len(order) / (time.perf_counter() - t)


def bench_h5py(path: Path, reads: int, k: int = 500, seed: int = 0) -> float:
    """Format 2: per block one window of ``k`` rows at block start + a random multiple of
    ``k`` (what the Dataset reads), points of all four blocks, labels of the hand blocks."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "r") as f:
        ranges = f["block_rows"][()]

        def starts(i):
            return [int(s) + k * int(rng.integers(0, max((e - s) // k, 1)))
                    for s, e in ranges[i]]

        return _time_windows(f["points"], f["point_labels"],
                             rng.integers(0, len(ranges), reads), starts, k)


def bench_h5py_format1(path: Path, reads: int, k: int = 500, seed: int = 0) -> float:
    """Format 1: per block one window of ``k`` rows at a random row offset."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "r") as f:
        off = f["point_offsets"][()]

        def starts(i):
            o = off[i]
            return [int(rng.integers(o[j], max(o[j] + 1, o[j + 1] - k))) for j in range(4)]

        return _time_windows(f["points"], f["point_labels"],
                             rng.integers(0, len(off), reads), starts, k)


def bench_dataset(path: Path, reads: int, scale: float, seed: int = 0) -> float:
    from sdfprep.train import HandObjectSDFDataset

    ds = HandObjectSDFDataset([path], image=False, scale_factor=scale)
    rng = np.random.default_rng(seed)
    ds[0]
    order = rng.integers(0, len(ds), reads)
    # Read j uses epoch j: every read draws new windows, as in training, where an epoch
    # visits each sample once. (The same (epoch, index) draws the same windows, whose chunks
    # a repeated read would find in the CPU caches: that measured reads ~2x too fast.)
    t = time.perf_counter()
    for j, i in enumerate(order):
        ds[(j, int(i))]
    return reads / (time.perf_counter() - t)


def bench_image(path: Path, reads: int, scale: float) -> float:
    from sdfprep.train import HandObjectSDFDataset
    from sdfprep.train.augment import rotation_z

    ds = HandObjectSDFDataset([path], image=True, scale_factor=scale)
    m = ds.reader.meta(0)
    K = m["camera_intrinsics"][0].astype(np.float64)
    n = len(ds)
    t = time.perf_counter()
    for i in range(reads):
        a = 0.3 + 1e-3 * i
        ds._image(0, i % n, K, rotation_z(a), a)
    return reads / (time.perf_counter() - t)


def bench_loader(path: Path, reads: int, scale: float, workers: int = 2) -> float:
    import torch

    from sdfprep.train import HandObjectSDFDataset

    ds = HandObjectSDFDataset([path], image=False, scale_factor=scale)
    order = np.random.default_rng(1).integers(0, len(ds), reads)
    sampler = [(j, int(i)) for j, i in enumerate(order)]  # (epoch, index): new windows each
    loader = torch.utils.data.DataLoader(ds, batch_size=32, sampler=sampler,
                                         num_workers=workers, prefetch_factor=4)
    it = iter(loader)
    next(it)  # workers started
    t = time.perf_counter()
    n = 32
    for b in it:
        n += len(b["index"])
    return (n - 32) / (time.perf_counter() - t)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="an existing build output directory")
    ap.add_argument("--samples", type=int, default=200, help="samples in the tiled shard")
    ap.add_argument("--reads", type=int, default=1500)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        out = Path(args.out) if args.out else synthetic_build(tmp)
        src = sorted((out / "shards").glob("shard-*.h5"))[0]
        import json

        scale = json.loads((out / "scale_factors.json").read_text())["scale_factor"]
        with h5py.File(src, "r") as f:
            d = f["points"]
            desc = (f"points {d.dtype}, chunks {d.chunks[0]} rows, {d.compression or 'no'} "
                    f"compression, scaleoffset {d.scaleoffset}")
        print(f"source shard: {src} ({desc})")
        print(f"tiled to {args.samples} samples; {args.reads} random reads, each drawing new "
              f"windows; 1 thread/process; cpu count {os.cpu_count()}")
        path = tmp / "tiled.h5"
        tile_shard(src, path, args.samples, checksums=True)
        nock = tmp / "tiled_no_checksums.h5"
        tile_shard(src, nock, args.samples, checksums=False)
        old = tmp / "format1.h5"
        format1_shard(path, old)
        mb = path.stat().st_size / 2 ** 20
        mb_old = old.stat().st_size / 2 ** 20
        # Alternate the two h5py baselines so that drift hits both alike.
        base_old = [bench_h5py_format1(old, args.reads, seed=r) for r in range(2)]
        base = [bench_h5py(path, args.reads, seed=r) for r in range(2)]
        base_old.append(bench_h5py_format1(old, args.reads, seed=2))
        base.append(bench_h5py(path, args.reads, seed=2))
        dsr = bench_dataset(path, args.reads, scale)
        img = bench_image(path, min(args.reads, 500), scale)
        ld = bench_loader(path, args.reads * 2, scale, workers=2)
        # Fletcher-32 on every dataset (what builds write) against none, same layout and
        # bytes otherwise; alternated so that drift hits both alike.
        ck_base, nock_base, ck_ds, nock_ds = [], [], [], []
        for r in range(3):
            nock_base.append(bench_h5py(nock, args.reads, seed=10 + r))
            ck_base.append(bench_h5py(path, args.reads, seed=10 + r))
            nock_ds.append(bench_dataset(nock, args.reads // 2, scale, seed=r))
            ck_ds.append(bench_dataset(path, args.reads // 2, scale, seed=r))
        b_old, b_new = float(np.median(base_old)), float(np.median(base))
        print(f"\n{'layout':26s} {'file MiB':>11s} {'h5py base':>10s} {'dataset':>9s} "
              f"{'ratio':>6s} {'image':>7s} {'2 workers':>10s} {'per wkr':>8s}   (samples/s)")
        print(f"{'format 2 (this release)':26s} {mb:11.1f} {b_new:10.0f} {dsr:9.0f} "
              f"{dsr / b_new:6.2f} {img:7.0f} {ld:10.0f} {ld / 2:8.0f}")
        print(f"{'format 1 layout (h5py only)':26s} {'-':>11s} {b_old:10.0f}   "
              f"(points and labels only: {mb_old:.1f} MiB)")
        print(f"\nformat 2 / format 1 h5py reads: {b_new / b_old:.2f}x (median of 3 "
              f"alternating runs each: {[round(x) for x in base]} vs "
              f"{[round(x) for x in base_old]})")
        print("ratio = dataset / format-2 h5py baseline (same bytes); goal: >= 1500 "
              "samples/s per worker for the points")
        med = [float(np.median(x)) for x in (ck_base, nock_base, ck_ds, nock_ds)]
        print(f"\nchecksums (Fletcher-32 on every dataset) / none, same run, median of 3 "
              f"alternating runs: h5py {med[0]:.0f} / {med[1]:.0f} = {med[0] / med[1]:.3f}; "
              f"dataset {med[2]:.0f} / {med[3]:.0f} = {med[2] / med[3]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
