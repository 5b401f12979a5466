"""sdfprep._files: the one whole-file atomic writer."""

from __future__ import annotations

import json

import pytest

from sdfprep._files import atomic_write, atomic_write_json


def test_atomic_write_replaces_whole_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")
    assert atomic_write(p, b"new contents") == p
    assert p.read_bytes() == b"new contents"
    atomic_write_json(tmp_path / "b.json", {"x": 1}, fsync=False, sort_keys=True)
    assert json.loads((tmp_path / "b.json").read_text()) == {"x": 1}
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.bin", "b.json"]


def test_atomic_write_cleans_up_on_error(tmp_path, monkeypatch):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("sdfprep._files.os.replace", fail)
    with pytest.raises(OSError, match="disk full"):
        atomic_write(p, b"new")
    assert p.read_bytes() == b"old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.bin"]


def _fixed_tokens(monkeypatch, *tokens):
    """Make the writer's random part of temporary names predictable (an attacker's guess)."""
    it = iter(tokens)
    monkeypatch.setattr("sdfprep._files.secrets.token_hex", lambda n: next(it))


def test_a_planted_file_at_the_temporary_name_is_never_opened(tmp_path, monkeypatch):
    import os

    p = tmp_path / "a.bin"
    guessed = tmp_path / f"a.bin.tmp-{os.getpid()}-guess"
    guessed.write_bytes(b"someone else's")
    _fixed_tokens(monkeypatch, "guess", "fresh")
    atomic_write(p, b"new")  # the taken name is skipped (O_EXCL), another one drawn
    assert p.read_bytes() == b"new" and guessed.read_bytes() == b"someone else's"


def test_a_link_at_the_temporary_or_final_name_is_not_followed(tmp_path, monkeypatch):
    import os

    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    d = tmp_path / "out"
    d.mkdir()
    (d / f"a.bin.tmp-{os.getpid()}-guess").symlink_to(victim)
    (d / "a.bin").symlink_to(victim)
    _fixed_tokens(monkeypatch, "guess", "fresh")
    atomic_write(d / "a.bin", b"new")
    assert victim.read_bytes() == b"precious"
    assert not (d / "a.bin").is_symlink() and (d / "a.bin").read_bytes() == b"new"


def test_a_link_between_root_and_the_file_is_refused(tmp_path):
    from sdfprep._files import atomic_open
    from sdfprep.errors import ConfigError

    victim = tmp_path / "victim"
    victim.mkdir()
    root = tmp_path / "root"
    (root / "a").mkdir(parents=True)
    (root / "a" / "b").symlink_to(victim, target_is_directory=True)
    with pytest.raises(ConfigError, match=r"root/a/b is a symbolic link"):
        atomic_write(root / "a" / "b" / "c" / "x.bin", b"x", root=root)
    with pytest.raises(ConfigError, match=r"root/a/b is a symbolic link"):
        with atomic_open(root / "a" / "b" / "x.txt", "w", root=root) as fh:
            fh.write("x")
    with pytest.raises(ConfigError, match="not inside"):
        atomic_write(tmp_path / "elsewhere.bin", b"x", root=root)
    assert list(victim.iterdir()) == []
    atomic_write(root / "a" / "new" / "x.bin", b"x", root=root)  # missing folders are made
    assert (root / "a" / "new" / "x.bin").read_bytes() == b"x"


def test_target_refuses_paths_that_leave_it(tmp_path):
    from sdfprep._files import Target
    from sdfprep.errors import ConfigError

    t = Target(tmp_path / "t")
    for rel in ("../x", "/abs", "a/../../x"):
        with pytest.raises(ConfigError, match="not a relative path inside"):
            t.write_bytes(rel, b"x")
    (tmp_path / "t" / "file").write_bytes(b"")
    with pytest.raises(ConfigError, match="exists and is not a directory"):
        t.write_bytes("file/x", b"x")


def test_streamed_file_is_renamed_whole_or_removed(tmp_path):
    from sdfprep._files import Target

    t = Target(tmp_path)
    with t.open("s.txt", "w", fsync=False) as fh:
        fh.write("line 1\n")
        assert not (tmp_path / "s.txt").exists()  # nothing under the final name yet
    assert (tmp_path / "s.txt").read_text() == "line 1\n"
    with pytest.raises(RuntimeError):
        with t.open("s.txt", "w") as fh:
            fh.write("half")
            raise RuntimeError("writer failed")
    assert (tmp_path / "s.txt").read_text() == "line 1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.txt"]
