"""A/B of the training Dataset's reads: this checkout against another git revision, alternating.

Run:  .venv/bin/python bench/bench_read_ab.py --against REV [--repeat 3] [--reads 1500]

``REV`` is checked out into a temporary git worktree. A synthetic ObMan build (8 kept
samples, shards of 4, with images) is made by this checkout and read by both trees (the
format is the same; a newer build's extra per-sample fields are ignored by older readers).
A small timing script then runs in a process importing the old tree and in one importing
this one, alternately, ``--repeat`` times, one torch thread each, and measures:

* ``points``: ``HandObjectSDFDataset(image=False, augment=True)[i]``, samples/s over
  ``--reads`` reads (new windows every read);
* ``image``: the same with the embedded image decoded, rotated and normalised, samples/s;
* ``open``: seconds to open every shard of the build and read its metadata (what each
  DataLoader worker pays once per shard: the format, attribute and declared-size checks).

The first reads of each process (imports, first use) are not timed. Prints every figure
and the median ratio new / old: on a noisy machine the ratio of alternating runs is the
figure to trust.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TIMER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import torch
torch.set_num_threads(1)
from sdfprep.train.dataset import HandObjectSDFDataset
build, reads = sys.argv[2], int(sys.argv[3])
points = HandObjectSDFDataset(build, augment=True, image=False)
n = len(points)
for i in range(2 * n):
    points[i % n]
t = time.perf_counter()
for j in range(reads):
    points[(7 * j) % n]
out = {"points": reads / (time.perf_counter() - t)}
t = time.perf_counter()
for _ in range(5):
    fresh = HandObjectSDFDataset(build, augment=True, image=True)
    for k in range(len(fresh.reader.paths)):
        fresh.reader.meta(k)
out["open"] = (time.perf_counter() - t) / 5
for i in range(n):
    fresh[i]
m = max(reads // 5, n)
t = time.perf_counter()
for j in range(m):
    fresh[(7 * j) % n]
out["image"] = m / (time.perf_counter() - t)
print(json.dumps(out))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", required=True, help="git revision to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reads", type=int, default=1500)
    args = ap.parse_args(argv)

    from sdfprep.demo import build_synthetic_obman
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig

    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp) / "old"
        subprocess.run(["git", "worktree", "add", "--detach", str(old_tree), args.against],
                       cwd=ROOT, check=True, capture_output=True)
        try:
            build = build_synthetic_obman(Path(tmp) / "data", 11, BuildConfig(
                shard_size=4, double_sided=DoubleSidedConfig(views=20, resolution=100)))[1]
            figures = {"old": [], "new": []}
            env = {**os.environ, "OMP_NUM_THREADS": "1"}
            for _ in range(args.repeat):
                for label, tree in (("old", old_tree), ("new", ROOT)):
                    res = subprocess.run(
                        [sys.executable, "-c", TIMER, str(tree), str(build), str(args.reads)],
                        check=True, capture_output=True, text=True, env=env, cwd=tmp)
                    figures[label].append(json.loads(res.stdout.strip().splitlines()[-1]))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT,
                           check=False, capture_output=True)
    print(f"HandObjectSDFDataset reads, 1 thread; new = this checkout, old = {args.against}")
    for key, unit in (("points", "samples/s"), ("image", "samples/s"), ("open", "s, all shards")):
        o = np.asarray([f[key] for f in figures["old"]])
        n = np.asarray([f[key] for f in figures["new"]])
        print(f"{key:>6} ({unit})  old {np.round(o, 4).tolist()}  new {np.round(n, 4).tolist()}  "
              f"median new/old {np.median(n) / np.median(o):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
