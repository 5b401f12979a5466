"""The file-reading side of the DexYCB splits on tiny hand-made trees (issue 17).

`read_sequence_meta`, `list_sequences`, `build_split_index`, `enumerate_split` and the
`SampleRef` properties, without the 16,000-frame synthetic tree: each test writes the few
`<root>/<subject>/<YYYYMMDD_HHMMSS>/meta.yml` files (and, where paths are checked, the
`<serial>/color_%06d.jpg`, `aligned_depth_to_color_%06d.png`, `labels_%06d.npz` files) it
needs, in the real layout (shared/reference/datasets.md, section 2). The expected samples
are written here from the official split rules (NVlabs/dex-ycb-toolkit `dex_ycb.py`: subject
-> sorted sequence -> camera -> frame) and from what each test wrote, not from sdfprep.
"""

from __future__ import annotations

import logging

import pytest

from sdfprep.datasets.dexycb import splits as ds
from sdfprep.errors import ConfigError, DatasetError

# the toolkit's subjects and cameras, written out by hand (not taken from sdfprep)
from .test_dexycb_splits import SERIALS, SUBJECTS

EXTRINSICS = "20200702_151821"


def seq_name(subject: str, q: int) -> str:
    """The q-th sequence of a subject: timestamps rising with q, so q is the sorted position."""
    secs = 14 * 3600 + 61 * q + 7
    return f"{subject[:8]}_{secs // 3600:02d}{secs // 60 % 60:02d}{secs % 60:02d}"


def meta_text(nf, ycb_ids, grasp, side, calib, serials=SERIALS, extrinsics=EXTRINSICS) -> str:
    """A meta.yml as DexYCB's are written (keys sorted, block lists, serials quoted)."""
    lines = [f"extrinsics: '{extrinsics}'", "mano_calib:", f"- {calib}", "mano_sides:",
             f"- {side}", f"num_frames: {nf}", "serials:"]
    lines += [f"- '{s}'" for s in serials]
    lines += [f"ycb_grasp_ind: {grasp}", "ycb_ids:"] + [f"- {y}" for y in ycb_ids]
    return "\n".join(lines) + "\n"


def seq_fields(n: int, q: int) -> dict:
    """What the test writes for sequence q of subject n (0-frame sequences included)."""
    g = 1 + (3 * n + q // 5) % 21
    ycb = sorted({g, 1 + (g + 6) % 21, 1 + (g + 12) % 21})
    side = "left" if (q // 5) % 3 == 0 else "right"
    return {"nf": (n + q) % 4, "ycb_ids": tuple(ycb), "grasp": ycb.index(g), "side": side,
            "calib": f"{SUBJECTS[n][:8]}_135042_subject-{n + 1:02d}_{side}"}


def write_tree(root, counts: dict, frames: bool = False) -> dict:
    """Subject index -> number of sequences; returns (subject, sequence) -> fields.

    Sequences are created in reverse order (the listing must be sorted by sdfprep), next to
    a stray file in each subject directory and the non-subject folders of a real root."""
    root.mkdir(parents=True, exist_ok=True)
    for other in ("calibration", "models", "bop"):
        (root / other).mkdir(exist_ok=True)
    table = {}
    for n, count in counts.items():
        subject = SUBJECTS[n]
        (root / subject).mkdir()
        (root / subject / "notes.txt").write_text("not a sequence\n")
        for q in reversed(range(count)):
            fields = seq_fields(n, q)
            seq = seq_name(subject, q)
            d = root / subject / seq
            d.mkdir()
            (d / "meta.yml").write_text(meta_text(fields["nf"], fields["ycb_ids"],
                                                  fields["grasp"], fields["side"],
                                                  fields["calib"]))
            (d / "pose.npz").write_bytes(b"")
            if frames:
                for serial in SERIALS:
                    (d / serial).mkdir()
                    for f in range(fields["nf"]):
                        for name in (f"color_{f:06d}.jpg", f"aligned_depth_to_color_{f:06d}.png",
                                     f"labels_{f:06d}.npz"):
                            (d / serial / name).write_bytes(b"")
            table[(subject, seq)] = dict(fields, q=q)
    return table


# (subject indices, serial indices, sequence predicate), from the toolkit's split code
RULES = {
    ("s0", "train"): (range(10), range(8), lambda i: i % 5 != 4),
    ("s0", "val"): ([0, 1], range(8), lambda i: i % 5 == 4),
    ("s0", "test"): (range(2, 10), range(8), lambda i: i % 5 == 4),
    ("s1", "train"): ([0, 1, 2, 3, 4, 5, 9], range(8), lambda i: True),
    ("s1", "val"): ([6], range(8), lambda i: True),
    ("s1", "test"): ([7, 8], range(8), lambda i: True),
    ("s2", "train"): (range(10), range(6), lambda i: True),
    ("s2", "val"): (range(10), [6], lambda i: True),
    ("s2", "test"): (range(10), [7], lambda i: True),
    ("s3", "train"): (range(10), range(8), lambda i: i // 5 not in (3, 7, 11, 15, 19)),
    ("s3", "val"): (range(10), range(8), lambda i: i // 5 in (3, 19)),
    ("s3", "test"): (range(10), range(8), lambda i: i // 5 in (7, 11, 15)),
}


def expected(counts: dict, setup: str, subset: str) -> list:
    """[(subject, sequence, serial, frame, fields)] in toolkit order for the subjects of
    `counts` that exist (a partial copy: missing subjects and positions are skipped)."""
    subj, ser, pred = RULES[(setup, subset)]
    out = []
    for n in subj:
        for q in range(counts.get(n, 0)):
            if not pred(q):
                continue
            fields = seq_fields(n, q)
            for c in ser:
                for f in range(fields["nf"]):
                    out.append((SUBJECTS[n], seq_name(SUBJECTS[n], q), SERIALS[c], f, fields))
    return out


def check_refs(refs, want):
    assert len(refs) == len(want)
    for i, (r, (subject, seq, serial, frame, fl)) in enumerate(zip(refs, want, strict=True)):
        assert (r.index, r.subject, r.sequence, r.serial, r.frame) == (i, subject, seq, serial,
                                                                       frame)
        assert (r.mano_side, r.mano_calib, r.ycb_ids, r.ycb_grasp_ind, r.num_frames) == (
            fl["side"], fl["calib"], fl["ycb_ids"], fl["grasp"], fl["nf"])


# the official layout for the subjects of s0 val (0, 1), s1 val (6) and s1 test (7, 8)
OFFICIAL = {0: 100, 1: 100, 6: 100, 7: 100, 8: 100}
# a partial copy: subject 01 with 7 sequences, 02 with 3, 06 with 17, 10 with 2
PARTIAL = {0: 7, 1: 3, 5: 17, 9: 2}


@pytest.fixture(scope="module")
def official(tmp_path_factory):
    root = tmp_path_factory.mktemp("dexycb_official")
    write_tree(root, OFFICIAL)
    return root


@pytest.fixture(scope="module")
def partial(tmp_path_factory):
    root = tmp_path_factory.mktemp("dexycb_partial")
    write_tree(root, PARTIAL, frames=True)
    return root


@pytest.mark.parametrize("setup,subset", [("s0", "val"), ("s1", "val"), ("s1", "test")])
def test_strict_split_of_the_official_layout(official, setup, subset):
    want = expected(OFFICIAL, setup, subset)
    assert len(want) > 300
    refs = ds.enumerate_split(official, setup, subset)  # strict by default
    check_refs(refs, want)
    idx = ds.build_split_index(official, setup.upper(), subset.title())
    assert (idx.setup, idx.subset, len(idx), idx.total) == (setup, subset, len(want), len(want))
    assert [idx.ref(i) for i in range(len(want))] == refs
    assert idx.refs() == refs
    subj, _, pred = RULES[(setup, subset)]
    seqs = [(SUBJECTS[n], seq_name(SUBJECTS[n], q)) for n in subj for q in range(100) if pred(q)]
    # every selected sequence once, 0-frame ones included
    assert [(m.subject, m.sequence) for m in idx.sequences()] == seqs


def test_strict_refuses_a_missing_subject_or_a_wrong_sequence_count(tmp_path, official):
    # s0 test needs subjects 03-10; 03 is missing
    with pytest.raises(DatasetError, match="subject"):
        ds.enumerate_split(official, "s0", "test")
    with pytest.raises(DatasetError, match="subject"):
        ds.build_split_index(official, "s0", "test")
    with pytest.raises(DatasetError, match="subject"):
        ds.list_sequences(official, SUBJECTS[2])
    # 99 and 101 sequence directories (a stray file does not count)
    for count in (99, 101):
        root = tmp_path / f"n{count}"
        write_tree(root, {6: count})
        with pytest.raises(DatasetError, match="100"):
            ds.enumerate_split(root, "s1", "val")
        with pytest.raises(DatasetError, match="100"):
            ds.build_split_index(root, "s1", "val", strict=True)
        with pytest.raises(DatasetError, match="100"):
            ds.list_sequences(root, SUBJECTS[6])
        assert ds.list_sequences(root, SUBJECTS[6], strict=False) == [
            seq_name(SUBJECTS[6], q) for q in range(count)]


def test_list_sequences_sorted_directories_only(official, tmp_path):
    names = [seq_name(SUBJECTS[0], q) for q in range(100)]
    assert ds.list_sequences(official, SUBJECTS[0]) == names
    assert ds.list_sequences(official, SUBJECTS[0], strict=False) == names
    assert ds.list_sequences(str(official), SUBJECTS[7], True) == [
        seq_name(SUBJECTS[7], q) for q in range(100)]
    # a missing subject: [] without strict
    assert ds.list_sequences(official, SUBJECTS[2], strict=False) == []
    assert ds.list_sequences(tmp_path / "nothing", SUBJECTS[0], strict=False) == []
    # a subject that is a file, not a directory
    (tmp_path / SUBJECTS[3]).write_text("x")
    assert ds.list_sequences(tmp_path, SUBJECTS[3], strict=False) == []
    with pytest.raises(DatasetError, match="subject"):
        ds.list_sequences(tmp_path, SUBJECTS[3])


@pytest.mark.parametrize("setup,subset", sorted(RULES))
def test_partial_copy_without_strict(partial, setup, subset):
    want = expected(PARTIAL, setup, subset)
    refs = ds.enumerate_split(partial, setup, subset, strict=False)
    check_refs(refs, want)
    idx = ds.build_split_index(partial, setup, subset, strict=False)
    assert (idx.setup, idx.subset, len(idx)) == (setup, subset, len(want))
    assert idx.refs() == refs
    for r in refs:  # the lookup finds every sample
        assert idx.index_of(r.subject, r.sequence, r.serial, r.frame) == r.index
    assert idx.index_of(SUBJECTS[0], seq_name(SUBJECTS[0], 1), SERIALS[0], 1) is None  # nf 1
    for r in refs:  # every path names a file of the layout
        for rel in (r.color_relpath, r.depth_relpath, r.labels_relpath):
            assert (partial / rel).is_file(), rel
        assert r.frame_dir == f"{r.subject}/{r.sequence}/{r.serial}"
        assert (partial / r.frame_dir).is_dir()


def test_partial_copy_sizes_by_hand(partial):
    """A few totals worked out from PARTIAL and seq_fields' nf = (n + q) % 4."""
    def n_refs(setup, subset):
        return len(ds.enumerate_split(partial, setup, subset, strict=False))
    # s0 val: subject 01 (n=0), sequence 4 only: nf 4 % 4 = 0; subject 02 (n=1) has 3 < 5
    assert n_refs("s0", "val") == 0
    # s0 test: subject 06 (n=5), q 4, 9, 14: nf (5+4)%4=1, (5+9)%4=2, (5+14)%4=3 -> 6 x 8
    assert n_refs("s0", "test") == 48
    # s1 val (subject 07) and s1 test (08, 09) are not in the copy
    assert n_refs("s1", "val") == 0 and n_refs("s1", "test") == 0
    # s2 test, one camera: n=0 q<7: 0,1,2,3,0,1,2 = 9; n=1 q<3: 1,2,3 = 6;
    # n=5 q<17: 1,2,3,0 x4 + 1 = 25; n=9 q<2: 1,2 = 3 -> 43
    assert n_refs("s2", "test") == 43
    # s3 val, blocks 3 and 19: only subject 06's q 15, 16: (5+15)%4=0, (5+16)%4=1 -> 8
    refs = ds.enumerate_split(partial, "s3", "val", strict=False)
    assert len(refs) == 8
    assert {r.sequence for r in refs} == {seq_name(SUBJECTS[5], 16)}
    assert [r.serial for r in refs] == SERIALS and {r.frame for r in refs} == {0}


def test_frame_step_on_a_partial_copy(partial):
    want = expected(PARTIAL, "s1", "train")
    idx = ds.build_split_index(partial, "s1", "train", strict=False)
    for step in (1, 2, 3, 5):
        assert idx.sample_indices(step) == [i for i, w in enumerate(want) if w[3] % step == 0]
    with pytest.raises(ConfigError):
        idx.sample_indices(0)


def test_partial_copy_is_refused_by_default(partial):
    with pytest.raises(DatasetError, match="100"):
        ds.enumerate_split(partial, "s0", "train")
    with pytest.raises(DatasetError, match="100"):
        ds.build_split_index(partial, "s0", "train")


def test_partial_copy_warns_that_indices_are_not_the_toolkits(partial, official, caplog):
    name = "sdfprep.datasets.dexycb.splits"
    with caplog.at_level(logging.WARNING, logger=name):
        ds.build_split_index(partial, "s1", "train", strict=False)
    warned = [r for r in caplog.records if r.levelno == logging.WARNING and r.name == name]
    # subjects 01, 02, 06, 10 are partial; 03, 04, 05 are missing (no warning for them)
    assert len(warned) == 4
    assert all(SUBJECTS[n] in r.getMessage() for n, r in zip((0, 1, 5, 9), warned, strict=True))
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger=name):
        ds.build_split_index(official, "s0", "test", strict=False)  # 07-09 complete, others missing
        ds.build_split_index(official, "s1", "test", strict=True)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_missing_root(tmp_path):
    for strict in (True, False):
        with pytest.raises(DatasetError, match="root"):
            ds.build_split_index(tmp_path / "absent", "s0", "val", strict=strict)
        with pytest.raises(DatasetError, match="root"):
            ds.enumerate_split(tmp_path / "absent", "s0", "val", strict=strict)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match="root"):
        ds.enumerate_split(tmp_path / "file", "s1", "val", strict=False)
    # an empty root without strict: an empty split
    assert ds.enumerate_split(tmp_path, "s1", "val", strict=False) == []
    assert len(ds.build_split_index(tmp_path, "s2", "test", strict=False)) == 0


def test_unknown_setup_before_any_file(tmp_path):
    with pytest.raises(ConfigError):
        ds.enumerate_split(tmp_path / "absent", "s5", "val")
    with pytest.raises(ConfigError):
        ds.build_split_index(tmp_path, "s0", "dev", strict=False)


def test_a_bad_meta_yml_names_the_file(tmp_path):
    write_tree(tmp_path, {6: 100})
    bad = tmp_path / SUBJECTS[6] / seq_name(SUBJECTS[6], 42) / "meta.yml"
    bad.write_text(meta_text(3, [1, 22], 0, "right", "c"))
    with pytest.raises(DatasetError, match=seq_name(SUBJECTS[6], 42)):
        ds.enumerate_split(tmp_path, "s1", "val")
    bad.unlink()
    with pytest.raises(DatasetError, match="meta.yml"):
        ds.build_split_index(tmp_path, "s1", "val")


# ----------------------------------------------------------------------------- meta.yml
def write_meta(tmp_path, text, subject=SUBJECTS[0], seq="20200709_141754"):
    d = tmp_path / subject / seq
    d.mkdir(parents=True, exist_ok=True)
    (d / "meta.yml").write_text(text)
    return subject, seq


def test_read_sequence_meta_fields(tmp_path):
    subject, seq = write_meta(tmp_path, meta_text(72, [1, 11, 12, 20], 2, "right",
                                                  "20200709_140042_subject-01_right"))
    m = ds.read_sequence_meta(tmp_path, subject, seq)
    assert m == ds.SequenceMeta(subject, seq, 72, (1, 11, 12, 20), 2, "right",
                                "20200709_140042_subject-01_right", tuple(SERIALS), EXTRINSICS)
    assert type(m.ycb_ids) is tuple and type(m.serials) is tuple
    assert m.grasp_ycb_id == 12
    m = ds.read_sequence_meta(str(tmp_path), subject, seq)
    assert (m.subject, m.sequence) == (subject, seq)


def test_read_sequence_meta_first_side_and_calib_and_optional_keys(tmp_path):
    text = "\n".join(["num_frames: 3", "ycb_ids: [21, 5]", "ycb_grasp_ind: 1",
                      "mano_sides: [left, right]", "mano_calib: [calA, calB]"]) + "\n"
    subject, seq = write_meta(tmp_path, text)
    m = ds.read_sequence_meta(tmp_path, subject, seq)
    # serials and extrinsics are optional (empty when absent)
    assert m == ds.SequenceMeta(subject, seq, 3, (21, 5), 1, "left", "calA", (), "")
    assert m.grasp_ycb_id == 5
    # unquoted serials are read as ints by YAML and kept as their digits
    write_meta(tmp_path, text + "serials: [836212060125, 839512060362]\nextrinsics: abc\n")
    m = ds.read_sequence_meta(tmp_path, subject, seq)
    assert m.serials == ("836212060125", "839512060362") and m.extrinsics == "abc"
    write_meta(tmp_path, text + "serials: null\n")
    assert ds.read_sequence_meta(tmp_path, subject, seq).serials == ()
    write_meta(tmp_path, text + "serials: []\n")
    assert ds.read_sequence_meta(tmp_path, subject, seq).serials == ()


@pytest.mark.parametrize("nf,ok", [(-1, False), (0, True), (1, True),
                                   (ds.SEQUENCE_MAX_FRAMES, True),
                                   (ds.SEQUENCE_MAX_FRAMES + 1, False)])
def test_num_frames_bounds(tmp_path, nf, ok):
    subject, seq = write_meta(tmp_path, meta_text(nf, [3], 0, "left", "c"))
    if ok:
        assert ds.read_sequence_meta(tmp_path, subject, seq).num_frames == nf
    else:
        with pytest.raises(DatasetError, match="num_frames"):
            ds.read_sequence_meta(tmp_path, subject, seq)


@pytest.mark.parametrize("ycb,grasp,ok", [
    ([1], 0, True), ([21], 0, True), ([1, 2, 3], 2, True), ([1, 2, 3], 0, True),
    ([1, 2, 3], 3, False), ([1, 2, 3], -1, False), ([0], 0, False), ([22], 0, False),
    ([4, 22], 0, False), ([22, 4], 0, False), ([], 0, False),
])
def test_ycb_ids_and_grasp_index(tmp_path, ycb, grasp, ok):
    text = meta_text(2, [], grasp, "right", "c").replace("ycb_ids:\n", f"ycb_ids: {ycb}\n")
    subject, seq = write_meta(tmp_path, text)
    if ok:
        m = ds.read_sequence_meta(tmp_path, subject, seq)
        assert (m.ycb_ids, m.ycb_grasp_ind) == (tuple(ycb), grasp)
    else:
        with pytest.raises(DatasetError, match="ycb"):
            ds.read_sequence_meta(tmp_path, subject, seq)


@pytest.mark.parametrize("sides,calib,ok", [
    ("[right]", "[x]", True), ("[left]", "[x]", True), ("[]", "[x]", False),
    ("[up]", "[x]", False), ("[Right]", "[x]", False), ("[right]", "[]", False),
    ("[right]", "['']", False), ("right", "[x]", False),
])
def test_sides_and_calibration(tmp_path, sides, calib, ok):
    text = (f"num_frames: 1\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: {sides}\n"
            f"mano_calib: {calib}\n")
    subject, seq = write_meta(tmp_path, text)
    if ok:
        m = ds.read_sequence_meta(tmp_path, subject, seq)
        assert (m.mano_side, m.mano_calib) == (sides[1:-1], "x")
    else:
        with pytest.raises(DatasetError, match="mano"):
            ds.read_sequence_meta(tmp_path, subject, seq)


GOOD = {"num_frames": "2", "ycb_ids": "[1, 2]", "ycb_grasp_ind": "1", "mano_sides": "[right]",
        "mano_calib": "[c]"}


@pytest.mark.parametrize("drop", sorted(GOOD))
def test_each_required_key(tmp_path, drop):
    text = "".join(f"{k}: {v}\n" for k, v in GOOD.items() if k != drop)
    subject, seq = write_meta(tmp_path, text)
    with pytest.raises(DatasetError, match=drop):
        ds.read_sequence_meta(tmp_path, subject, seq)
    write_meta(tmp_path, text + f"{drop}: {GOOD[drop]}\n")
    assert ds.read_sequence_meta(tmp_path, subject, seq).num_frames == 2


@pytest.mark.parametrize("text", [
    "", "null\n", "5\n", "[num_frames, ycb_ids, ycb_grasp_ind, mano_sides, mano_calib]\n",
    "num_frames ycb_ids ycb_grasp_ind mano_sides mano_calib\n",
    "num_frames: abc\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: [c]\n",
    "num_frames: .inf\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: [c]\n",
    "num_frames: 1\nycb_ids: 5\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: [c]\n",
    "num_frames: 1\nycb_ids: [x]\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: [c]\n",
    "num_frames: 1\nycb_ids: [1]\nycb_grasp_ind: [0]\nmano_sides: [right]\nmano_calib: [c]\n",
    "num_frames: 1\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: 3\nmano_calib: [c]\n",
    "num_frames: 1\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: 3\n",
    "num_frames: 1\nycb_ids: [1]\nycb_grasp_ind: 0\nmano_sides: [right]\nmano_calib: [c]\n"
    "serials: 7\n",
    "num_frames: [1\n",
])
def test_malformed_meta_is_a_dataset_error(tmp_path, text):
    subject, seq = write_meta(tmp_path, text)
    with pytest.raises(DatasetError, match="meta.yml"):
        ds.read_sequence_meta(tmp_path, subject, seq)


def test_missing_meta_is_a_dataset_error(tmp_path):
    (tmp_path / SUBJECTS[0] / "20200709_141754").mkdir(parents=True)
    with pytest.raises(DatasetError, match="meta.yml"):
        ds.read_sequence_meta(tmp_path, SUBJECTS[0], "20200709_141754")


# ----------------------------------------------------------------------------- SampleRef
def test_sample_ref_paths_and_names():
    r = ds.SampleRef(42, "20200709-subject-01", "20200709_141754", "836212060125", 7, "right",
                     "20200709_140042_subject-01_right", (1, 11, 12, 20), 3, 72)
    assert r.sample_id == "00000042"
    assert r.grasp_ycb_id == 20 and r.grasp_ycb_name == "052_extra_large_clamp"
    assert r.frame_dir == "20200709-subject-01/20200709_141754/836212060125"
    assert r.color_relpath == "20200709-subject-01/20200709_141754/836212060125/color_000007.jpg"
    assert r.depth_relpath == ("20200709-subject-01/20200709_141754/836212060125/"
                               "aligned_depth_to_color_000007.png")
    assert r.labels_relpath == ("20200709-subject-01/20200709_141754/836212060125/"
                                "labels_000007.npz")
    d = r.describe()
    assert "00000042" in d and r.frame_dir in d and "frame 7" in d
    r = ds.SampleRef(123456789, "s", "q", "c", 123456, "left", "k", (2, 21), 0, 200000)
    assert r.sample_id == "123456789"
    assert (r.grasp_ycb_id, r.grasp_ycb_name) == (2, "003_cracker_box")
    assert r.color_relpath == "s/q/c/color_123456.jpg"
    assert r.depth_relpath == "s/q/c/aligned_depth_to_color_123456.png"
    assert r.labels_relpath == "s/q/c/labels_123456.npz"
    assert ds.SampleRef(0, "s", "q", "c", 0, "left", "k", (21,), 0, 1).grasp_ycb_name == (
        "061_foam_brick")
    assert ds.SequenceMeta("s", "q", 1, (7, 9, 13), 1, "left", "k").grasp_ycb_id == 9
