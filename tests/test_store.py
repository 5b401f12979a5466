"""The store package: the schema has one definition, records are typed and versioned."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import fields
from pathlib import Path

import pytest

from sdfprep.errors import DatasetError
from sdfprep.store import (
    SAMPLE_FIELDS,
    BuildLayout,
    Manifest,
    SampleEntry,
    ScaleSummary,
    ShardRecord,
    StoredSample,
    open_shard,
)
from sdfprep.store.records import check_relative

DOCS = Path(__file__).resolve().parents[1] / "docs" / "format.md"


def _documented_fields() -> set[str]:
    """Names in the per-sample table of docs/format.md (`a`, `b` | shape | ...)."""
    text = DOCS.read_text()
    table = text.split("### Per-sample arrays")[1].split("###")[0]
    names = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            names |= set(re.findall(r"`([a-z_0-9]+)`", line.split("|")[1]))
    return names


def test_stored_fields_are_the_documented_schema():
    assert set(SAMPLE_FIELDS) == _documented_fields()
    # every field of StoredSample is either a stored per-sample field or a point array/payload
    others = {f.name for f in fields(StoredSample)} - set(SAMPLE_FIELDS)
    assert others == {"points", "hand_triangle", "point_labels", "block_sizes", "image", "extra"}


def test_a_shard_holds_exactly_the_stored_fields(small_build):
    with open_shard(BuildLayout(small_build).shard_path(0)) as f:
        assert set(f["samples"]) == set(SAMPLE_FIELDS)
        for name, (shape, dt) in SAMPLE_FIELDS.items():
            assert f["samples"][name].shape[1:] == shape and f["samples"][name].dtype == dt


def test_layout_names_every_file(small_build):
    layout = BuildLayout(small_build)
    for p in (layout.manifest, layout.scale_factors, layout.build_json, layout.marker,
              layout.shard_path(0), layout.record_path(0)):
        assert p.is_file(), p
    assert layout.shard_file(0) == "shards/shard-00000.h5"
    assert layout.is_shard_file("shard-00012.json") and not layout.is_shard_file("x.h5")
    assert layout.is_shard_temporary("shard-00001.h5.tmp-12-ab")


def test_records_round_trip(small_build):
    layout = BuildLayout(small_build)
    m = Manifest.load(small_build)
    on_disk = json.loads(layout.manifest.read_text())
    assert m.to_dict() == on_disk
    rec = ShardRecord.load(layout.record_path(0))
    assert rec.to_dict() == json.loads(layout.record_path(0).read_text())
    assert [e.status for e in rec.samples] == ["kept", "kept"]
    sf = ScaleSummary.load(layout.scale_factors)
    assert sf.to_dict() == json.loads(layout.scale_factors.read_text())
    assert sf.scale_factor == m.scale_factor > 0
    assert [sid for sid, _, _ in m.kept()] == m.samples["id"]


@pytest.mark.parametrize("name,what", [("manifest.json", "manifest"),
                                       ("scale_factors.json", "scale factor file"),
                                       ("shards/shard-00000.json", "shard record")])
def test_a_newer_format_version_is_refused_with_a_clear_message(small_build, tmp_path, name,
                                                                 what):
    copy = tmp_path / "b"
    shutil.copytree(small_build, copy)
    d = json.loads((copy / name).read_text())
    d["format_version"] = 99
    (copy / name).write_text(json.dumps(d))
    load = {"manifest.json": lambda: Manifest.load(copy),
            "scale_factors.json": lambda: ScaleSummary.load(copy / name),
            "shards/shard-00000.json": lambda: ShardRecord.load(copy / name)}[name]
    with pytest.raises(DatasetError, match=f"{what} format version 99 is newer than this "
                                           "sdfprep reads"):
        load()


def test_a_record_of_another_kind_is_refused(small_build):
    d = json.loads(BuildLayout(small_build).manifest.read_text())
    d["format"] = "sdfprep-shard-record"
    with pytest.raises(DatasetError, match="not the manifest"):
        Manifest.from_dict(d, "m.json")


def test_records_without_version_fields_read_as_version_1(small_build):
    rec = json.loads(BuildLayout(small_build).record_path(0).read_text())
    del rec["format"], rec["format_version"]
    assert ShardRecord.from_dict(rec, "old.json").ids == rec["ids"]
    sf = json.loads(BuildLayout(small_build).scale_factors.read_text())
    del sf["format"], sf["format_version"]
    assert ScaleSummary.from_dict(sf, "old.json").scale_factor == sf["scale_factor"]


def test_record_schema_errors_name_the_file():
    with pytest.raises(DatasetError, match="r.json: sample 'x': field 'status' is 'maybe'"):
        SampleEntry.from_dict({"id": "x", "status": "maybe"}, "r.json")
    with pytest.raises(DatasetError, match="r.json: sample 'x': field 'row' is -1, it must be"):
        SampleEntry.from_dict({"id": "x", "status": "kept", "row": -1}, "r.json")
    with pytest.raises(DatasetError, match="do not match its ids"):
        ShardRecord.from_dict({"shard_index": 0, "file": "shards/shard-00000.h5", "ids": ["a"],
                               "samples": [{"id": "b", "status": "failed", "reason": "x"}]},
                              "r.json")
    with pytest.raises(DatasetError, match="not a positive number"):
        ScaleSummary.from_dict({"scale_factor": -2.0}, "s.json")


@pytest.mark.parametrize("name", ["/etc/passwd", "../x.h5", "shards/../../x.h5",
                                  "shards\\..\\x.h5", ""])
def test_record_files_must_stay_inside_the_build(name):
    with pytest.raises(DatasetError, match="r.json"):
        check_relative(name, "r.json")
