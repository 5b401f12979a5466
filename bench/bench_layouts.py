"""Cost of one 500-row training window under different HDF5 layouts of the same points.

Run:  .venv/bin/python bench/bench_layouts.py [--samples 200] [--windows 6000]

The points of a small synthetic build, tiled to ``--samples`` samples (as
``bench_read.py``), are written in each layout below; then the same random windows (new rows
each time, so the CPU caches rarely help) are read with plain h5py slices. Prints
microseconds per window and MB per sample (points only). It explains the format-2 choice:
HDF5's per-chunk work (lookup and decode) is the cost, so a window should be one chunk.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import synthetic_build, tile_shard  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--windows", type=int, default=6000)
    args = ap.parse_args(argv)
    k = 500
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        out = synthetic_build(tmp)
        tiled = tmp / "tiled.h5"
        tile_shard(sorted((out / "shards").glob("shard-*.h5"))[0], tiled, args.samples)
        with h5py.File(tiled, "r") as f:
            q = float(f.attrs["point_quantum"])
            ranges = f["block_rows"][()]
            stored = f["points"][()]
        # the same blocks back to back (format 1) and chunk-aligned (format 2, as stored)
        blocks = [stored[s:e] for r in ranges for s, e in r]
        packed = np.concatenate(blocks)
        starts_packed = np.concatenate([[0], np.cumsum([len(b) for b in blocks])])
        rng = np.random.default_rng(0)
        pick = rng.integers(0, len(blocks), args.windows)
        unaligned = [int(rng.integers(starts_packed[b], starts_packed[b + 1] - k)) for b in pick]
        flat = ranges.reshape(-1, 2)
        aligned = [int(flat[b, 0]) + k * int(rng.integers(0, (flat[b, 1] - flat[b, 0]) // k))
                   for b in pick]
        um = packed.astype(np.int32)
        m = (packed.astype(np.float64) * q).astype(np.float32)
        layouts = [
            ("f1: float scale-offset, 256-row chunks, any offset", m, {"chunks": (256, 5),
             "scaleoffset": 6}, unaligned),
            ("int32 scale-offset, 256-row chunks, any offset", um, {"chunks": (256, 5),
             "scaleoffset": 0}, unaligned),
            ("int32 shuffle+gzip1, 256-row chunks, any offset", um, {"chunks": (256, 5),
             "shuffle": True, "compression": "gzip", "compression_opts": 1}, unaligned),
            ("float32 uncompressed, 256-row chunks, any offset", m, {"chunks": (256, 5)},
             unaligned),
            ("float32 uncompressed, contiguous, any offset", m, {}, unaligned),
            ("f2: int32 scale-offset, 500-row chunks, aligned", stored, {"chunks": (k, 5),
             "scaleoffset": 0}, aligned),
        ]
        print(f"{args.samples} samples, {args.windows} windows of {k} rows, plain h5py")
        print(f"{'layout':52s} {'us/window':>10s} {'MB/sample':>10s}")
        for name, data, kw, starts in layouts:
            path = tmp / "layout.h5"
            with h5py.File(path, "w") as f:
                f.create_dataset("x", data=data, **kw)
            with h5py.File(path, "r") as f:
                d = f["x"]
                d[0:10]
                t = time.perf_counter()
                for s in starts:
                    d[s:s + k]
                us = (time.perf_counter() - t) / len(starts) * 1e6
            print(f"{name:52s} {us:10.1f} {path.stat().st_size / args.samples / 1e6:10.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
