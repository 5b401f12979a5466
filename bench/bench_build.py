"""Benchmark: end-to-end build throughput on a synthetic ObMan or DexYCB tree, 1 and 2 workers.

Run:  .venv/bin/python bench/bench_build.py [--samples 48]              (ObMan, ~1-2 minutes)
      .venv/bin/python bench/bench_build.py --dataset dexycb [--samples 48]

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
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHILD = textwrap.dedent("""
    import json, resource, sys, time
    sys.path.insert(0, {root!r})
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    {reader_code}
    t = time.perf_counter()
    r = run_build(reader, BuildConfig(shard_size={shard}, {extra}), {out!r}, workers={workers})
    dt = time.perf_counter() - t
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(json.dumps(dict(seconds=dt, total=r.total, kept=r.kept, failed=r.failed,
                          worker_peak_kb=kids if {workers} > 1 else own, driver_peak_kb=own)))
""")


OBMAN_READER = """
from sdfprep.datasets.obman import ObManConfig, ObManReader
reader = ObManReader(ObManConfig({obman!r}, {shapenet!r}, {mano!r}, "train"))
"""
# DexYCB: the synthetic tree's S0 train split, every k-th sample (right hands, all frame kinds)
DEXYCB_READER = """
from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
class Subset(DexYCBReader):
    def sample_ids(self):
        return super().sample_ids()[::{step}][:{n}]
reader = Subset(DexYCBConfig({root!r}, {mano!r}, "s0", "train", ("right",), strict=False))
"""


def run(workers, reader_code, out, shard, extra=""):
    code = CHILD.format(root=str(ROOT), reader_code=reader_code, out=str(out), workers=workers,
                        shard=shard, extra=extra)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"the build subprocess failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--dataset", choices=["obman", "dexycb"], default="obman")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="sdfprep-bench-"))
    try:
        extra = ""
        if args.dataset == "obman":
            from sdfprep.synthetic.obman import write_synthetic_obman

            syn = write_synthetic_obman(tmp / "data", n_samples=args.samples, seed=1)
            code = OBMAN_READER.format(obman=str(syn.obman_root), shapenet=str(syn.shapenet_root),
                                       mano=str(syn.mano_root))
        else:
            from sdfprep.synthetic.dexycb import write_synthetic_dexycb

            syn = write_synthetic_dexycb(tmp / "data", frames_per_sequence=2, seed=1,
                                         subjects=2, sequences=10)
            code = DEXYCB_READER.format(root=str(syn.root), mano=str(syn.mano_root), step=3,
                                        n=args.samples)
            extra = "contact_threshold=0.005"
        # Warm the per-model double-sided cache once (what a long build amortises).
        warm = run(1, code, tmp / "warm", shard=args.samples, extra=extra)
        cache = tmp / "warm" / "cache"
        results = {}
        for workers in (1, 2):
            out = tmp / f"w{workers}"
            out.mkdir()
            shutil.copytree(cache, out / "cache")
            # the warm build's marker: a directory holding the cache is an sdfprep build
            from sdfprep.store import MARKER

            shutil.copy(tmp / "warm" / MARKER, out / MARKER)
            # shards small enough that 2 workers share the work evenly
            results[workers] = run(workers, code, out, shard=max(1, args.samples // 8),
                                   extra=extra)
        m = json.loads((tmp / "w2" / "manifest.json").read_text())
        stored = sum(s["bytes"] for s in m["shards"])
        print(f"synthetic {args.dataset}, {results[1]['total']} samples "
              f"({results[1]['kept']} kept), "
              f"double-sided results cached per model; cold first build: "
              f"{warm['seconds']:.1f} s\n")
        print(f"{'workers':>8}{'seconds':>10}{'samples/s':>11}{'kept/s':>8}{'speed-up':>10}"
              f"{'peak RSS/worker':>17}")
        base = results[1]["total"] / results[1]["seconds"]
        for w, r in results.items():
            rate = r["total"] / r["seconds"]
            print(f"{w:>8}{r['seconds']:>10.2f}{rate:>11.2f}{r['kept'] / r['seconds']:>8.2f}"
                  f"{rate / base:>10.2f}"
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
