"""The embedded demo: a small synthetic ObMan tree, built and summarised.

Needs no dataset and no MANO download. It writes, under ``out_dir``:

* ``data/``: a synthetic ObMan tree laid out exactly like the real release
  (``obman/train/{rgb,rgb_hand,rgb_obj,segm,depth,meta}``), ShapeNet-like models
  (``shapenet/<synset>/<model>/models/model_normalized.obj``: closed, multi-part with
  overlapping parts, one open zero-thickness bowl that the double-sided test rejects, one with
  more than 32,767 vertices) and the MANO-structured stand-in (``mano/MANO_RIGHT.pkl``);
* ``build/``: the output of ``build-obman`` on it (shards, manifest, scale factors).

It is the same code path as a real build: only the input tree is synthetic.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from .build.config import BuildConfig
from .build.runner import run_build
from .datasets.obman import ObManReader
from .datasets.synthetic_obman import write_synthetic_obman
from .stats import compute_stats

log = logging.getLogger(__name__)


def run_demo(out_dir: str | os.PathLike, n_samples: int = 24, workers: int = 2, seed: int = 0,
             progress=None, config: BuildConfig | None = None) -> dict:
    """Write a synthetic ObMan tree, build it, and return the build's statistics.

    Returns
    -------
    dict
        ``{"data": path, "build": path, "report": BuildReport, "stats": dict}``.
    """
    out = Path(out_dir)
    data = out / "data"
    synthetic = write_synthetic_obman(data, n_samples=n_samples, split="train", seed=seed)
    reader = ObManReader(synthetic.config())
    config = config or BuildConfig(seed=seed, shard_size=8)
    report = run_build(reader, config, out / "build", workers=workers, progress=progress,
                       overwrite=True)
    stats = compute_stats(out / "build", check=True)
    log.info("demo: data in %s, build in %s", data, out / "build")
    return {"data": str(data), "build": str(out / "build"), "report": report, "stats": stats}
