"""Hostile build files (issue 12, finding 2): sample ids must not become paths outside --to."""

from __future__ import annotations

import json
import shutil

import pytest

from sdfprep.errors import DatasetError
from sdfprep.export import export


def files_under(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


@pytest.mark.parametrize("fmt", ["alignsdf", "gsdf-lmdb"])
@pytest.mark.parametrize("evil", ["../../evil", "/tmp/sdfprep-hostile-evil", "0000000a", ""])
def test_tampered_sample_id_is_refused_and_nothing_escapes(small_build, tmp_path, fmt, evil):
    if fmt == "gsdf-lmdb":
        pytest.importorskip("lmdb")
    build = tmp_path / "nest" / "deeper" / "build"
    shutil.copytree(small_build, build)
    m = json.loads((build / "manifest.json").read_text())
    m["samples"]["id"][0] = evil
    (build / "manifest.json").write_text(json.dumps(m))
    before = files_under(tmp_path)
    to = tmp_path / "nest" / "deeper" / "export"
    with pytest.raises(DatasetError, match="8-digit"):
        export(build, to, format=fmt)
    new = [p for p in files_under(tmp_path) if p not in before]
    assert new == []  # refused before a byte was written, inside --to or anywhere else


def test_clean_ids_still_export(small_build, tmp_path):
    res = export(small_build, tmp_path / "to", format="alignsdf")
    assert res["samples"] == 2
