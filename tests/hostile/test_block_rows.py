"""Forged or damaged block tables (issue 12, finding 5) are refused by every reader."""

from __future__ import annotations

import shutil

import h5py
import pytest

from sdfprep.errors import DatasetError
from sdfprep.export import export
from sdfprep.stats import check_output, compute_stats


def forge(build, tmp_path, edit):
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    shard = next((copy / "shards").glob("*.h5"))
    with h5py.File(shard, "r+") as f:
        b = f["block_rows"][()]
        edit(b, len(f["points"]))
        f["block_rows"][...] = b
    return copy, shard


EDITS = {
    "negative start": lambda b, n: b.__setitem__((0, 0, 0), -500),
    "start after stop": lambda b, n: b.__setitem__((0, 1, 0), b[0, 1, 1] + 500),
    "stop past the end": lambda b, n: b.__setitem__((1, 3, 1), n + 7),
    "overlapping blocks": lambda b, n: b.__setitem__((0, 1, 0), b[0, 0, 0]),
    "off a chunk boundary": lambda b, n: b.__setitem__((0, 2, 0), b[0, 2, 0] + 3),
}


@pytest.mark.parametrize("name", list(EDITS))
def test_forged_block_rows_are_a_clear_error(small_build, tmp_path, name):
    build, shard = forge(small_build, tmp_path, EDITS[name])
    with pytest.raises(DatasetError, match="block_rows") as e:
        export(build, tmp_path / "to", format="alignsdf", images=False)
    assert shard.name in str(e.value)
    with pytest.raises(DatasetError, match="block_rows"):
        compute_stats(build)
    report = check_output(build)  # the checker reports instead of crashing
    assert not report["ok"] and any("block" in p or "sha256" in p or "hash" in p
                                    for p in report["problems"])
    torch = pytest.importorskip("torch")  # noqa: F841
    from sdfprep.train import HandObjectSDFDataset

    with pytest.raises(DatasetError, match="block_rows"):
        HandObjectSDFDataset(build, augment=False, image=False)[0]


def test_stats_check_runs_first_and_names_what_it_found(small_build, tmp_path, capsys):
    from sdfprep.cli.main import main

    build, shard = forge(small_build, tmp_path, EDITS["stop past the end"])
    assert main(["stats", str(build), "--check"]) == 1
    err = capsys.readouterr().err
    assert "statistics failed" in err and "block_rows" in err and "problem(s)" in err
