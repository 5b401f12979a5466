"""Bytes per stored sample for each ``--precision``, on one small synthetic ObMan build.

Run:  .venv/bin/python bench/bench_storage.py [--samples 8]

Builds the same synthetic ObMan tree (images embedded) once per precision and prints the
shard bytes divided by the kept samples. The datasets are synthetic stand-ins, so compare the
precisions with each other; ``bench_build.py`` gives the default's figure on a larger build.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from sdfprep.datasets.obman import ObManReader
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import PRECISIONS, BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.synthetic.obman import write_synthetic_obman

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=8)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        syn = write_synthetic_obman(tmp / "data", n_samples=args.samples)
        reader = ObManReader(syn.config())
        print(f"{'precision':10s} {'kept':>5s} {'MB per stored sample':>21s}")
        for precision in PRECISIONS:
            out = tmp / precision
            run_build(reader, BuildConfig(shard_size=args.samples, precision=precision,
                                          double_sided=DoubleSidedConfig(views=20,
                                                                         resolution=100)),
                      out, workers=1)
            m = json.loads((out / "manifest.json").read_text())
            kept = sum(1 for st in m["samples"]["status"] if st == "kept")
            size = sum(p.stat().st_size for p in (out / "shards").glob("*.h5"))
            print(f"{precision:10s} {kept:5d} {size / max(kept, 1) / 1e6:21.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
