"""Hostile DexYCB YAML (issue 12, finding 3): alias bombs, expansion, deep nesting, long scalars
and oversized files are refused fast, from the parser's events, before anything is built."""

from __future__ import annotations

import time

import pytest

from sdfprep.datasets.dexycb.splits import (
    YAML_MAX_ALIASES,
    YAML_MAX_BYTES,
    YAML_MAX_DEPTH,
    YAML_MAX_NODES,
    YAML_MAX_SCALAR_CHARS,
    load_yaml,
)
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


def expanding_aliases(levels: int) -> str:
    """3**levels scalars through 3 aliases a level: 36 aliases for 12 levels (531k nodes),
    within YAML_MAX_ALIASES."""
    lines = ["l0: &l0 [1, 1, 1]"]
    lines += [f"l{k}: &l{k} [*l{k - 1}, *l{k - 1}, *l{k - 1}]" for k in range(1, levels)]
    return "\n".join(lines) + "\n"


def test_aliases_expanding_past_the_node_bound_are_refused(tmp_path):
    path = tmp_path / "mano.yml"
    path.write_text(expanding_aliases(12))
    assert expanding_aliases(12).count("*") <= YAML_MAX_ALIASES
    with pytest.raises(DatasetError, match=f"more than {YAML_MAX_NODES} YAML nodes"):
        load_yaml(path, "MANO calibration")
    path.write_text(expanding_aliases(5))  # 243 scalars: fine
    assert len(load_yaml(path)["l4"]) == 3


def test_nesting_deeper_than_any_dexycb_file_is_refused(tmp_path):
    path = tmp_path / "meta.yml"
    path.write_text("a: " + "[" * (YAML_MAX_DEPTH + 1) + "]" * (YAML_MAX_DEPTH + 1) + "\n")
    with pytest.raises(DatasetError, match="deep"):
        load_yaml(path)
    path.write_text("a: " + "[" * (YAML_MAX_DEPTH - 1) + "]" * (YAML_MAX_DEPTH - 1) + "\n")
    load_yaml(path)


def test_a_scalar_longer_than_any_dexycb_value_is_refused(tmp_path):
    path = tmp_path / "meta.yml"
    path.write_text("num_frames: " + "1" * (YAML_MAX_SCALAR_CHARS + 1) + "\n")
    with pytest.raises(DatasetError, match="characters"):
        load_yaml(path)


def test_the_real_layouts_still_load(tmp_path):
    """meta.yml, an intrinsics file and the extrinsics file with its !!python/tuple rows."""
    path = tmp_path / "extrinsics.yml"
    row = "!!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]"
    path.write_text(f"extrinsics:\n  '836212060125': {row}\nmaster: '932122062010'\n")
    assert len(load_yaml(path)["extrinsics"]["836212060125"]) == 12
    path.write_text("color: {fx: 615.1, fy: 615.2, ppx: 320.5, ppy: 240.5}\n"
                    "depth: {fx: 385.0, fy: 385.0, ppx: 320.0, ppy: 240.0}\n")
    assert load_yaml(path)["color"]["fx"] == 615.1
    path.write_text("serials: ['836212060125', '839512060362']\nnum_frames: 72\n"
                    "ycb_ids: [1, 7, 14]\nycb_grasp_ind: 1\nmano_sides: [right]\n"
                    "mano_calib: [20200709_153254_subject-01_right]\n")
    assert load_yaml(path)["num_frames"] == 72
