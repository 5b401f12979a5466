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
