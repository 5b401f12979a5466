"""Fuzzed records of a build and a run (issue 22): each example ends in success or a typed
error, nothing else.

Hypothesis edits a valid record of a small clean build, field by field: deletions, values of
another type (numbers of any size, NaN and infinities, text, lists, objects), out-of-range
numbers, containers nested thousands deep. Records: ``manifest.json`` (then the index, every
kept sample's row and metadata, the statistics), ``build.json``, a shard record (a resumed
build's check), a shard's root attributes
and datasets (then the reader's per-shard arrays and a sample), and a training checkpoint's
fields (then the checks a resume makes). The property: the readers return, or raise an
:class:`~sdfprep.errors.SdfprepError`; any other exception (KeyError, TypeError, IndexError,
RecursionError, ...) fails the example.

The profile is fixed (``derandomize=True``, no database) and small: each test runs in a few
seconds on one core.
"""

from __future__ import annotations

import copy
import json
import shutil

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdfprep.errors import SdfprepError
from sdfprep.store import BuildLayout, Manifest, ShardReader, resolve_source
from sdfprep.store.records import read_build_json
from sdfprep.store.shard import open_shard, read_sample_points

PROFILE = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                          HealthCheck.function_scoped_fixture])

#: A marker replaced by nesting this deep once the edited record is serialised.
DEEP_MARK = "\u0000deep:"

scalars = (st.none() | st.booleans() | st.integers(-(2**70), 2**70)
           | st.sampled_from([-1, 0, 1, 2, 99, 10**12, -(10**12)])
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
           | st.sampled_from(["", "kept", "rejected", "failed", "../x", "/etc/passwd",
                              "shards/shard-00000.h5", "00000000"]))
json_values = st.recursive(scalars, lambda c: st.lists(c, max_size=4)
                           | st.dictionaries(st.text(max_size=6), c, max_size=4),
                           max_leaves=10)
deep_values = st.sampled_from([33, 200, 20_000]).map(lambda n: f"{DEEP_MARK}{n}")


def _paths(value, prefix=()):
    """Every path (tuple of keys and indices) into a parsed JSON value, the root excluded."""
    out, stack = [], [(prefix, value)]
    while stack:
        path, v = stack.pop()
        if path:
            out.append(path)
        if isinstance(v, dict):
            stack.extend((path + (k,), x) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((path + (i,), x) for i, x in enumerate(v[:3]))
    return sorted(out, key=repr)


def _swapped(v):
    """The same content in another type."""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (int, float)):
        return str(v)
    if isinstance(v, str):
        return [v]
    if isinstance(v, list):
        return {str(i): x for i, x in enumerate(v)}
    if isinstance(v, dict):
        return list(v.values())
    return 0


@st.composite
def edits(draw, paths):
    """A list of ``(path, op, value)``: op "delete", "swap" (another type) or "set"."""
    out = []
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        if draw(st.booleans()):  # a whole container too, not only its leaves
            path = path[:draw(st.integers(1, len(path)))]
        op = draw(st.sampled_from(["delete", "swap", "set", "set", "deep"]))
        value = draw(deep_values if op == "deep" else json_values) if op in ("set", "deep") \
            else None
        out.append((path, "set" if op == "deep" else op, value))
    return out


def _apply(record, changes):
    record = copy.deepcopy(record)
    for path, op, value in changes:
        parent = record
        try:
            for k in path[:-1]:
                parent = parent[k]
            last = path[-1]
            if op == "delete":
                del parent[last]
            elif op == "swap":
                parent[last] = _swapped(parent[last])
            else:
                parent[last] = value
        except (KeyError, IndexError, TypeError):  # an earlier edit removed the path
            continue
    return record


def _serialise(record) -> bytes:
    text = json.dumps(record)
    mark = '"' + json.dumps(DEEP_MARK)[1:-1]
    while mark in text:
        start = text.index(mark)
        end = text.index('"', start + 1)
        n = int(text[start + 1:end].rsplit(":", 1)[1])
        text = text[:start] + "[" * n + "]" * n + text[end + 1:]
    return text.encode()


def _typed_or_fine(call) -> None:
    try:
        call()
    except SdfprepError:
        pass


@pytest.fixture(scope="module")
def build_copy(small_build, tmp_path_factory):
    copy_dir = tmp_path_factory.mktemp("fuzz_records") / "build"
    shutil.copytree(small_build, copy_dir)
    return copy_dir


# ----------------------------------------------------------------------------- manifest


def _read_everything(build) -> None:
    from sdfprep.stats import compute_stats

    m = Manifest.load(build)
    len(m), m.kept(), m.shard_files()
    index = resolve_source(build)
    reader = ShardReader(index.shard_paths)
    try:  # what every reader does with a manifest row before reading its points
        for k, row in zip(index.shard.tolist(), index.row.tolist(), strict=True):
            reader.check_row(k, row)
            reader.meta_json(k, row)
    finally:
        reader.close()
    compute_stats(build, max_samples=0)  # the columns' statistics, no SDF histogram


def test_fuzzed_manifests_end_in_a_typed_error_or_success(build_copy):
    path = build_copy / "manifest.json"
    original = json.loads(path.read_text())
    paths = _paths(original)

    @PROFILE
    @given(edits(paths))
    def check(changes):
        path.write_bytes(_serialise(_apply(original, changes)))
        _typed_or_fine(lambda: _read_everything(build_copy))

    try:
        check()
    finally:
        path.write_text(json.dumps(original))


def test_fuzzed_build_json_ends_in_a_typed_error_or_success(build_copy):
    from sdfprep.pictures import reader_from_build

    path = BuildLayout(build_copy).build_json
    original = json.loads(path.read_text())
    original["reader"] = {"obman_root": "/nonexistent/o", "shapenet_root": "/nonexistent/s",
                          "mano_root": "/nonexistent/m", "split": "train", "sides": ["right"],
                          "strict": True, "frame_step": 1}
    # the build's configuration is hashed, never read field by field: edit it whole
    paths = [p for p in _paths(original) if p[0] != "config" or len(p) == 1]

    @PROFILE
    @given(edits(paths), st.sampled_from(["obman", "dexycb", "toy"]))
    def check(changes, dataset):
        record = _apply({**original, "dataset": dataset}, changes)
        path.write_bytes(_serialise(record))
        _typed_or_fine(lambda: read_build_json(path))
        _typed_or_fine(lambda: reader_from_build(build_copy))

    try:
        check()
    finally:
        path.write_text(json.dumps(original))


def test_fuzzed_shard_records_are_rebuilt_or_reused_never_a_crash(build_copy):
    """A resumed build reads each shard's record (``shards/shard-NNNNN.json``): an edited one
    is either still this build's record, or refused (logged, the shard rebuilt)."""
    from sdfprep.pipeline.shard_task import valid_record
    from sdfprep.store import ShardRecord

    layout = BuildLayout(build_copy)
    path = layout.record_path(0)
    original = json.loads(path.read_text())
    paths = _paths(original)

    @PROFILE
    @given(edits(paths))
    def check(changes):
        path.write_bytes(_serialise(_apply(original, changes)))
        _typed_or_fine(lambda: ShardRecord.load(path))
        rec = valid_record(layout, 0, original["ids"], original["config_hash"], verify=True)
        assert rec is None or isinstance(rec, ShardRecord)

    try:
        check()
    finally:
        path.write_text(json.dumps(original))


# ----------------------------------------------------------------------------- shard


attr_values = (st.integers(-(2**62), 2**62) | st.floats(allow_nan=True, allow_infinity=True)
               | st.text(max_size=8) | st.binary(max_size=8) | st.booleans()
               | st.lists(st.integers(-5, 5), min_size=1, max_size=3).map(np.asarray)
               | st.sampled_from([0, -1, 1, 2, 3, 99, 2**40, 1e-6, 0.0, -1e-6, "sdfprep-shard"]))
SHARD_ATTRS = ("format", "format_version", "n_samples", "n_points", "point_quantum",
               "dataset", "split", "shard_index", "point_columns", "content_sha256")
DATASETS = ("points", "block_rows", "hand_triangle", "point_labels", "images_offsets",
            "meta_json_offsets", "samples/joints_cam", "samples/norm_radius",
            "samples/sample_id", "samples/camera_intrinsics")


@st.composite
def shard_edits(draw):
    out = []
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            out.append(("attr", draw(st.sampled_from(SHARD_ATTRS)),
                        draw(st.none() | attr_values)))
        else:
            out.append(("dataset", draw(st.sampled_from(DATASETS)),
                        draw(st.sampled_from(["delete", "f8", "S4", "i1", "shape", "short"]))))
    return out


def _edit_shard(path, changes) -> None:
    with h5py.File(path, "r+") as f:
        for kind, name, value in changes:
            if kind == "attr":
                if value is None:
                    f.attrs.pop(name, None)
                else:
                    f.attrs[name] = value
                continue
            if name not in f:
                continue
            old = f[name][()]
            del f[name]
            if value == "delete":
                continue
            if value == "shape":
                f[name] = old.reshape(-1)[:max(old.size - 1, 0)]
            elif value == "short":
                f[name] = old[:-1]
            else:
                f[name] = np.zeros(old.shape, value)


def _read_shard(path) -> None:
    reader = ShardReader([path])
    try:
        reader.meta(0)
        reader.sample_blocks(0, 0, labels=True, triangles=True)
        reader.payload(0, "images", 0)
        reader.meta_json(0, 1)
    finally:
        reader.close()
    with open_shard(path) as f:
        read_sample_points(f, 0)


def test_fuzzed_shard_attributes_and_datasets_end_in_a_typed_error_or_success(build_copy,
                                                                              tmp_path):
    original = BuildLayout(build_copy).shard_path(0)
    path = tmp_path / "shard-00000.h5"

    @settings(PROFILE, max_examples=100)  # ~10 ms each: a copy, an edit, the reads
    @given(shard_edits())
    def check(changes):
        shutil.copyfile(original, path)
        _edit_shard(path, changes)
        _typed_or_fine(lambda: _read_shard(path))

    check()


# ----------------------------------------------------------------------------- checkpoint


def _checkpoint():
    import torch

    from sdfprep.train.trainer import CHECKPOINT_FORMAT, FORMAT_VERSION

    return {"format": CHECKPOINT_FORMAT, "format_version": FORMAT_VERSION,
            "sdfprep_version": "0", "epoch": 2, "config": {"epochs": 3, "lr": 1e-4},
            "model": {"w": torch.zeros(2)}, "optimizer": {"state": {}, "param_groups": []},
            "scheduler": {"last_epoch": 2}, "rng": {"torch": torch.get_rng_state()},
            "history": [{"epoch": 0, "total": 1.0, "all_points": False},
                        {"epoch": 1, "total": 0.5, "all_points": False}]}


def test_fuzzed_checkpoint_fields_end_in_a_typed_error_or_success(tmp_path):
    torch = pytest.importorskip("torch")
    from sdfprep.train.trainer import _load_checkpoint, _resume_state, _set_rng_state

    original = _checkpoint()
    paths = [p for p in _paths({k: v for k, v in original.items() if k != "rng"})
             if p[0] not in ("model",)] + [("rng",), ("rng", "torch")]
    tensors = st.sampled_from([torch.zeros(3), torch.zeros(5, dtype=torch.uint8),
                               torch.zeros((2, 2), dtype=torch.uint8), torch.tensor(7)])
    path = tmp_path / "latest.pt"
    state = torch.get_rng_state()

    @settings(PROFILE, max_examples=40)  # a torch.save and a torch.load per example
    @given(edits(paths), st.lists(st.tuples(st.sampled_from(paths), tensors), max_size=1))
    def check(changes, tensor_edits):
        ck = _apply(original, changes + [(p, "set", t) for p, t in tensor_edits])
        torch.save(ck, path)

        def resume():
            loaded = _load_checkpoint(path, "cpu")
            _resume_state(loaded, path)
            _set_rng_state(loaded["rng"], torch.device("cpu"), path)

        try:
            _typed_or_fine(resume)
        finally:
            torch.set_rng_state(state)

    check()
