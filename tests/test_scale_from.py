"""A test split is normalised with its train split's scale factor (issue 13, item 7)."""

from __future__ import annotations

import json
import logging

import pytest

from sdfprep.errors import ConfigError
from sdfprep.export import export
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import _compare_with_paper, run_build
from sdfprep.store import scale_factor_of

from .pipeline_fixtures import ToyReader


@pytest.fixture(scope="module")
def other_build(tmp_path_factory):
    """A second toy build (one can) whose scale factor differs from small_build's."""
    out = tmp_path_factory.mktemp("train_build") / "out"
    run_build(ToyReader(n=1, objects=("can",)),
              BuildConfig(shard_size=1, double_sided=DoubleSidedConfig(views=20, resolution=80)),
              out)
    return out


def test_dataset_takes_the_scale_factor_of_another_build(small_build, other_build):
    pytest.importorskip("torch")
    from sdfprep.train import HandObjectSDFDataset

    own, train = scale_factor_of(small_build), scale_factor_of(other_build)
    assert own != pytest.approx(train)
    assert HandObjectSDFDataset(small_build, image=False).scale_factor == own
    ds = HandObjectSDFDataset(small_build, image=False, scale_from=other_build)
    assert ds.scale_factor == train
    with pytest.raises(ConfigError, match="not both"):
        HandObjectSDFDataset(small_build, image=False, scale_from=other_build, scale_factor=7.0)


def test_export_records_the_train_splits_factor(small_build, other_build, tmp_path):
    export(small_build, tmp_path / "a", images=False)
    export(small_build, tmp_path / "b", images=False, scale_from=other_build)
    a = json.loads((tmp_path / "a" / "sdfprep_scale_factor.json").read_text())
    b = json.loads((tmp_path / "b" / "sdfprep_scale_factor.json").read_text())
    assert a["scale_factor"] == scale_factor_of(small_build)
    assert b["scale_factor"] == scale_factor_of(other_build)
    assert b["from_build"] == str(other_build)


def test_a_full_split_far_from_the_papers_factor_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="sdfprep.pipeline.run"):
        _compare_with_paper("obman", 7.018621123357809 * 1.04)  # within 5 %
        assert not caplog.records
        _compare_with_paper("obman", 5.25)
    assert len(caplog.records) == 1 and "-25.2 %" in caplog.records[0].getMessage()
    caplog.clear()
    _compare_with_paper("toy", 1.0)  # no published value
    assert not caplog.records
    with caplog.at_level(logging.WARNING, logger="sdfprep.pipeline.run"):
        _compare_with_paper("obman", 5.25, kept=999)  # a small tree (the demo): not compared
        assert not caplog.records
        _compare_with_paper("obman", 5.25, kept=1000)
    assert len(caplog.records) == 1
