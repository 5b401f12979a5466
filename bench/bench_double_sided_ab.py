"""A/B of the double-sided test: this checkout against another git revision, in one process.

Run:  .venv/bin/python bench/bench_double_sided_ab.py --against REV [--repeat 3]
      .venv/bin/python bench/bench_double_sided_ab.py --vs-robust

The module ``sdfprep/geometry/double_sided.py`` of ``REV`` is loaded next to the current one
(``git show``), and both test the benchmark's ~10k, ~30k and open ~10k mugs alternately, one
thread, process CPU time. Prints each time and the median ratio new / old: on a noisy machine
the ratio of alternating runs is the figure to trust. Also prints both observation counts,
which differ only if the revisions define the counts differently.

``--vs-robust`` instead compares, at the default resolution, the release's scheme (fast rays,
robust re-casts of back-face hits) with Embree's robust traversal for every ray: counts and
times of both on the same meshes.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import mug, open_variant  # noqa: E402

import sdfprep  # noqa: E402

sdfprep.pin_threads(1)


def load_revision(rev: str):
    src = subprocess.run(["git", "show", f"{rev}:sdfprep/geometry/double_sided.py"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    # as a sibling module, so its relative imports resolve inside sdfprep.geometry
    path = ROOT / "sdfprep" / "geometry" / "_double_sided_ab_old.py"
    path.write_text(src)
    try:
        spec = importlib.util.spec_from_file_location("sdfprep.geometry._double_sided_ab_old",
                                                      path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
    finally:
        path.unlink()
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="git revision to compare with")
    ap.add_argument("--vs-robust", action="store_true",
                    help="compare with robust traversal for every ray instead")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from sdfprep.geometry import double_sided as new

    m10 = mug(256, 96, 48, [0.0, 0.0, 0.0])
    cases = {"~10k faces": m10, "~30k faces": mug(512, 192, 72, [0.0, 0.0, 0.0]),
             "~10k faces, open": open_variant(*m10)}
    if args.vs_robust:
        cases = {"~1k faces": mug(64, 24, 16, [0.0, 0.0, 0.0]), **cases,
                 "~10k faces, one face removed": (m10[0], m10[1][1:])}
        config = new.DoubleSidedConfig()
        print("(observations, wrong observations, bad triangles); 1 thread, CPU seconds")
        for name, (v, f) in cases.items():
            v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
            t = time.process_time()
            a = new._observe(v, f, config)
            ta = time.process_time() - t
            t = time.process_time()
            b = new._observe(v, f, config, traversal="robust")
            tb = time.process_time() - t
            print(f"{name:30s} release {a} {ta:.2f} s | robust {b} {tb:.2f} s | difference "
                  f"{tuple(x - y for x, y in zip(a, b, strict=True))}")
        return 0
    if not args.against:
        ap.error("give --against REV or --vs-robust")
    old = load_revision(args.against)
    print(f"new = this checkout, old = {args.against}; 1 thread, CPU seconds")
    for name, (v, f) in cases.items():
        times = {"old": [], "new": []}
        counts = {}
        for _ in range(args.repeat):
            for label, mod in (("old", old), ("new", new)):
                t = time.process_time()
                r = mod.double_sided_test(v, f)
                times[label].append(time.process_time() - t)
                counts[label] = (r.observations, r.wrong_observations, r.bad_triangles)
        ratio = np.median(times["new"]) / np.median(times["old"])
        print(f"{name:18s} old {np.round(times['old'], 3).tolist()} new "
              f"{np.round(times['new'], 3).tolist()}  median new/old {ratio:.3f}")
        print(f"{'':18s} counts old {counts['old']} new {counts['new']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
