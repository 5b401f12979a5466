"""Output directories sdfprep owns (issue 12, finding 6): a build writes only into a new, empty
or sdfprep directory, ``--overwrite`` deletes only what sdfprep wrote, a corrupt ``build.json``
is a clear error, an export does not mix into a non-empty directory, and one build at a time
runs in a directory."""

from __future__ import annotations

import json
import logging
import os
import shutil

import pytest
from sdfprep.cli.main import main

from sdfprep.errors import ConfigError
from sdfprep.export import export
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import LOCK, MARKER, run_build

from ..pipeline_fixtures import ToyReader

CONFIG = BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(views=20, resolution=80))


def reader():
    return ToyReader(n=2, objects=("mug", "can"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("owned") / "out"
    run_build(reader(), CONFIG, out)
    return out


@pytest.fixture
def copy(built, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(built, dst)
    return dst


def test_a_build_writes_its_marker(built):
    marker = json.loads((built / MARKER).read_text())
    assert marker["format"] == "sdfprep-build"
    assert {"format_version", "sdfprep_version", "created"} <= set(marker)


def test_a_foreign_directory_is_refused_and_its_manifest_kept(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    mine = json.dumps({"my": "own manifest"})
    (out / "manifest.json").write_text(mine)
    for overwrite in (False, True):  # --overwrite replaces a build, not someone's directory
        with pytest.raises(ConfigError, match="not an sdfprep build") as e:
            run_build(reader(), CONFIG, out, overwrite=overwrite)
        assert str(out) in str(e.value)
    assert (out / "manifest.json").read_text() == mine
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]  # nothing written


def test_an_empty_directory_and_a_file_as_out(tmp_path):
    (tmp_path / "empty").mkdir()
    report = run_build(reader(), CONFIG, tmp_path / "empty")
    assert report.total == 2 and (tmp_path / "empty" / MARKER).is_file()
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ConfigError, match="not a directory"):
        run_build(reader(), CONFIG, tmp_path / "a_file")


def test_a_build_from_before_the_marker_is_accepted_and_marked(copy):
    (copy / MARKER).unlink()
    report = run_build(reader(), CONFIG, copy)
    assert report.shards_reused == 1 and report.shards_built == 0
    assert (copy / MARKER).is_file()


def test_overwrite_deletes_only_what_sdfprep_wrote(copy, caplog):
    shards = copy / "shards"
    (shards / "thesis_results.h5").write_bytes(b"two years of work")
    (shards / "notes.tmp.txt").write_text("not a shard temporary")
    (shards / "plots").mkdir()
    (shards / "plots" / "fig1.png").write_bytes(b"png")
    (shards / "shard-00007.h5.tmp-4242-deadbeef").write_bytes(b"stale")
    other = BuildConfig(shard_size=1, double_sided=DoubleSidedConfig(views=20, resolution=80))
    with caplog.at_level(logging.WARNING, logger="sdfprep.pipeline.run"):
        report = run_build(reader(), other, copy, overwrite=True)
    assert report.shards_built == 2 and report.kept + report.n_rejected + report.failed == 2
    assert (shards / "thesis_results.h5").read_bytes() == b"two years of work"
    assert (shards / "notes.tmp.txt").exists()
    assert (shards / "plots" / "fig1.png").read_bytes() == b"png"
    assert not (shards / "shard-00007.h5.tmp-4242-deadbeef").exists()
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert "thesis_results.h5" in warned and "plots" in warned
    m = json.loads((copy / "manifest.json").read_text())
    assert m["config"]["shard_size"] == 1


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", "\xff\xfe"])
def test_a_corrupt_build_json_is_a_clear_error(copy, text):
    (copy / "build.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(ConfigError, match="build.json") as e:
        run_build(reader(), CONFIG, copy)
    assert "--overwrite" in str(e.value) and "another output directory" in str(e.value)
    report = run_build(reader(), CONFIG, copy, overwrite=True)  # the way out it names
    assert report.total == 2
    assert json.loads((copy / "build.json").read_text())["config_hash"]


def test_export_into_a_non_empty_directory_is_refused(built, tmp_path):
    to = tmp_path / "to"
    to.mkdir()
    (to / "other_build.txt").write_text("an earlier export")
    with pytest.raises(ConfigError, match="not empty"):
        export(built, to, format="alignsdf")
    assert sorted(p.name for p in to.iterdir()) == ["other_build.txt"]  # nothing written
    r = export(built, to, format="alignsdf", overwrite=True)
    assert (to / "other_build.txt").exists() and (to / "norm").is_dir()
    assert r["to_dir"] == str(to)
    assert export(built, tmp_path / "new", format="alignsdf")["to_dir"]  # a new one is fine


def test_export_cli_overwrite(built, tmp_path):
    to = tmp_path / "to"
    to.mkdir()
    (to / "x").write_text("x")
    assert main(["-q", "export", str(built), "--to", str(to)]) == ConfigError.exit_code
    assert not (to / "norm").exists()
    assert main(["-q", "export", str(built), "--to", str(to), "--overwrite"]) == 0
    assert (to / "norm").is_dir()


def test_a_held_lock_refuses_a_second_build(copy):
    fcntl = pytest.importorskip("fcntl")
    # another build's temporary, which the refused build must not delete
    tmp = copy / "shards" / "shard-00000.h5.tmp-4242-cafebabe"
    tmp.write_bytes(b"being written")
    fd = os.open(copy / LOCK, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.ftruncate(fd, 0)
        os.write(fd, b"pid 4242 on elsewhere\n")
        with pytest.raises(ConfigError, match=r"another build is running in .*\(pid 4242"):
            run_build(reader(), CONFIG, copy)
        assert tmp.exists()
    finally:
        os.close(fd)  # releases it
    tmp.unlink()
    assert run_build(reader(), CONFIG, copy).shards_reused == 1


def test_the_lock_is_released_after_a_build_and_after_an_error(copy):
    fcntl = pytest.importorskip("fcntl")

    def lockable():
        fd = os.open(copy / LOCK, os.O_RDWR | os.O_CREAT)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            return False
        finally:
            os.close(fd)

    run_build(reader(), CONFIG, copy)
    assert lockable()
    (copy / "build.json").write_text("{")
    with pytest.raises(ConfigError):
        run_build(reader(), CONFIG, copy)
    assert lockable()
