"""Links planted in a target folder (issue 22, class 1): nothing is written through a link at
a final name, at a temporary name or at any folder between the target and a file.

Each case plants a symbolic link to a victim outside the target, runs the writer, and checks
that the victim is untouched (content and mtime) and that the writer either replaced the link
with a regular file or refused with an SdfprepError naming the path.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import pytest
from sdfprep.cli.main import main

from sdfprep._files import Target, lock_directory
from sdfprep.errors import ConfigError
from sdfprep.export import export
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import LOCK, run_build
from sdfprep.store.shard import ShardWriter

from ..pipeline_fixtures import ToyReader

VICTIM_BYTES = b"precious bytes that must survive\n"


class Victim:
    """A file and an empty folder outside every target, with their state to compare."""

    def __init__(self, root: Path):
        self.file = root / "victim.txt"
        self.file.write_bytes(VICTIM_BYTES)
        self.dir = root / "victim_dir"
        self.dir.mkdir()
        self.mtime = self.file.stat().st_mtime_ns

    def assert_untouched(self) -> None:
        assert self.file.read_bytes() == VICTIM_BYTES
        assert self.file.stat().st_mtime_ns == self.mtime
        assert list(self.dir.iterdir()) == []


@pytest.fixture
def victim(tmp_path) -> Victim:
    return Victim(tmp_path)


def first_id(build: Path) -> str:
    return json.loads((build / "manifest.json").read_text())["samples"]["id"][0]


def plant(link: Path, target: Path) -> Path:
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target, target_is_directory=target.is_dir())
    return link


def assert_regular(path: Path) -> None:
    assert not path.is_symlink() and path.is_file(), path


# ------------------------------------------------------------------ export (AlignSDF)
@pytest.mark.parametrize("rel", ["rgb/{sid}.jpg.tmp", "sdf_hand/{sid}.npz.tmp.npz",
                                 "meta/{sid}.pkl.tmp", "norm/{sid}.npz.tmp.npz"])
def test_export_never_writes_through_a_link_at_the_old_temporary_names(small_build, tmp_path,
                                                                       victim, rel):
    to = tmp_path / "to"
    link = plant(to / rel.format(sid=first_id(small_build)), victim.file)
    export(small_build, to, format="alignsdf", overwrite=True)
    victim.assert_untouched()
    assert link.is_symlink()  # not a name the writer uses any more: left alone


@pytest.mark.parametrize("rel", ["rgb/{sid}.jpg", "sdf_obj/{sid}.npz", "meta/{sid}.pkl",
                                 "sdfprep_scale_factor.json"])
def test_export_replaces_a_link_at_a_final_name(small_build, tmp_path, victim, rel):
    to = tmp_path / "to"
    final = plant(to / rel.format(sid=first_id(small_build)), victim.file)
    export(small_build, to, format="alignsdf", overwrite=True)
    victim.assert_untouched()
    assert_regular(final)


@pytest.mark.parametrize("folder", ["rgb", "sdf_hand", "splits"])
def test_export_refuses_a_folder_that_is_a_link(small_build, tmp_path, victim, folder):
    to = tmp_path / "to"
    plant(to / folder, victim.dir)
    with pytest.raises(ConfigError, match=f"{to / folder} is a symbolic link"):
        export(small_build, to, format="alignsdf", overwrite=True)
    victim.assert_untouched()


def test_cli_export_through_a_planted_folder_link_is_a_clear_error(small_build, tmp_path,
                                                                    victim, capsys):
    to = tmp_path / "to"
    plant(to / "rgb", victim.dir)
    assert main(["export", str(small_build), "--to", str(to), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert f"{to / 'rgb'} is a symbolic link" in err and "Traceback" not in err
    victim.assert_untouched()


# ------------------------------------------------------------------ export (LMDB)
@pytest.mark.parametrize("rel", ["sdf_hand.lmdb/lock.mdb", "norm.lmdb/data.mdb",
                                 "rgb.lmdb"])
def test_lmdb_export_refuses_links_at_the_environment(small_build, tmp_path, victim, rel):
    pytest.importorskip("lmdb")
    to = tmp_path / "to"
    plant(to / rel, victim.dir if rel.endswith(".lmdb") else victim.file)
    with pytest.raises(ConfigError, match=f"{to / rel} is a symbolic link"):
        export(small_build, to, format="gsdf-lmdb", overwrite=True)
    victim.assert_untouched()


def test_lmdb_export_refuses_a_hard_linked_lock_file(small_build, tmp_path, victim):
    pytest.importorskip("lmdb")
    to = tmp_path / "to"
    (to / "meta.lmdb").mkdir(parents=True)
    os.link(victim.file, to / "meta.lmdb" / "lock.mdb")
    with pytest.raises(ConfigError, match="lock.mdb is not a regular file of its own"):
        export(small_build, to, format="gsdf-lmdb", overwrite=True)
    victim.assert_untouched()


# ------------------------------------------------------------------ build output
CONFIG = BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(views=20, resolution=80))


@pytest.mark.parametrize("folder", ["shards", "cache", "cache/double_sided"])
def test_build_refuses_a_folder_that_is_a_link(small_build, tmp_path, victim, folder):
    out = tmp_path / "out"
    shutil.copytree(small_build, out)
    shutil.rmtree(out / folder)
    plant(out / folder, victim.dir)
    with pytest.raises(ConfigError, match=f"{out / folder} is a symbolic link"):
        run_build(ToyReader(n=2, objects=("mug", "can")), CONFIG, out, overwrite=True)
    victim.assert_untouched()


def test_build_lock_file_link_is_refused_not_truncated(tmp_path, victim):
    out = tmp_path / "out"
    plant(out / LOCK, victim.file)
    with pytest.raises(ConfigError, match="symbolic link; refusing to use it as a lock"):
        run_build(ToyReader(n=1, objects=("mug",)), CONFIG, out)
    victim.assert_untouched()
    os.link(victim.file, tmp_path / "hard.lock")
    with pytest.raises(ConfigError, match="not a regular file of its own"):
        lock_directory(tmp_path / "hard.lock")
    victim.assert_untouched()


def test_shard_staging_never_opens_a_planted_name(tmp_path, victim, monkeypatch):
    """Even a temporary name guessed right (the random part forced here) is not written
    through: HDF5 creates it exclusively."""
    monkeypatch.setattr("sdfprep.store.shard.secrets.token_hex", lambda n: "guessed0")
    final = tmp_path / "shard-00000.h5"
    plant(tmp_path / f"shard-00000.h5.tmp-{os.getpid()}-guessed0", victim.file)
    with pytest.raises(OSError):
        ShardWriter(final, {"dataset": "toy"})
    victim.assert_untouched()


def test_a_shard_is_published_in_place_of_a_link(small_build, tmp_path, victim):
    out = tmp_path / "out"
    shutil.copytree(small_build, out)
    shard = out / "shards" / "shard-00000.h5"
    shard.unlink()
    plant(shard, victim.file)
    run_build(ToyReader(n=2, objects=("mug", "can")), CONFIG, out)
    victim.assert_untouched()
    assert_regular(shard)
    with h5py.File(shard, "r") as f:
        assert int(f.attrs["n_samples"]) == 2


# ------------------------------------------------------------------ show
def test_show_all_replaces_a_link_at_a_card_name(small_build, tmp_path, victim,
                                                 monkeypatch):
    import sdfprep.pictures as pictures

    def draw(build_dir, sample_id, path):  # the card's own drawing is tests/test_pictures.py
        return pictures._save(pictures._figure(1, 1), path, {}, {})

    pytest.importorskip("matplotlib")
    monkeypatch.setattr(pictures, "sample_card", draw)
    cards = tmp_path / "cards"
    sid = first_id(small_build)
    plant(cards / f"{sid}.png", victim.file)
    assert main(["show", str(small_build), "--all", "--limit", "1", "--out", str(cards)]) == 0
    victim.assert_untouched()
    assert_regular(cards / f"{sid}.png")


# ------------------------------------------------------------------ training run
def test_train_refuses_a_checkpoints_link_before_training(obman_train_build, tmp_path,
                                                          victim):
    pytest.importorskip("torch")
    from sdfprep.train.config import TrainConfig
    from sdfprep.train.trainer import RUN_FORMAT, train

    build, mano = obman_train_build
    run = tmp_path / "run"
    plant(run / "checkpoints", victim.dir)
    # a run of other settings, started again with --overwrite: its checkpoints/ is a link
    (run / "config.json").write_text(json.dumps({"format": RUN_FORMAT, "build": "other"}))
    (victim.dir / "latest.pt").write_bytes(VICTIM_BYTES)
    cfg = TrainConfig(mano_root=str(mano), image_size=32, n_pos=8, n_neg=8, batch_size=4,
                      epochs=1, workers=0)
    with pytest.raises(ConfigError, match=f"{run / 'checkpoints'} is a symbolic link"):
        train(build, run, cfg, overwrite=True)
    assert (victim.dir / "latest.pt").read_bytes() == VICTIM_BYTES
    (victim.dir / "latest.pt").unlink()
    victim.assert_untouched()


def test_run_metrics_are_never_appended_through_a_link(tmp_path, victim):
    from sdfprep.train.trainer import _append_metrics

    run = tmp_path / "run"
    plant(run / "metrics.jsonl", victim.file)
    with pytest.raises(ConfigError, match="symbolic link; refusing to append"):
        _append_metrics(run, {"epoch": 0})
    (run / "metrics.jsonl").unlink()
    os.link(victim.file, run / "metrics.jsonl")
    with pytest.raises(ConfigError, match="not a regular file of its own"):
        _append_metrics(run, {"epoch": 0})
    victim.assert_untouched()


# ------------------------------------------------------------------ evaluate --out
def test_evaluate_style_json_replaces_a_link(tmp_path, victim):
    """``evaluate --out``, ``reconstruct`` predictions, build records: atomic_write_json."""
    from sdfprep._files import atomic_write_json

    out = plant(tmp_path / "metrics.json", victim.file)
    atomic_write_json(out, {"x": 1})
    victim.assert_untouched()
    assert_regular(out)
    assert json.loads(out.read_text()) == {"x": 1}


def test_target_verifies_each_folder_once(tmp_path, monkeypatch):
    t = Target(tmp_path / "t")
    calls = []
    real = os.lstat
    monkeypatch.setattr("sdfprep._files.os.lstat", lambda p: calls.append(p) or real(p))
    for i in range(50):
        t.write_bytes(f"a/b/{i}.bin", b"x", fsync=False)
    # a and a/b checked once each (missing: lstat, mkdir, lstat), not once per file
    assert [Path(p).name for p in calls] == ["a", "a", "b", "b"]
