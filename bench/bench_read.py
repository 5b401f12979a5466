"""Training-read throughput of sdfprep shards: samples/s per DataLoader worker.

What is timed, per sample (random sample order, so HDF5's chunk cache rarely helps):

* ``h5py baseline``: the same bytes the Dataset reads, with plain h5py slices: four windows
  of 500 rows of ``points`` (hand_pos, hand_neg, obj_pos, obj_neg) and two of
  ``point_labels`` (hand blocks), offsets from an in-memory ``point_offsets``;
* ``dataset points``: ``HandObjectSDFDataset(image=False)[i]`` in one process (draws,
  far filter, labels, rotation, conversion to network units, targets);
* ``image``: JPEG decode + in-plane rotation + normalisation of one image, separately;
* ``loader 2 workers``: ``DataLoader(num_workers=2, batch_size=32)`` over the points.

Realistic shards: a small synthetic ObMan build (or ``--out`` an existing build) is tiled
into a shard of ``--samples`` samples written with the source shard's own chunking and
filters (``default``), and, for comparison, with ``--alt-chunk-rows`` rows per chunk.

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


def synthetic_build(tmp: Path) -> Path:
    from sdfprep.build.config import BuildConfig
    from sdfprep.build.runner import run_build
    from sdfprep.datasets.obman import ObManConfig, ObManReader
    from sdfprep.datasets.synthetic_obman import write_synthetic_obman
    from sdfprep.geometry.double_sided import DoubleSidedConfig

    syn = write_synthetic_obman(tmp / "data", n_samples=6)
    reader = ObManReader(ObManConfig(str(syn.obman_root), str(syn.shapenet_root),
                                     str(syn.mano_root), "train"))
    run_build(reader, BuildConfig(shard_size=8, double_sided=DoubleSidedConfig(
        views=20, resolution=100)), tmp / "out", workers=1)
    return tmp / "out"


def _filters(ds, chunk_rows=None):
    kw = {"chunks": ds.chunks if chunk_rows is None else (chunk_rows,) + ds.chunks[1:]}
    if ds.compression:
        kw["compression"] = ds.compression
        if ds.compression_opts is not None:
            kw["compression_opts"] = ds.compression_opts
    if ds.shuffle:
        kw["shuffle"] = True
    if ds.scaleoffset is not None:
        kw["scaleoffset"] = ds.scaleoffset
    return kw


def tile_shard(src_path: Path, dst_path: Path, n: int, chunk_rows=None) -> None:
    """A shard of ``n`` samples: the source's samples repeated, same filters (or
    ``chunk_rows`` rows per point chunk)."""
    with h5py.File(src_path, "r") as src, h5py.File(dst_path, "w") as dst:
        m = int(src.attrs["n_samples"])
        rep = np.arange(n) % m
        dst.attrs.update(dict(src.attrs))
        dst.attrs["n_samples"] = n
        off = src["point_offsets"][()]
        sizes = off[:, 4] - off[:, 0]
        starts = np.concatenate([[0], np.cumsum(sizes[rep])])
        new_off = off[rep] - off[rep, :1] + starts[:-1, None]
        dst.create_dataset("point_offsets", data=new_off)
        for name in ("points", "point_labels", "hand_triangle"):
            d = src[name]
            data = d[()]
            parts = [data[off[r, 0]:off[r, 4]] for r in rep]
            dst.create_dataset(name, data=np.concatenate(parts), **_filters(d, chunk_rows))
        g = dst.create_group("samples")
        for name in src["samples"]:
            g.create_dataset(name, data=src["samples"][name][()][rep])
        for name in ("images", "meta_json"):
            o = src[f"{name}_offsets"][()]
            b = src[name][()]
            parts = [b[o[r]:o[r + 1]] for r in rep]
            lens = np.array([len(p) for p in parts], np.int64)
            dst.create_dataset(name, data=np.concatenate(parts))
            dst.create_dataset(f"{name}_offsets", data=np.concatenate([[0], np.cumsum(lens)]))


def bench_h5py(path: Path, reads: int, k: int = 500, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    with h5py.File(path, "r") as f:
        off = f["point_offsets"][()]
        P, L = f["points"], f["point_labels"]
        order = rng.integers(0, len(off), reads)
        t = time.perf_counter()
        for i in order:
            o = off[i]
            for j in range(4):
                s = int(rng.integers(o[j], max(o[j] + 1, o[j + 1] - k)))
                P[s:s + k]
                if j < 2:
                    L[s:s + k]
        return reads / (time.perf_counter() - t)


def bench_dataset(path: Path, reads: int, scale: float, seed: int = 0) -> float:
    from sdfprep.train import HandObjectSDFDataset

    ds = HandObjectSDFDataset([path], image=False, scale_factor=scale)
    rng = np.random.default_rng(seed)
    ds[0]
    order = rng.integers(0, len(ds), reads)
    t = time.perf_counter()
    for i in order:
        ds[int(i)]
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
    sampler = torch.utils.data.RandomSampler(ds, replacement=True, num_samples=reads,
                                             generator=torch.Generator().manual_seed(0))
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
    ap.add_argument("--alt-chunk-rows", type=int, default=1024)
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
            desc = (f"chunks {d.chunks[0]} rows, {d.compression or 'no'} compression "
                    f"(level {d.compression_opts}), shuffle {d.shuffle}, scaleoffset "
                    f"{d.scaleoffset}")
        print(f"source shard: {src} ({desc})")
        print(f"tiled to {args.samples} samples; {args.reads} random reads; 1 thread/process; "
              f"cpu count {os.cpu_count()}")
        rows = []
        for label, chunk in (("default", None), (f"{args.alt_chunk_rows}-row chunks",
                                                 args.alt_chunk_rows)):
            path = tmp / f"tiled-{chunk or 'default'}.h5"
            tile_shard(src, path, args.samples, chunk)
            mb = path.stat().st_size / 2 ** 20
            base = bench_h5py(path, args.reads)
            dsr = bench_dataset(path, args.reads, scale)
            img = bench_image(path, min(args.reads, 500), scale)
            ld = bench_loader(path, args.reads * 2, scale, workers=2)
            rows.append((label, mb, base, dsr, img, ld))
        print(f"\n{'layout':18s} {'MiB':>7s} {'h5py base':>10s} {'dataset':>9s} {'ratio':>6s} "
              f"{'image':>7s} {'2 workers':>10s} {'per wkr':>8s}   (samples/s)")
        for label, mb, base, dsr, img, ld in rows:
            print(f"{label:18s} {mb:7.1f} {base:10.0f} {dsr:9.0f} {dsr / base:6.2f} "
                  f"{img:7.0f} {ld:10.0f} {ld / 2:8.0f}")
        print("\nratio = dataset / h5py baseline (same bytes); goal: >= 1500 samples/s per "
              "worker for points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
