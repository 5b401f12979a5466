"""A small, clean build (built once per session) that tests read or copy and then damage."""

from __future__ import annotations

import pytest

from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build

from .pipeline_fixtures import ToyReader


@pytest.fixture(scope="session")
def small_build(tmp_path_factory):
    """A 2-sample build (mug, can) in one shard; copy it before changing anything."""
    out = tmp_path_factory.mktemp("small_build") / "out"
    run_build(ToyReader(n=2, objects=("mug", "can")),
              BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(views=20, resolution=80)),
              out)
    return out


@pytest.fixture(scope="session")
def obman_train_data(tmp_path_factory):
    """A synthetic ObMan build with images and 8 kept samples (11 generated, 3 double-sided
    objects rejected), for the training tests: ``(build_dir, SyntheticObMan)``. Read-only."""
    from sdfprep.demo import build_synthetic_obman

    syn, out, report = build_synthetic_obman(
        tmp_path_factory.mktemp("obman_train"), 11,
        BuildConfig(shard_size=4, double_sided=DoubleSidedConfig(views=20, resolution=100)))
    assert report.kept == 8, report
    return out, syn


@pytest.fixture(scope="session")
def obman_train_build(obman_train_data):
    """``(build_dir, mano_root)`` of :func:`obman_train_data`."""
    out, syn = obman_train_data
    return out, syn.mano_root
