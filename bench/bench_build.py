"""Benchmark: end-to-end build-obman throughput on a synthetic ObMan tree, 1 and 2 workers.

Run:  .venv/bin/python bench/bench_build.py [--samples 48]      (about 1-2 minutes)

Measures, in one run: samples/s of a full build (read meta, MANO fit, object load, contact,
double-sided lookup, 40,000-point sampling, shard write) with 1 worker and with 2 workers,
the double-sided results of the object models being cached beforehand (as they are after
the first few hundred samples of a real build: one test per ShapeNet model); the 2-worker
speed-up relative to 1 worker; the peak resident memory of a worker process; and the stored
bytes per sample. Each build runs in its own subprocess so its memory is measured alone.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHILD = textwrap.dedent("""
    import json, resource, sys, time
    sys.path.insert(0, {root!r})
    from sdfprep.build.config import BuildConfig
    from sdfprep.build.runner import run_build
    from sdfprep.datasets.obman import ObManConfig, ObManReader
    reader = ObManReader(ObManConfig({obman!r}, {shapenet!r}, {mano!r}, "train"))
    t = time.perf_counter()
    r = run_build(reader, BuildConfig(shard_size={shard}), {out!r}, workers={workers})
    dt = time.perf_counter() - t
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(json.dumps(dict(seconds=dt, total=r.total, kept=r.kept, failed=r.failed,
                          worker_peak_kb=kids if {workers} > 1 else own, driver_peak_kb=own)))
""")


def run(workers, syn, out, shard):
    code = CHILD.format(root=str(ROOT), obman=str(syn.obman_root), shapenet=str(syn.shapenet_root),
                        mano=str(syn.mano_root), out=str(out), workers=workers, shard=shard)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)

    from sdfprep.datasets.synthetic_obman import write_synthetic_obman

    tmp = Path(tempfile.mkdtemp(prefix="sdfprep-bench-"))
    try:
        syn = write_synthetic_obman(tmp / "data", n_samples=args.samples, seed=1)
        # Warm the per-model double-sided cache once (what a long build amortises).
        warm = run(1, syn, tmp / "warm", shard=args.samples)
        cache = tmp / "warm" / "cache"
        results = {}
        for workers in (1, 2):
            out = tmp / f"w{workers}"
            out.mkdir()
            shutil.copytree(cache, out / "cache")
            # shards small enough that 2 workers share the work evenly
            results[workers] = run(workers, syn, out, shard=max(1, args.samples // 8))
        m = json.loads((tmp / "w2" / "manifest.json").read_text())
        stored = sum(s["bytes"] for s in m["shards"])
        print(f"synthetic ObMan, {args.samples} samples ({results[1]['kept']} kept), "
              f"double-sided results cached per model; cold first build: "
              f"{warm['seconds']:.1f} s\n")
        print(f"{'workers':>8}{'seconds':>10}{'samples/s':>11}{'speed-up':>10}{'peak RSS/worker':>17}")
        base = results[1]["total"] / results[1]["seconds"]
        for w, r in results.items():
            rate = r["total"] / r["seconds"]
            print(f"{w:>8}{r['seconds']:>10.2f}{rate:>11.2f}{rate / base:>10.2f}"
                  f"{r['worker_peak_kb'] / 1024:>14.0f} MB")
        print(f"\nstored bytes per kept sample: {stored / m['counts']['kept'] / 1e6:.3f} MB "
              f"(reference: two uncompressed npz, 2.1 MB)")
        print("goals: >= 4 samples/s on 2 cores (cached double-sided), <= 600 MB per worker, "
              "<= 0.7 MB per stored sample")
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
