"""Tampered records end in a clear error naming the file and the field, never a traceback
(issue 22, class 5).

Each case edits one record of a copy of a small clean build (or of a run, or a prediction
file) the way an attacker or a careless copy would, and runs every reader of that record:
``stats``, ``show``, ``export`` through the CLI (its one error boundary: exit code 1 or 2 and
one line naming the file; any other exception would escape ``main`` and fail the test), and
the training Dataset. Records: ``manifest.json`` (columns of the wrong type, a kept row past
its shard, deep nesting, not UTF-8, duplicate keys), shard attributes (``point_quantum`` text,
``n_samples`` disagreeing with the datasets, an attribute that is an array, a dataset of the
wrong dtype, ``meta_json`` not UTF-8 or nested deep), ``build.json`` (``obman_root: 5``), a
run's ``config.json`` and ``latest.pt`` (missing or wrong ``rng``, ``epoch`` text or 10**12),
``<id>_pred.json`` (deep nesting, NaN, duplicate keys).
"""

from __future__ import annotations

import json
import re
import shutil

import h5py
import numpy as np
import pytest
from sdfprep.cli.main import main

from sdfprep._records import nesting_depth, parse_json
from sdfprep.errors import ConfigError, DatasetError, TrainingError
from sdfprep.store import BuildLayout
from sdfprep.store.reader import ShardReader

DEEP = 100_000


def _copy(small_build, tmp_path):
    copy = tmp_path / "build"
    shutil.copytree(small_build, copy)
    return copy


def _edit_manifest(build, edit):
    path = build / "manifest.json"
    m = json.loads(path.read_text())
    out = edit(m)
    path.write_text(out if isinstance(out, str) else json.dumps(m))


def _set(*path_value):
    *path, value = path_value

    def edit(m):
        for k in path[:-1]:
            m = m[k]
        m[path[-1]] = value
    return edit


def _readers_refuse(build, tmp_path, capsys, match: str) -> None:
    """stats, show, export (CLI) and the Dataset all refuse ``build`` with one message that
    matches ``match`` and names no traceback."""
    from sdfprep.train import HandObjectSDFDataset

    for argv in (["stats", str(build)],
                 ["show", str(build), "00000000", "--out", str(tmp_path / "card.png")],
                 ["export", str(build), "--to", str(tmp_path / "to"), "--no-images"]):
        assert main(argv) in (1, 2), argv
        err = capsys.readouterr().err
        assert "Traceback" not in err and re.search(match, err), (argv, err)
    with pytest.raises(DatasetError, match=match):
        HandObjectSDFDataset(build, image=False)[0]


MANIFEST_COLUMNS = {
    "id an integer": (("samples", "id", 0, 5), r"manifest.json: samples: id\[0\] must be a"),
    "radius a string": (("samples", "inside_radius", 1, "far"), r"inside_radius\[1\] must be"),
    "twins a string": (("samples", "twins_object", 0, "x"), r"twins_object\[0\] must be a list"),
    "warnings a number": (("samples", "warnings", 0, 5), r"warnings\[0\] is 5"),
    "flag a number": (("samples", "flag", 0, 5), r"flag\[0\] must be a string"),
    "counts.kept text": (("counts", "kept", "two"), r"counts: field 'kept' must be an integer"),
    "shard bytes text": (("shards", 0, "bytes", "x"), r"shards\[0\]: field 'bytes'"),
    "dataset a number": (("dataset", 5), r"field 'dataset' must be a string"),
    "scale factor text": (("scale_factor", "x"), r"field 'scale_factor' must be a number"),
    "filter chain rows": (("filter_chain", [[1]]), r"filter_chain\[0\]"),
}


@pytest.mark.parametrize("case", list(MANIFEST_COLUMNS))
def test_manifest_field_of_the_wrong_type_names_file_and_field(small_build, tmp_path, capsys,
                                                               case):
    where, match = MANIFEST_COLUMNS[case]
    build = _copy(small_build, tmp_path)
    _edit_manifest(build, _set(*where))
    _readers_refuse(build, tmp_path, capsys, match)


def test_kept_row_past_its_shard_is_an_error_not_an_index_error(small_build, tmp_path, capsys):
    build = _copy(small_build, tmp_path)
    _edit_manifest(build, _set("samples", "row", 0, 99))
    _readers_refuse(build, tmp_path, capsys, r"row 99 does not exist")


def test_deeply_nested_manifest_is_refused_before_parsing(small_build, tmp_path, capsys):
    build = _copy(small_build, tmp_path)
    _edit_manifest(build, lambda m: json.dumps(m)[:-1] + ', "x": ' + "[" * DEEP + "]" * DEEP
                   + "}")
    _readers_refuse(build, tmp_path, capsys, r"manifest.json: the manifest nests 100001 levels")


@pytest.mark.parametrize("column", ["seconds", "inside_radius", "warnings", "twins_object"])
def test_manifest_without_a_further_column_still_reads(small_build, tmp_path, capsys, column):
    """A manifest written before one of the further columns existed still gives its
    statistics (a missing column is no value for any sample, not a KeyError)."""
    build = _copy(small_build, tmp_path)
    _edit_manifest(build, lambda m: m["samples"].pop(column))
    assert main(["stats", str(build)]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("raw, match", [
    (b'{"format": "sdfprep-manifest", "x": "\xff"}', r"not UTF-8 text \(byte 37\)"),
    (b'{"format": "sdfprep-manifest", "format": "sdfprep-manifest"}',
     r"has the key 'format' twice"),
    (b"\xef\xbb\xbf{}", r"byte-order mark"),
    (b'{"n": 1' + b"1" * 5000 + b"}", r"unreadable manifest \(ValueError"),
])
def test_manifest_bytes_are_checked_before_they_are_believed(small_build, tmp_path, capsys,
                                                             raw, match):
    build = _copy(small_build, tmp_path)
    (build / "manifest.json").write_bytes(raw)
    _readers_refuse(build, tmp_path, capsys, match)


def _set_attrs(build, **attrs):
    with h5py.File(BuildLayout(build).shard_path(0), "r+") as f:
        for k, v in attrs.items():
            f.attrs[k] = v


SHARD_ATTRS = {
    "point_quantum text": ({"point_quantum": "abc"}, r"'point_quantum' must be a finite number"),
    "point_quantum zero": ({"point_quantum": 0.0}, r"'point_quantum' is 0.0, not > 0"),
    "point_quantum nan": ({"point_quantum": np.nan}, r"'point_quantum' must be a finite"),
    "n_samples text": ({"n_samples": "x"}, r"'n_samples' must be an integer"),
    "n_samples past the datasets": ({"n_samples": 99}, r"block_rows is int64 \(2, 4, 2\)"),
    "dataset an array": ({"dataset": np.arange(3)}, r"'dataset' must be text, not an array"),
    "format_version text": ({"format_version": "two"}, r"'format_version' must be an integer"),
}


@pytest.mark.parametrize("case", list(SHARD_ATTRS))
def test_shard_attribute_of_the_wrong_type_names_file_and_attribute(small_build, tmp_path,
                                                                    capsys, case):
    attrs, match = SHARD_ATTRS[case]
    build = _copy(small_build, tmp_path)
    _set_attrs(build, **attrs)
    _readers_refuse(build, tmp_path, capsys, r"shard-00000.h5: .*" + match)


def test_shard_dataset_of_the_wrong_dtype_is_refused_on_open(small_build, tmp_path, capsys):
    build = _copy(small_build, tmp_path)
    with h5py.File(BuildLayout(build).shard_path(0), "r+") as f:
        del f["samples/joints_cam"]
        f["samples/joints_cam"] = np.zeros((2, 21, 3), "S4")
    _readers_refuse(build, tmp_path, capsys, r"dataset samples/joints_cam is \|S4 \(2, 21, 3\)")


def _replace_meta_json(build, row: int, blob: bytes) -> None:
    """Put ``blob`` as sample ``row``'s meta_json (the other rows kept, offsets rewritten)."""
    with h5py.File(BuildLayout(build).shard_path(0), "r+") as f:
        data, off = f["meta_json"][:].tobytes(), f["meta_json_offsets"][:]
        parts = [data[off[i]:off[i + 1]] for i in range(len(off) - 1)]
        parts[row] = blob
        new = np.frombuffer(b"".join(parts), np.uint8)
        f["meta_json"].resize((len(new),))
        f["meta_json"][:] = new
        f["meta_json_offsets"][:] = np.concatenate([[0], np.cumsum([len(p) for p in parts])])


@pytest.mark.parametrize("blob, match", [
    (b'{"object": "\xff\xfe"}', r"meta_json of sample row 0: the sample metadata is not UTF-8"),
    (b"[" * DEEP + b"]" * DEEP, r"meta_json of sample row 0: the sample metadata nests"),
    (b"[1, 2]", r"meta_json of sample row 0: a JSON list, not an object"),
])
def test_shard_meta_json_is_read_bounded_and_typed(small_build, tmp_path, capsys, blob,
                                                   match):
    build = _copy(small_build, tmp_path)
    _replace_meta_json(build, 0, blob)
    reader = ShardReader([BuildLayout(build).shard_path(0)])
    with pytest.raises(DatasetError, match=match):
        reader.meta_json(0, 0)
    assert reader.meta_json(0, 1)["object"] == "can"
    reader.close()
    assert main(["show", str(build), "00000000", "--out", str(tmp_path / "c.png")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "meta_json of sample row 0" in err, err


def _mark_obman(build, **reader):
    path = build / "build.json"
    d = json.loads(path.read_text())
    d["dataset"] = "obman"
    d["reader"] = {"obman_root": "/x", "shapenet_root": "/y", "mano_root": "/z", **reader}
    path.write_text(json.dumps(d))


@pytest.mark.parametrize("reader, match", [
    ({"obman_root": 5}, r"build.json: reader: field 'obman_root' must be a string or null, not 5"),
    ({"sides": "right"}, r"reader: field 'sides' must be a list"),
    ({"frame_step": 0}, r"reader: field 'frame_step' is 0, it must be >= 1"),
    ({"strict": "yes"}, r"reader: field 'strict' must be true or false"),
])
def test_build_json_fields_of_the_wrong_type_name_the_field(small_build, tmp_path, capsys,
                                                            reader, match):
    from sdfprep.pictures import reader_from_build

    build = _copy(small_build, tmp_path)
    _mark_obman(build, **reader)
    with pytest.raises(DatasetError, match=match):
        reader_from_build(build)
    rejected = tmp_path / "cards"
    assert main(["show", str(build), "--all", "--rejected", "--out", str(rejected)]) in (0, 1)
    assert "Traceback" not in capsys.readouterr().err


def test_build_json_of_the_wrong_type_stops_a_rebuild_naming_the_field(small_build, tmp_path):
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build

    from ..pipeline_fixtures import ToyReader

    build = _copy(small_build, tmp_path)
    d = json.loads((build / "build.json").read_text())
    d["split"] = ["train"]
    (build / "build.json").write_text(json.dumps(d))
    config = BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(views=20, resolution=80))
    with pytest.raises(ConfigError, match=r"build.json: field 'split' must be a string.*"
                                          r"--overwrite"):
        run_build(ToyReader(n=2, objects=("mug", "can")), config, build)


def test_evaluate_reads_build_json_typed(small_build, tmp_path, capsys):
    build = _copy(small_build, tmp_path)
    d = json.loads((build / "build.json").read_text())
    d["reader_options"] = {"sides": [1]}
    (build / "build.json").write_text(json.dumps(d))
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    rc = main(["evaluate", str(meshes), "--build", str(build), "--obman-root", str(tmp_path),
               "--shapenet-root", str(tmp_path), "--mano-root", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc in (1, 2) and "Traceback" not in err
    assert "build.json: reader_options: sides[0] must be a string" in err, err


@pytest.mark.parametrize("counts", [
    {"observations": 10, "wrong_observations": 0, "bad_triangles": 0, "triangles": 0},
    {"observations": 10, "wrong_observations": 11, "bad_triangles": 0, "triangles": 80},
    {"observations": "10", "wrong_observations": 0, "bad_triangles": 0, "triangles": 80},
    [1, 2, 3],
    "[" * DEEP + "]" * DEEP,
])
def test_tampered_double_sided_cache_file_is_ignored_and_recomputed(tmp_path, counts, caplog):
    """A build's cache of double-sided verdicts (``cache/double_sided/<hash>.json``) is read
    typed: a forged count (zero triangles divided by, more wrong observations than made)
    is logged and the verdict computed again, never a ZeroDivisionError."""
    from sdfprep.geometry.double_sided import DoubleSidedCache, DoubleSidedConfig

    from .. import geometry_fixtures as fx

    v, f = fx.sphere(1)
    config = DoubleSidedConfig(views=8, resolution=40)
    first = DoubleSidedCache(tmp_path, config=config).test(v, f)
    (path,) = tmp_path.glob("*.json")
    path.write_text(counts if isinstance(counts, str) else json.dumps(counts))
    again = DoubleSidedCache(tmp_path, config=config)
    assert again.test(v, f) == first and again.misses == 1
    assert "ignoring unreadable double-sided cache file" in caplog.text


# ----------------------------------------------------------------------- predictions


@pytest.mark.parametrize("text, match", [
    ('{"joints_cam": ' + "[" * DEEP + "]" * DEEP + "}", r"nests 100001 levels"),
    ('{"object_translation_wrist": [NaN, 0, 0]}', r"holds NaN"),
    ('{"joints_cam": null, "joints_cam": null}', r"has the key 'joints_cam' twice"),
    ('{"object_translation_wrist": [[0], 0, 0]}', r"object_translation_wrist is not numeric"),
])
def test_prediction_file_is_read_bounded_and_typed(tmp_path, text, match):
    from sdfprep.train.reconstruct import read_prediction

    (tmp_path / "00000001_pred.json").write_text(text)
    with pytest.raises(DatasetError, match="00000001_pred.json: .*" + match):
        read_prediction(tmp_path, "00000001")


# ----------------------------------------------------------------------- the bounded reader


def test_nesting_depth_ignores_brackets_inside_strings_and_escapes():
    assert nesting_depth(b'["[[[", {"a": "]]]"}]') == 2
    assert nesting_depth(b'["\\"[[[", "\\\\"]') == 1
    assert nesting_depth(b"[" * 40 + b"]" * 40) == 40
    # an escaped backslash before a quote ends the string: the bracket after it counts
    assert nesting_depth(b'["\\\\", [["x"]]]') == 3


def test_parse_json_policy():
    assert parse_json(b'{"a": NaN}', "f")["a"] != 0  # NaN read as a float where allowed
    with pytest.raises(ConfigError, match="f: unreadable record: it holds Infinity"):
        parse_json(b"[Infinity]", "f", constants=False, error=ConfigError)
    with pytest.raises(DatasetError, match="nests 33 levels deep, more than the 32"):
        parse_json(b"[" * 33 + b"]" * 33, "f")
    assert nesting_depth(b"[" * 32 + b"]" * 32) == 32
    parse_json(b"[" * 32 + b"]" * 32, "f")


# ----------------------------------------------------------------------- a run


@pytest.fixture(scope="module")
def one_epoch_run(obman_train_build, tmp_path_factory):
    """A 1-epoch run of the real model at CPU size (32 x 32 images), to tamper with."""
    import torch

    from sdfprep.train import TrainConfig, train

    build, mano = obman_train_build
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = tmp_path_factory.mktemp("tampered_run") / "run"
        cfg = TrainConfig(mano_root=str(mano), image_size=32, n_pos=8, n_neg=8, batch_size=4,
                          epochs=2, lr=1e-4, workers=0, seed=7, snapshot_every=None,
                          limit=4)
        train(build, run, cfg, stop_after_epoch=1)
    finally:
        torch.set_num_threads(n)
    return build, run, cfg


def _tampered_run(one_epoch_run, tmp_path, edit):
    import torch

    build, run, cfg = one_epoch_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    path = copy / "checkpoints" / "latest.pt"
    ck = torch.load(path, weights_only=True)
    edit(ck)
    torch.save(ck, path)
    return build, copy, cfg


@pytest.mark.parametrize("edit, match", [
    (lambda ck: ck.update(epoch=10**12), r"field 'epoch' is 1000000000000, it must be in"),
    (lambda ck: ck.update(epoch="1"), r"field 'epoch' must be an integer"),
    (lambda ck: ck.pop("rng"), r"field 'rng' is missing or not a torch RNG state"),
    (lambda ck: ck.update(rng={"torch": "seed"}), r"field 'rng' is missing or not a torch"),
    (lambda ck: ck["rng"].update(torch=ck["rng"]["torch"][:7]), r"field 'rng' is not a torch"),
    (lambda ck: ck.update(history=[]), r"field 'history' must list the 1 finished epochs"),
    (lambda ck: ck.update(optimizer=[1]), r"field 'optimizer' is missing or not a mapping"),
])
def test_tampered_checkpoint_is_refused_on_resume(one_epoch_run, tmp_path, edit, match):
    from sdfprep.train import train

    build, run, cfg = _tampered_run(one_epoch_run, tmp_path, edit)
    with pytest.raises(TrainingError, match="latest.pt: " + match):
        train(build, run, cfg)


@pytest.mark.parametrize("edit, match", [
    (lambda m: m.update(build=5), r"field 'build' must be a path"),
    (lambda m: m.update(config=[1]), r"field 'config' must be an object"),
    (lambda m: json.dumps(m)[:-1] + ', "x": ' + "[" * DEEP + "]" * DEEP + "}",
     r"nests 100001 levels"),
])
def test_tampered_run_config_is_a_config_error(one_epoch_run, tmp_path, edit, match):
    from sdfprep.train import load_run, train

    build, run, cfg = one_epoch_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    meta = json.loads((copy / "config.json").read_text())
    out = edit(meta)
    (copy / "config.json").write_text(out if isinstance(out, str) else json.dumps(meta))
    for call in (lambda: load_run(copy), lambda: train(build, copy, cfg)):
        with pytest.raises(ConfigError, match="config.json: .*" + match):
            call()
