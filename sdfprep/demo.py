"""The embedded demo: a small synthetic ObMan tree, built and summarised.

Needs no dataset and no MANO download. It writes, under ``out_dir``:

* ``data/``: a synthetic ObMan tree laid out exactly like the real release
  (``obman/train/{rgb,rgb_hand,rgb_obj,segm,depth,meta}``), ShapeNet-like models
  (``shapenet/<synset>/<model>/models/model_normalized.obj``, as messy as ShapeNetCore.v2:
  most stored two-sided (every triangle with a reversed twin, in various orders, on shared
  or duplicated positions), flipped faces, loose overlapping parts, a doubled knife sheet and
  an open zero-thickness bowl that the double-sided test rejects, one model with more than
  32,767 vertices and a messy open 29k-face camera; see
  :mod:`sdfprep.synthetic.obman`) and the MANO-structured stand-in
  (``mano/MANO_RIGHT.pkl``). The statistics show the twin faces found and turned outwards;
* ``build/``: the output of ``build-obman`` on it (shards, manifest, scale factors).

It is the same code path as a real build: only the input tree is synthetic.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from ._files import Target
from .datasets.obman import ObManReader
from .pipeline.config import BuildConfig
from .pipeline.run import run_build
from .stats import compute_stats
from .synthetic.obman import write_synthetic_obman

log = logging.getLogger(__name__)


def build_synthetic_obman(root: str | os.PathLike, n_samples: int, config: BuildConfig,
                          *, seed: int = 0, workers: int = 1, build_name: str = "out",
                          progress=None, overwrite: bool = False):
    """Write a synthetic ObMan tree under ``root/data`` and build it into ``root/<build_name>``.

    The factory the demo, the benchmarks and the tests share: any size, any build config.

    Returns
    -------
    (SyntheticObMan, Path, BuildReport)
        The tree's paths and ground truth, the build's output directory, the build report.
    """
    root = Path(root)
    target = Target(root)
    for name in ("data", build_name):  # neither folder may be a link planted in root
        target.dir(name)
    synthetic = write_synthetic_obman(root / "data", n_samples=n_samples, split="train",
                                      seed=seed)
    out = root / build_name
    report = run_build(ObManReader(synthetic.config()), config, out, workers=workers,
                       progress=progress, overwrite=overwrite)
    return synthetic, out, report


def run_demo(out_dir: str | os.PathLike, n_samples: int = 24, workers: int = 2, seed: int = 0,
             progress=None, config: BuildConfig | None = None, pictures: bool = True) -> dict:
    """Write a synthetic ObMan tree, build it, and return the build's statistics.

    With ``pictures``, also draw the first kept sample's card (``out_dir/card.png``,
    :func:`sdfprep.pictures.sample_card`) and the statistics (``out_dir/stats.png``,
    :func:`sdfprep.stats.plot_stats`); without matplotlib they are skipped (logged).

    Returns
    -------
    dict
        ``{"data": path, "build": path, "report": BuildReport, "stats": dict, "card": path
        or None, "stats_plot": path or None, "pictures_skipped": why or None}``.
    """
    out = Path(out_dir)
    data = out / "data"
    _, _, report = build_synthetic_obman(
        out, n_samples, config or BuildConfig(seed=seed, shard_size=8), seed=seed,
        workers=workers, build_name="build", progress=progress, overwrite=True)
    stats = compute_stats(out / "build", check=True)
    log.info("demo: data in %s, build in %s", data, out / "build")
    result = {"data": str(data), "build": str(out / "build"), "report": report, "stats": stats,
              "card": None, "stats_plot": None, "pictures_skipped": None}
    if pictures:
        result.update(_demo_pictures(out, stats))
    return result


def _demo_pictures(out: Path, stats: dict) -> dict:
    """The first kept sample's card and the statistics plot of the demo build."""
    from .errors import MissingDependencyError
    from .pictures import sample_card
    from .stats import plot_stats
    from .store import Manifest

    kept = Manifest.load(out / "build").kept()
    if not kept:
        return {"pictures_skipped": "the demo build kept no sample"}
    try:
        card = sample_card(out / "build", kept[0][0], out / "card.png")
        plot = plot_stats(stats, out / "stats.png")
    except MissingDependencyError as exc:
        log.warning("demo pictures skipped: %s", exc)
        return {"pictures_skipped": str(exc)}
    return {"card": str(card.path), "stats_plot": str(plot.path)}
