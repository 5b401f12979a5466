"""A/B of ``sample_sdf``: this checkout against another git revision, alternating, same meshes.

Run:  .venv/bin/python bench/bench_sample_ab.py --against REV [--repeat 5]

``REV`` is checked out into a temporary git worktree; a small timing script then runs
``sample_sdf`` (40,000 points, one thread, process CPU time) on the benchmark's hand and
closed mugs (~1k, ~10k, ~30k faces, ``mug`` of ``bench/_common.py``, as in
``bench/bench_sample.py``) once in a process importing the old tree and once in a process
importing this one, alternately, ``--repeat`` times. The meshes are built by this
checkout's bench code and handed to both as ``.npz``, so both sign the same triangles.
Prints every time and the median ratio new / old: on a noisy machine the ratio of
alternating runs is the figure to trust. The first call in each process (imports,
first-use costs) is not timed.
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
import json, os, sys, time
os.environ["OMP_NUM_THREADS"] = "1"
sys.path.insert(0, sys.argv[1])
import numpy as np
import sdfprep
sdfprep.pin_threads(1)
data = np.load(sys.argv[2])
hv, hf = data["hv"], data["hf"]
out = {}
for name in json.loads(sys.argv[3]):
    ov, of = data[name + "_v"], data[name + "_f"]
    sdfprep.sample_sdf(hv, hf, ov, of, seed=0, threads=1)  # warm-up, not timed
    t = time.process_time()
    sdfprep.sample_sdf(hv, hf, ov, of, seed=0, threads=1)
    out[name] = time.process_time() - t
print(json.dumps(out))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", required=True, help="git revision to compare with")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from _common import mug

    from sdfprep.synthetic.mano import synthetic_hand_mesh

    hv, hf = synthetic_hand_mesh("right")
    at = hv.mean(axis=0) + [0.0, 0.05, 0.0]
    cases = {"1k": mug(64, 24, 16, at), "10k": mug(256, 96, 48, at),
             "30k": mug(512, 192, 72, at)}
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp) / "old"
        subprocess.run(["git", "worktree", "add", "--detach", str(old_tree), args.against],
                       cwd=ROOT, check=True, capture_output=True)
        try:
            npz = Path(tmp) / "meshes.npz"
            arrays = {"hv": hv, "hf": hf}
            for k, (v, f) in cases.items():
                arrays[k + "_v"], arrays[k + "_f"] = v, f
            np.savez(npz, **arrays)
            times = {"old": {k: [] for k in cases}, "new": {k: [] for k in cases}}
            env = {**os.environ, "OMP_NUM_THREADS": "1"}
            for _ in range(args.repeat):
                for label, tree in (("old", old_tree), ("new", ROOT)):
                    res = subprocess.run(
                        [sys.executable, "-c", TIMER, str(tree), str(npz), json.dumps(list(cases))],
                        check=True, capture_output=True, text=True, env=env, cwd=tmp)
                    for k, t in json.loads(res.stdout.strip().splitlines()[-1]).items():
                        times[label][k].append(t)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT,
                           check=False, capture_output=True)
    print(f"sample_sdf, 40,000 points, 1 thread, CPU seconds; new = this checkout, old = "
          f"{args.against}")
    for k in cases:
        o, n = np.asarray(times["old"][k]), np.asarray(times["new"][k])
        print(f"~{k:>3} faces  old {np.round(o, 3).tolist()}  new {np.round(n, 3).tolist()}  "
              f"median new/old {np.median(n) / np.median(o):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
