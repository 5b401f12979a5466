"""Published id lists (`sdfprep.datasets.idlists`) and DexYCB's frame step (issue 13).

The list files are written here in the published layouts (AlignSDF
``experiments/splits/*.json`` and ``input/*.json``, gSDF ``datasets/*/splits/*.json``, checked
against zerchen/AlignSDF@a944dd0 and zerchen/gSDF@05101b5), with made-up ids; the frame-step
expectations are computed here from the files of a synthetic DexYCB tree and gSDF's rule
(``preprocess/cocoify_dexycb.py``: skip a frame when ``frame_idx % 5 != 0``).
"""

from __future__ import annotations

import json
import os

import pytest
import yaml

from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
from sdfprep.datasets.idlists import (
    IdList,
    parse_dexycb_key,
    read_id_list,
    resolve_dexycb_keys,
    restrict_ids,
)
from sdfprep.datasets.obman import ObManConfig, ObManReader
from sdfprep.errors import ConfigError
from sdfprep.synthetic.dexycb import write_synthetic_dexycb

SERIALS = ["836212060125", "839512060362", "840412060917", "841412060263",
           "932122060857", "932122060861", "932122061900", "932122062010"]
IDS = ["00027414", "00000002", "00199998", "00063345"]  # shuffled, as AlignSDF's lists are


def write(tmp_path, name, content) -> str:
    p = tmp_path / name
    p.write_text(content if isinstance(content, str) else json.dumps(content, indent=2))
    return str(p)


# ----------------------------------------------------------------------------- forms
def test_reads_every_published_form(tmp_path):
    train = read_id_list(write(tmp_path, "obman_80k.json", {"obman": {}, "train": IDS}))
    assert (train.ids, train.form, train.kind, train.dataset, train.split) == (
        tuple(IDS), "alignsdf_train", "sample_id", "obman", None)
    test = read_id_list(write(tmp_path, "dexycb.json", {
        "filenames": [f"data/dexycb/test/rgb/{i}.jpg" for i in IDS]}))
    assert (test.ids, test.form, test.dataset, test.split) == (
        tuple(IDS), "alignsdf_filenames", "dexycb", "test")
    gsdf = read_id_list(write(tmp_path, "train_87k.json", sorted(IDS)))
    assert (gsdf.ids, gsdf.form, gsdf.dataset) == (tuple(sorted(IDS)), "gsdf_split", None)
    text = read_id_list(write(tmp_path, "ids.txt", "# my subset\n\n00027414\n  00000002  # ok\r\n"
                                                    "00199998\n00063345\n"))
    assert (text.ids, text.form) == (tuple(IDS), "text")
    # the same set in any form and order: the same digest (what a build hashes)
    assert train.digest() == test.digest() == gsdf.digest() == text.digest()
    assert read_id_list(write(tmp_path, "b.txt", "\ufeff00000001\n")).ids == ("00000001",)
    assert train.describe()["count"] == 4 and train.describe()["sha256"] == train.digest()


@pytest.mark.parametrize("name,content,match", [
    ("a.json", {"train": ["0001"]}, r"'train' entry 0: '0001' is not an 8-digit"),
    ("a.json", {"train": ["00000001", 2]}, r"'train' entry 1: 2 is a int"),
    ("a.json", {"train": ["０００００００１"]}, "entry 0"),  # non-ASCII digits
    ("a.json", {"obman": {}}, "exactly one of 'train'"),
    ("a.json", {"train": [], "filenames": []}, "exactly one of 'train'"),
    ("a.json", {"train": "00000001"}, "must be a JSON list"),
    ("a.json", {"train": []}, "holds no ids"),
    ("a.json", '{"train": ["00000001"], "train": ["00000002"]}', "key 'train' twice"),
    ("a.json", '{"train": ["00000001", NaN]}', "NaN"),
    ("a.json", '{"train": ["00000001"', "not valid JSON"),
    ("a.json", "[" * 100000 + "]" * 100000, "JSON"),
    ("a.json", {"filenames": ["data/obman/test/rgb/00000001.png"]}, "entry 0"),
    ("a.json", {"filenames": ["data/obman/test/rgb/00000001.jpg",
                              "data/obman/train/rgb/00000002.jpg"]},
     "entry 1: .* not in data/obman/test"),
    ("a.json", {"filenames": ["../../etc/rgb/00000001.jpg"]}, "entry 0"),
    ("a.json", ["00000001", "00000002", "00000001"], "entry 2: '00000001' repeats entry 0"),
    ("a.json", ["00000001", "1_20200709_141754_836212060125_0"], "entry 1: .* one kind per list"),
    ("a.txt", "00000001\n# x\n00000002 00000003\n", "line 3: '00000002 00000003'"),
    ("a.txt", "00000001\n\n00000001\n", "line 3: '00000001' repeats line 1"),
    ("a.txt", "# nothing\n\n", "holds no ids"),
])
def test_refuses_bad_lists_naming_file_and_entry(tmp_path, name, content, match):
    p = write(tmp_path, name, content)
    with pytest.raises(ConfigError, match=match) as e:
        read_id_list(p)
    assert str(e.value).startswith(p)


def test_refuses_unreadable_files(tmp_path, monkeypatch):
    import sdfprep.datasets.idlists as mod

    with pytest.raises(ConfigError, match="not found"):
        read_id_list(tmp_path / "nope.json")
    with pytest.raises(ConfigError, match="not a regular file"):
        read_id_list(tmp_path)
    (tmp_path / "bin.txt").write_bytes(b"00000001\n\xff\xfe\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        read_id_list(tmp_path / "bin.txt")
    p = write(tmp_path, "big.json", ["00000001"] * 3)
    monkeypatch.setattr(mod, "ID_LIST_MAX_BYTES", 16)
    monkeypatch.setattr("builtins.open", lambda *a, **k: pytest.fail("read before the check"))
    with pytest.raises(ConfigError, match="larger than 16"):
        read_id_list(p)


def test_duplicates_can_be_allowed_and_are_reported(tmp_path, caplog):
    p = write(tmp_path, "d.txt", "00000003\n00000001\n00000003\n00000001\n00000003\n")
    got = read_id_list(p, allow_duplicates=True)
    assert got.ids == ("00000003", "00000001") and got.duplicates == ("00000003", "00000001")
    assert "2 ids listed more than once" in caplog.text


# ----------------------------------------------------------------------------- restricting
def test_restrict_keeps_the_readers_order_and_reports_missing():
    reader_ids = [f"{i:08d}" for i in range(0, 20, 2)]  # 0, 2, ..., 18
    listed = IdList(("00000014", "00000003", "00000002", "00000099", "00000008"), "text",
                    "sample_id", "l.txt")
    ids, missing = restrict_ids(reader_ids, listed)
    assert ids == ["00000002", "00000008", "00000014"]  # reader order, not the list's
    assert missing == ["00000003", "00000099"]  # list order
    assert restrict_ids(reader_ids, ["00000018", "00000000"]) == (["00000000", "00000018"], [])


def test_restrict_refuses_another_dataset_and_unresolved_keys():
    obman = IdList(("00000001",), "alignsdf_train", "sample_id", "o.json", dataset="obman")
    with pytest.raises(ConfigError, match="for dataset 'obman'"):
        restrict_ids(["00000001"], obman, dataset="dexycb")
    assert restrict_ids(["00000001"], obman, dataset="obman") == (["00000001"], [])
    keys = IdList(("1_20200709_141754_836212060125_0",), "text", "dexycb_key", "k.txt")
    with pytest.raises(ConfigError, match="resolve_dexycb_keys"):
        restrict_ids(["00000000"], keys)


def test_restrict_an_obman_split(tmp_path):
    """The ObMan reader lists <split>/meta/*.pkl stems (ids with gaps); only those are read."""
    meta = tmp_path / "obman" / "train" / "meta"
    meta.mkdir(parents=True)
    for i in (2, 6, 7, 12, 199998):
        (meta / f"{i:08d}.pkl").write_bytes(b"")
    reader = ObManReader(ObManConfig(tmp_path / "obman", tmp_path / "shapenet", tmp_path / "mano"))
    all_ids = reader.sample_ids()
    assert all_ids == ["00000002", "00000006", "00000007", "00000012", "00199998"]
    listed = [all_ids[-1], "00999999", all_ids[0], all_ids[2]]
    p = write(tmp_path, "obman_80k.json", {"obman": {}, "train": listed})
    ids, missing = restrict_ids(reader.sample_ids(), read_id_list(p), dataset=reader.dataset)
    assert ids == [all_ids[0], all_ids[2], all_ids[-1]] and missing == ["00999999"]


# ----------------------------------------------------------------------------- DexYCB
@pytest.fixture(scope="module")
def long_tree(tmp_path_factory):
    """1 subject x 5 sequences x 8 cameras, 11-14 frames per sequence (s0 train: 4 of them)."""
    root = tmp_path_factory.mktemp("dexycb_frames")
    return write_synthetic_dexycb(root, frames_per_sequence=11, extra_frames=3, seed=1,
                                  subjects=1, sequences=5)


def reader_of(tree, **kw) -> DexYCBReader:
    return DexYCBReader(DexYCBConfig(tree.root, tree.mano_root, "s0", "train", strict=False,
                                     **kw))


def expected_s0_train(root, step):
    """[(toolkit index, subject, sequence, serial, frame)] kept by gSDF's rule, from the
    files: subject 1 only, sequences with i % 5 != 4, camera-major, frame-minor."""
    subject = "20200709-subject-01"
    seqs = sorted(os.listdir(os.path.join(root, subject)))
    out, index = [], 0
    for i, seq in enumerate(seqs):
        if i % 5 == 4:
            continue
        with open(os.path.join(root, subject, seq, "meta.yml")) as fh:
            nf = yaml.safe_load(fh)["num_frames"]
        for serial in SERIALS:
            for f in range(nf):
                if f % step == 0:
                    out.append((index, subject, seq, serial, f))
                index += 1
    return out


@pytest.mark.parametrize("step", [1, 2, 5])
def test_frame_step_keeps_frames_that_are_multiples(long_tree, step):
    """Kills: renumbered ids, a step counted over the whole split instead of per (sequence,
    camera), an offset (frames 1, 6, ...), the step ignored."""
    reader = reader_of(long_tree, frame_step=step)
    expected = expected_s0_train(long_tree.root, step)
    assert reader.sample_ids() == [f"{e[0]:08d}" for e in expected]
    for e in expected[:: max(1, len(expected) // 7)]:
        r = reader.ref(f"{e[0]:08d}")
        assert (r.subject, r.sequence, r.serial, r.frame) == e[1:]
    if step == 5:  # every (sequence, camera) keeps frames 0, 5, 10
        assert sorted({e[4] for e in expected}) == [0, 5, 10]
        assert len(reader.sample_ids()) < len(reader_of(long_tree).sample_ids()) / 4
    assert len(reader) == len(expected_s0_train(long_tree.root, 1))  # every frame


def test_frame_step_is_a_hashed_option(long_tree):
    every, fifth = reader_of(long_tree), reader_of(long_tree, frame_step=5)
    assert every.output_options() == {"sides": ["right"], "strict": False,
                                      "wrist_cap": "reference"}
    assert fifth.output_options() == {"sides": ["right"], "strict": False,
                                      "wrist_cap": "reference", "frame_step": 5}
    assert every.describe()["frame_step"] == 1 and fifth.describe()["frame_step"] == 5
    import pickle

    assert pickle.loads(pickle.dumps(fifth)).sample_ids() == fifth.sample_ids()


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "5", 10**6])
def test_frame_step_must_be_a_small_positive_int(long_tree, bad):
    with pytest.raises(ConfigError, match="frame_step"):
        DexYCBConfig(long_tree.root, long_tree.mano_root, frame_step=bad)


def test_gsdf_keys_map_to_toolkit_ids(long_tree, tmp_path):
    reader = reader_of(long_tree, frame_step=5)
    refs = [reader.ref(i) for i in reader.sample_ids()[::9]]
    keys = [f"{int(r.subject.rsplit('-', 1)[1])}_{r.sequence}_{r.serial}_{r.frame}" for r in refs]
    seq4 = sorted(os.listdir(long_tree.root / "20200709-subject-01"))[4]  # a val/test sequence
    unknown = [f"1_{refs[0].sequence}_{refs[0].serial}_999",  # past the sequence's end
               f"1_{seq4}_{SERIALS[0]}_0",  # not in s0 train
               f"2_{refs[0].sequence}_{refs[0].serial}_0"]  # another subject
    off_step = f"1_{refs[0].sequence}_{refs[0].serial}_1"  # in the split, not every 5th
    p = write(tmp_path, "keys.txt", "\n".join(keys[:2] + unknown + [off_step] + keys[2:]))
    listed = read_id_list(p)
    assert listed.kind == "dexycb_key"
    resolved, missing_keys = resolve_dexycb_keys(listed, reader.index())
    assert resolved.kind == "sample_id" and missing_keys == tuple(unknown)
    off_id = f"{refs[0].index + 1:08d}"
    assert resolved.ids == tuple([r.sample_id for r in refs[:2]] + [off_id] +
                                 [r.sample_id for r in refs[2:]])
    ids, missing = restrict_ids(reader.sample_ids(), resolved, dataset="dexycb")
    assert ids == [r.sample_id for r in refs] and missing == [off_id]


def test_parse_dexycb_key():
    assert parse_dexycb_key("10_20201022_110947_932122062010_71") == (
        "20201022-subject-10", "20201022_110947", "932122062010", 71)
    for bad in ("0_20200709_141754_836212060125_0", "1_20200709_141754_836212060125_01",
                "1_20200709_141754_83621206012_0", "1_20200709-141754_836212060125_0", 12):
        with pytest.raises(ConfigError):
            parse_dexycb_key(bad)
