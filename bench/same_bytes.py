"""Same bytes? Fingerprint every stored value of a small synthetic build, for refactors.

Builds one synthetic ObMan tree (10 samples, 3 shards, 2 workers) with whatever ``sdfprep``
is importable and prints, per shard, ``content_sha256`` and a sha256 over every HDF5 dataset
except ``samples/seconds`` (timings), then the manifest's counts and scale factor. Run it
with two trees and compare the outputs (a refactor that must not change the output stores
identical lines)::

    git worktree add /tmp/before <commit>
    PYTHONPATH=/tmp/before .venv/bin/python bench/same_bytes.py > before.txt
    .venv/bin/python bench/same_bytes.py > after.txt && diff before.txt after.txt

Run it from outside the checkout's root (``cd /tmp``) so that ``PYTHONPATH`` decides which
tree is imported; the first stderr line names it.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np


def main() -> int:
    import sdfprep
    from sdfprep.datasets.obman import ObManReader
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.synthetic.obman import write_synthetic_obman

    print("sdfprep from", sdfprep.__file__, file=sys.stderr)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        tree = write_synthetic_obman(tmp / "tree", n_samples=10, split="train", seed=0)
        run_build(ObManReader(tree.config()), BuildConfig(shard_size=4), tmp / "out", workers=2)
        for p in sorted((tmp / "out" / "shards").glob("*.h5")):
            with h5py.File(p, "r") as f:
                h = hashlib.sha256()

                def visit(name, obj, h=h):
                    if isinstance(obj, h5py.Dataset) and name != "samples/seconds":
                        h.update(name.encode())
                        h.update(np.ascontiguousarray(obj[()]).tobytes())

                f.visititems(visit)
                print(p.name, f.attrs["content_sha256"], int(f.attrs["n_samples"]),
                      "all-datasets", h.hexdigest()[:16])
        m = json.loads((tmp / "out" / "manifest.json").read_text())
        print("counts", json.dumps(m["counts"], sort_keys=True), "scale", m["scale_factor"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
