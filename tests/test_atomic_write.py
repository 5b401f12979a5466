"""sdfprep._files: the one whole-file atomic writer."""

from __future__ import annotations

import json

import pytest

from sdfprep._files import atomic_write, atomic_write_json


def test_atomic_write_replaces_whole_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")
    assert atomic_write(p, b"new contents") == p
    assert p.read_bytes() == b"new contents"
    atomic_write_json(tmp_path / "b.json", {"x": 1}, fsync=False, sort_keys=True)
    assert json.loads((tmp_path / "b.json").read_text()) == {"x": 1}
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.bin", "b.json"]


def test_atomic_write_cleans_up_on_error(tmp_path, monkeypatch):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("sdfprep._files.os.replace", fail)
    with pytest.raises(OSError, match="disk full"):
        atomic_write(p, b"new")
    assert p.read_bytes() == b"old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.bin"]
