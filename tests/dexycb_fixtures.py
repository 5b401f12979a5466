"""Fixtures for the DexYCB tests: synthetic trees written to temporary folders.

No DexYCB or MANO data enters the repository; every tree is generated at run time.

* ``dexycb_full``: the official structure (10 subjects x 100 sequences x 8 cameras), 1-2
  frames per sequence (different lengths exercise the index arithmetic). Used by the split
  tests, which need the toolkit's index.
* ``dexycb_small``: 2 subjects x 10 sequences x 8 cameras x 2 frames (read with
  ``strict=False``), with left-handed blocks and every frame kind; used by the reader and
  filter tests.
"""

from __future__ import annotations

import pytest

from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
from sdfprep.synthetic.dexycb import write_synthetic_dexycb


@pytest.fixture(scope="session")
def dexycb_full(tmp_path_factory):
    root = tmp_path_factory.mktemp("dexycb_full")
    return write_synthetic_dexycb(root, frames_per_sequence=1, extra_frames=1, seed=3)


def _has_everything(tree) -> bool:
    sides = {i.side for i in tree.seq_info.values()}
    kinds = {e.kind for e in tree.pool.values()}
    return sides == {"right", "left"} and len(kinds) == 4


@pytest.fixture(scope="session")
def dexycb_small(tmp_path_factory):
    for seed in range(20):  # deterministic: the first seed giving both sides and all kinds
        root = tmp_path_factory.mktemp(f"dexycb_small_{seed}")
        tree = write_synthetic_dexycb(root, frames_per_sequence=2, seed=seed, subjects=2,
                                      sequences=10, left_fraction=0.5)
        if _has_everything(tree):
            return tree
    raise RuntimeError("no seed gave both hand sides and all frame kinds")


def small_reader(tree, setup="s0", subset="train", sides=("right",)) -> DexYCBReader:
    return DexYCBReader(DexYCBConfig(tree.root, tree.mano_root, setup, subset, sides,
                                     strict=False))
