"""Malformed build files (issue 12, finding 8): clear errors naming the file, no tracebacks."""

from __future__ import annotations

import json
import shutil

import pytest

from sdfprep.errors import DatasetError
from sdfprep.export import export
from sdfprep.stats import compute_stats


def _set(m, path, value):
    *head, last = path
    for k in head:
        m = m[k]
    m[last] = value


CASES = {
    "a list": lambda m: [],
    "no samples": lambda m: {k: v for k, v in m.items() if k != "samples"},
    "columns differ": lambda m: (_set(m, ("samples", "id"), m["samples"]["id"][:1]), m)[1],
    "bogus status": lambda m: (_set(m, ("samples", "status", 0), "maybe"), m)[1],
    "absolute shard file": lambda m: (_set(m, ("shards", 0, "file"), "/etc/passwd"), m)[1],
    "kept without a row": lambda m: (_set(m, ("samples", "row", 0), None), m)[1],
}


def tampered(build, tmp_path, edit):
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    m = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps(edit(m)))
    return copy


@pytest.mark.parametrize("name", list(CASES))
def test_malformed_manifest_is_a_clear_error(small_build, tmp_path, name):
    build = tampered(small_build, tmp_path, CASES[name])
    for call in (lambda: compute_stats(build),
                 lambda: export(build, tmp_path / "to", format="alignsdf", images=False)):
        with pytest.raises(DatasetError, match="manifest"):
            call()


def test_row_past_the_shard_is_a_clear_error(small_build, tmp_path):
    build = tampered(small_build, tmp_path,
                     lambda m: (_set(m, ("samples", "row", 0), 99), m)[1])
    with pytest.raises(DatasetError, match="row 99 does not exist"):
        export(build, tmp_path / "to", format="alignsdf", images=False)


def test_corrupt_scale_factors_is_a_clear_error(small_build, tmp_path):
    copy = tmp_path / "build"
    shutil.copytree(small_build, copy)
    (copy / "scale_factors.json").write_text("{not json")
    pytest.importorskip("torch")
    from sdfprep.train import HandObjectSDFDataset

    with pytest.raises(DatasetError, match="scale_factors.json"):
        HandObjectSDFDataset(copy)
