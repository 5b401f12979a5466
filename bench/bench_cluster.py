"""Benchmark: the cost of the Dask engine. samples/s on LocalCluster (1 and 2 workers) vs the
local process pool, on a synthetic ObMan tree.

Run:  .venv/bin/python bench/bench_cluster.py [--samples 32]      (about 1-2 minutes)

As in ``bench/bench_build.py``, the per-model double-sided results are cached first (a cold
build of all samples), then every measured build starts from a copy of that cache. Each
build runs in its own subprocess; the Dask ones start a ``LocalCluster(n_workers=W,
threads_per_worker=1, processes=True)`` first, and only the ``run_build`` call is timed
(cluster start-up, including importing sdfprep and the native libraries on each worker, is
reported separately; forked pool workers inherit the driver's imports). The local pool is
``LocalPool(W)``, W worker processes pinned to one thread, also for W = 1 (``run_build``
with ``workers=1`` would build in the driver process, unpinned). Needs ``distributed``.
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
    import json, logging, sys, time
    sys.path.insert(0, {root!r})
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.datasets.obman import ObManConfig, ObManReader
    if __name__ == "__main__":
        reader = ObManReader(ObManConfig({obman!r}, {shapenet!r}, {mano!r}, "train"))
        cfg = BuildConfig(shard_size={shard})
        startup = 0.0
        if {dask!r}:
            from distributed import LocalCluster
            t = time.perf_counter()
            cluster = LocalCluster(n_workers={workers}, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            from distributed import Client
            with Client(cluster, set_as_default=False) as client:  # imports, like a fork
                client.run(lambda: __import__("sdfprep.pipeline.run") and
                           __import__("open3d") and __import__("embreex"))
            startup = time.perf_counter() - t
            kw = dict(scheduler=cluster.scheduler_address)
        else:
            from sdfprep.pipeline.scheduling import LocalPool
            pool = LocalPool({workers})  # W pinned processes (also for W = 1)
            kw = dict(executor=pool)
        t = time.perf_counter()
        r = run_build(reader, cfg, {out!r}, **kw)
        dt = time.perf_counter() - t
        if {dask!r}:
            cluster.close()
        else:
            pool.shutdown()
        print(json.dumps(dict(seconds=dt, startup=startup, total=r.total, kept=r.kept,
                              failed=r.failed)))
""")


def run(syn, out, workers, dask, shard):
    code = CHILD.format(root=str(ROOT), obman=str(syn.obman_root), shapenet=str(syn.shapenet_root),
                        mano=str(syn.mano_root), out=str(out), workers=workers, dask=dask,
                        shard=shard)
    script = out.parent / f"child-{out.name}.py"  # a file: LocalCluster's workers spawn
    script.write_text(code)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(res.stderr[-3000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)

    from sdfprep.synthetic.obman import write_synthetic_obman

    tmp = Path(tempfile.mkdtemp(prefix="sdfprep-bench-cluster-"))
    try:
        syn = write_synthetic_obman(tmp / "data", n_samples=args.samples, seed=1)
        warm = run(syn, tmp / "warm", 1, False, shard=args.samples)
        cache = tmp / "warm" / "cache"
        shard = max(1, args.samples // 8)
        results = {}
        for label, workers, dask in (("local pool", 1, False), ("local pool", 2, False),
                                     ("LocalCluster", 1, True), ("LocalCluster", 2, True)):
            out = tmp / f"{'dask' if dask else 'pool'}{workers}"
            out.mkdir()
            shutil.copytree(cache, out / "cache")
            results[(label, workers)] = run(syn, out, workers, dask, shard)
        print(f"synthetic ObMan, {args.samples} samples ({warm['kept']} kept), shards of "
              f"{shard}, double-sided results cached per model "
              f"(cold build {warm['seconds']:.1f} s)\n")
        print(f"{'engine':>14}{'workers':>8}{'seconds':>9}{'samples/s':>11}"
              f"{'vs pool':>9}{'start-up':>10}")
        for (label, w), r in results.items():
            rate = r["total"] / r["seconds"]
            pool = results[("local pool", w)]
            ratio = rate / (pool["total"] / pool["seconds"])
            start = f"{r['startup']:.1f} s" if r["startup"] else "-"
            print(f"{label:>14}{w:>8}{r['seconds']:>9.2f}{rate:>11.2f}{ratio:>9.2f}{start:>10}")
        p1 = results[("local pool", 1)]
        d2 = results[("LocalCluster", 2)]
        print(f"\nLocalCluster 2 workers vs local pool 1 worker: "
              f"{(d2['total'] / d2['seconds']) / (p1['total'] / p1['seconds']):.2f}x")
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
