"""DexYCB official splits on the full synthetic structure (10 x 100 x 8).

The expected enumeration is written here from the official split rules (NVlabs/dex-ycb-toolkit
`dex_ycb.py`, lines 127-185), not taken from sdfprep's split module.
"""

from __future__ import annotations

import dataclasses
import os

import pytest
import yaml

from sdfprep import _yaml
from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
from sdfprep.datasets.dexycb import splits as ds
from sdfprep.errors import ConfigError, DatasetError

SUBJECTS = [
    "20200709-subject-01", "20200813-subject-02", "20200820-subject-03", "20200903-subject-04",
    "20200908-subject-05", "20200918-subject-06", "20200928-subject-07", "20201002-subject-08",
    "20201015-subject-09", "20201022-subject-10",
]
SERIALS = ["836212060125", "839512060362", "840412060917", "841412060263",
           "932122060857", "932122060861", "932122061900", "932122062010"]

ALL10, ALL8, ALL100 = list(range(10)), list(range(8)), list(range(100))
# (subject indices, serial indices, sequence predicate) per (setup, subset)
EXPECTED_RULES = {
    ("s0", "train"): (ALL10, ALL8, lambda i: i % 5 != 4),
    ("s0", "val"): ([0, 1], ALL8, lambda i: i % 5 == 4),
    ("s0", "test"): ([2, 3, 4, 5, 6, 7, 8, 9], ALL8, lambda i: i % 5 == 4),
    ("s1", "train"): ([0, 1, 2, 3, 4, 5, 9], ALL8, lambda i: True),
    ("s1", "val"): ([6], ALL8, lambda i: True),
    ("s1", "test"): ([7, 8], ALL8, lambda i: True),
    ("s2", "train"): (ALL10, [0, 1, 2, 3, 4, 5], lambda i: True),
    ("s2", "val"): (ALL10, [6], lambda i: True),
    ("s2", "test"): (ALL10, [7], lambda i: True),
    ("s3", "train"): (ALL10, ALL8, lambda i: i // 5 not in (3, 7, 11, 15, 19)),
    ("s3", "val"): (ALL10, ALL8, lambda i: i // 5 in (3, 19)),
    ("s3", "test"): (ALL10, ALL8, lambda i: i // 5 in (7, 11, 15)),
}


_FRAMES: dict = {}


def _num_frames(root, subject, seq):
    key = (str(root), subject, seq)
    if key not in _FRAMES:
        with open(os.path.join(root, subject, seq, "meta.yml")) as fh:
            _FRAMES[key] = yaml.load(fh, Loader=yaml.FullLoader)["num_frames"]
    return _FRAMES[key]


def expected_enumeration(root, setup, subset):
    """[(subject, sequence, serial, frame)] in toolkit order, read straight from the files."""
    subj, ser, pred = EXPECTED_RULES[(setup, subset)]
    out = []
    for n in subj:
        seqs = sorted(os.listdir(os.path.join(root, SUBJECTS[n])))
        assert len(seqs) == 100
        for i, seq in enumerate(seqs):
            if not pred(i):
                continue
            nf = _num_frames(root, SUBJECTS[n], seq)
            for c in ser:  # camera-major, frame-minor (meshgrid(f, c) then ravel)
                for f in range(nf):
                    out.append((SUBJECTS[n], seq, SERIALS[c], f))
    return out


@pytest.mark.parametrize("setup,subset", sorted(EXPECTED_RULES))
def test_split_counts_and_order(dexycb_full, setup, subset):
    assert dexycb_full.full
    expected = expected_enumeration(dexycb_full.root, setup, subset)
    refs = ds.enumerate_split(dexycb_full.root, setup, subset)
    assert len(refs) == len(expected)
    got = [(r.subject, r.sequence, r.serial, r.frame) for r in refs]
    assert got == expected
    assert [r.index for r in refs] == list(range(len(refs)))
    # the reader's ids are the 8-digit indices, and ref() agrees with the enumeration
    reader = DexYCBReader(DexYCBConfig(dexycb_full.root, dexycb_full.mano_root, setup.upper(),
                                       subset))
    ids = reader.sample_ids()
    assert ids == [f"{i:08d}" for i in range(len(expected))]
    assert reader.split == f"{setup}_{subset}"
    for i in (0, len(ids) // 3, len(ids) - 1):
        r = reader.ref(ids[i])
        assert (r.subject, r.sequence, r.serial, r.frame) == expected[i]
        info = dexycb_full.seq_info[(r.subject, r.sequence)]
        assert (r.mano_side, r.ycb_ids, r.ycb_grasp_ind, r.num_frames, r.mano_calib) == (
            info.side, info.ycb_ids, info.ycb_grasp_ind, info.num_frames, info.mano_calib)


def test_pure_counting_rules_match_table():
    # sizes with every sequence holding F frames: subjects x sequences x serials x F
    F = 3
    sizes = {k: ds.split_size(ds.split_definition(*k), lambda n, q: F) for k in EXPECTED_RULES}
    for k, (subj, ser, pred) in EXPECTED_RULES.items():
        assert sizes[k] == len(subj) * sum(map(pred, ALL100)) * len(ser) * F, k
    # within a setup, train/val/test partition the frames of their union without overlap
    for setup in ("s0", "s1", "s2", "s3"):
        keys = [set(ds.iter_split_keys(ds.split_definition(setup, t), lambda n, q: 2))
                for t in ("train", "val", "test")]
        assert not (keys[0] & keys[1]) and not (keys[0] & keys[2]) and not (keys[1] & keys[2])
    # every setup's three subsets together cover the whole dataset
    total = 10 * 100 * 8 * 2
    for setup in ("s0", "s1", "s2", "s3"):
        assert sum(ds.split_size(ds.split_definition(setup, t), lambda n, q: 2)
                   for t in ("train", "val", "test")) == total


def test_s0_train_structure():
    # 10 subjects x 80 sequences x 8 cameras (README: 465,504 samples with the real frames)
    d = ds.split_definition("s0", "train")
    assert (len(d.subject_ind), len(d.sequence_ind), len(d.serial_ind)) == (10, 80, 8)


def test_definitions_use_real_names():
    assert list(ds.SUBJECTS) == SUBJECTS and list(ds.SERIALS) == SERIALS
    assert len(ds.YCB_CLASSES) == 21 and ds.YCB_CLASSES[21] == "061_foam_brick"


def test_bad_setup_and_subset():
    with pytest.raises(ConfigError, match="setup"):
        ds.split_definition("s4", "train")
    with pytest.raises(ConfigError, match="subset"):
        ds.split_definition("s0", "training")


def test_strict_needs_official_layout(tmp_path, dexycb_full):
    with pytest.raises(DatasetError, match="root directory not found"):
        ds.enumerate_split(tmp_path / "nope", "s0", "train")
    from sdfprep.synthetic.dexycb import write_synthetic_dexycb

    tree = write_synthetic_dexycb(tmp_path / "partial", frames_per_sequence=1, subjects=1,
                                  sequences=7)
    with pytest.raises(DatasetError, match="expected 100 sequence directories"):
        ds.enumerate_split(tree.root, "s0", "val")
    with pytest.raises(DatasetError, match="subject directory not found"):
        ds.enumerate_split(tree.root, "s1", "val")
    refs = ds.enumerate_split(tree.root, "s0", "val", strict=False)
    # subject 01 has 7 sequences: only index 4 is a val sequence; subject 02 is empty
    assert {r.sequence for r in refs} == {tree.sequences[SUBJECTS[0]][4]}
    assert len(refs) == 8 and [r.index for r in refs] == list(range(8))


def test_meta_loader_accepts_python_tuple_tags(tmp_path):
    p = tmp_path / "x.yml"
    p.write_text("a: !!python/tuple [1, 2]\nb: '20200702_151821'\n")
    assert ds.load_yaml(p) == {"a": (1, 2), "b": "20200702_151821"}
    p.write_text("a: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(DatasetError, match="not valid YAML"):
        ds.load_yaml(p)


# ----------------------------------------------------------------------------- mutation kills
# The index's arithmetic on a hand-made index (no tree; issue 17), and the counting rules with
# frame counts that depend on both the subject and the sequence.
def _hand_index():
    """Two sequences: A (3 frames, cameras c0 c1), B (2 frames, camera c0): blocks start at
    0, 3, 6; 8 samples."""
    a = ds.SequenceMeta("subjA", "seqA", 3, (1, 2), 1, "right", "calA")
    b = ds.SequenceMeta("subjB", "seqB", 2, (5,), 0, "left", "calB")
    blocks = [ds._Block(0, a, "c0"), ds._Block(3, a, "c1"), ds._Block(6, b, "c0")]
    return ds.SplitIndex("s0", "train", blocks, 8)


def test_split_index_arithmetic():
    idx = _hand_index()
    assert len(idx) == 8
    want = [("subjA", "c0", 0), ("subjA", "c0", 1), ("subjA", "c0", 2), ("subjA", "c1", 0),
            ("subjA", "c1", 1), ("subjA", "c1", 2), ("subjB", "c0", 0), ("subjB", "c0", 1)]
    for i, (subject, serial, frame) in enumerate(want):
        r = idx.ref(i)
        assert (r.index, r.subject, r.serial, r.frame) == (i, subject, serial, frame)
        assert r.num_frames == (3 if subject == "subjA" else 2)
        assert idx.index_of(r.subject, r.sequence, r.serial, r.frame) == i
    assert [r.index for r in idx.refs()] == list(range(8))
    assert idx.refs()[7].mano_side == "left" and idx.ref(7).grasp_ycb_id == 5
    for bad in (-1, 8):
        with pytest.raises(IndexError):
            idx.ref(bad)
    assert idx.index_of("subjA", "seqA", "c1", 3) is None  # past the sequence's frames
    assert idx.index_of("subjA", "seqA", "c1", -1) is None
    assert idx.index_of("subjA", "seqA", "c9", 0) is None
    assert idx.index_of("subjB", "seqB", "c0", 1) == 7  # the lookup table, built once
    assert [m.sequence for m in idx.sequences()] == ["seqA", "seqB"]
    assert idx.sample_indices() == list(range(8))
    assert idx.sample_indices(2) == [0, 2, 3, 5, 6]
    assert idx.sample_indices(3) == [0, 3, 6]
    for bad in (0, -2, 1.0, True):
        with pytest.raises(ConfigError):
            idx.sample_indices(bad)


def test_counting_rules_use_subject_and_sequence():
    frames = lambda n, q: 1 + (n * 7 + q) % 3  # noqa: E731
    for setup, subset in (("s0", "val"), ("s1", "test"), ("s2", "val"), ("s3", "val")):
        d = ds.split_definition(setup, subset)
        keys = list(ds.iter_split_keys(d, frames))
        want = [(n, q, c, f) for n in d.subject_ind for q in d.sequence_ind
                for c in d.serial_ind for f in range(frames(n, q))]
        assert keys == want
        assert ds.split_size(d, frames) == len(want)


def test_split_definition_and_refs_carry_every_field():
    d = ds.split_definition(" S3 ", "Val")
    assert (d.setup, d.subset) == ("s3", "val")
    idx = _hand_index()
    a = ("subjA", "seqA", "right", "calA", (1, 2), 1, 3)
    b = ("subjB", "seqB", "left", "calB", (5,), 0, 2)
    want = [(0, "c0", 0, a), (1, "c0", 1, a), (2, "c0", 2, a), (3, "c1", 0, a),
            (4, "c1", 1, a), (5, "c1", 2, a), (6, "c0", 0, b), (7, "c0", 1, b)]
    for r, (i, serial, frame, (subj, seq, side, calib, ycb, grasp, nf)) in zip(
            idx.refs(), want, strict=True):
        assert (r.index, r.subject, r.sequence, r.serial, r.frame, r.mano_side, r.mano_calib,
                r.ycb_ids, r.ycb_grasp_ind, r.num_frames) == (
            i, subj, seq, serial, frame, side, calib, ycb, grasp, nf)
        assert idx.ref(i) == r


def test_yaml_bounds_are_exact(tmp_path, monkeypatch):
    """Each bound of load_yaml admits a file exactly at it and refuses one past it."""
    def load(text):
        p = tmp_path / "f.yml"
        p.write_text(text)
        return ds.load_yaml(p)

    def refused(text):
        with pytest.raises(DatasetError):
            load(text)

    n = ds.YAML_MAX_ALIASES
    assert load("a: &x 1\nb: [" + ", ".join(["*x"] * n) + "]\n")["b"] == [1] * n
    refused("a: &x 1\nb: [" + ", ".join(["*x"] * (n + 1)) + "]\n")
    c = ds.YAML_MAX_SCALAR_CHARS
    assert load("k: " + "x" * c + "\n")["k"] == "x" * c
    refused("k: " + "x" * (c + 1) + "\n")
    # nodes, aliases followed: mapping 1, x 1, [1, 2] 3, y 1, *a 3 (the anchored list) = 9
    doc = "x: &a [1, 2]\ny: *a\n"
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_nodes=9))
    assert load(doc) == {"x": [1, 2], "y": [1, 2]}
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_nodes=8))
    refused(doc)
    # an alias of a collection still open (recursive) counts 1: [ 1, 1, *a 1 ] = 3
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_nodes=3))
    rec = load("&a [1, *a]\n")
    assert rec[0] == 1 and rec[1] is rec
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_nodes=2))
    refused("&a [1, *a]\n")
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_nodes=100_000))
    # bytes: read at most one byte past the bound, so a huge file is never read whole
    monkeypatch.setattr(ds, "_LIMITS", dataclasses.replace(ds._LIMITS, max_bytes=20))
    assert load("k: " + "x" * 16 + "\n") == {"k": "x" * 16}  # 20 bytes
    refused("k: " + "x" * 17 + "\n")
    sizes = []
    real_open = open

    class Recording:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def read(self, size=-1):
            sizes.append(size)
            return self.fh.read(size)

    monkeypatch.setattr(_yaml, "open", lambda *a, **k: Recording(real_open(*a, **k)), raising=False)
    refused("k: " + "x" * 100 + "\n")
    assert sizes == [21]
