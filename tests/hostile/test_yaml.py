"""Hostile DexYCB YAML (issue 12, finding 3): alias bombs and oversized files are refused fast."""

from __future__ import annotations

import time

import pytest

from sdfprep.datasets.dexycb.splits import YAML_MAX_BYTES, load_yaml
from sdfprep.errors import DatasetError


def alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, levels):
        refs = ", ".join([f"*a{k - 1}"] * 9)
        lines.append(f"a{k}: &a{k} [{refs}]")
    return "\n".join(lines) + "\n"


def test_alias_bomb_is_refused_quickly(tmp_path):
    path = tmp_path / "meta.yml"
    path.write_text(alias_bomb())
    assert path.stat().st_size < 1000
    t = time.perf_counter()
    with pytest.raises(DatasetError, match="alias"):
        load_yaml(path, "DexYCB meta")
    assert time.perf_counter() - t < 2.0


def test_oversized_file_is_refused(tmp_path):
    path = tmp_path / "meta.yml"
    path.write_text("x: " + "1" * (YAML_MAX_BYTES + 10) + "\n")
    with pytest.raises(DatasetError, match="larger than"):
        load_yaml(path, "DexYCB meta")


def test_a_few_aliases_and_python_tuples_still_load(tmp_path):
    path = tmp_path / "meta.yml"
    path.write_text("base: &b [1, 2]\nother: *b\nt: !!python/tuple [1, 2]\n")
    assert load_yaml(path) == {"base": [1, 2], "other": [1, 2], "t": (1, 2)}
