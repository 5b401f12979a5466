"""Whole-file atomic writes: a reader sees the old file or the new one, never half of one.

:func:`atomic_write` writes the bytes to a temporary file in the same directory (a name
unique to this process and call: ``<name>.tmp-<pid>-<random>``, so concurrent writers on one
or several hosts never share it), fsyncs it, and renames it over ``path`` with
:func:`os.replace` (atomic on POSIX and Windows within one file system; the last rename
wins, whole). On any error the temporary file is removed and the error re-raised.

Files written incrementally by another library (the HDF5 shards staged by
:class:`sdfprep.store.shard.ShardWriter`) are staged by their writers, not here.

Output directories: :func:`is_empty_dir` (what a first build or an export may write into) and
:func:`lock_directory`, an advisory, non-blocking ``fcntl.flock`` on a lock file that only the
process that took it holds (forked children close their copy), released by ``release()``;
where ``fcntl`` is missing (Windows) it is skipped.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
from pathlib import Path

try:  # POSIX only
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

log = logging.getLogger(__name__)


def read_bounded(path, limit: int, what: str, error=None) -> bytes:
    """The bytes of a small untrusted file, read with bounded memory.

    Refused before it is opened: a path that is not a regular file (a FIFO or device would
    block or never end) and a file larger than ``limit`` bytes; the read itself is capped at
    ``limit + 1`` bytes in case the file grows meanwhile. ``error`` (default
    :class:`~sdfprep.errors.ConfigError`) is raised with a message naming ``path`` and
    ``what`` ("id list", "face-label file").
    """
    import stat

    if error is None:
        from .errors import ConfigError as error
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: {what} is not a regular file")
        if st.st_size > limit:
            raise error(f"{path}: {what} is {st.st_size} bytes, larger than {limit}; "
                        "refusing to read it")
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc})") from exc
    if len(data) > limit:
        raise error(f"{path}: {what} is larger than {limit} bytes; refusing to read it")
    return data


def atomic_write(path, data: bytes, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory, rename).

    Parameters
    ----------
    path : str or os.PathLike
        The final file; its directory must exist.
    data : bytes
    fsync : bool
        Flush the temporary file to disk before the rename (default), so a crash never leaves
        a renamed but empty file. Tests and throw-away trees may pass False.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(os.fspath(path))
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path, payload, *, fsync: bool = True, **dumps_kwargs) -> Path:
    """:func:`atomic_write` of ``json.dumps(payload, **dumps_kwargs)`` encoded as UTF-8."""
    return atomic_write(path, json.dumps(payload, **dumps_kwargs).encode("utf-8"), fsync=fsync)


def is_empty_dir(path, ignore=()) -> bool:
    """True if ``path`` does not exist or is a directory holding nothing but entries whose
    names are in ``ignore`` (a collection of names, or a predicate ``f(name) -> bool``);
    False for a non-empty directory. NotADirectoryError for anything else (a file)."""
    path = Path(os.fspath(path))
    if not path.exists():
        return True
    if not path.is_dir():
        raise NotADirectoryError(f"{path} exists and is not a directory")
    skip = ignore if callable(ignore) else (lambda name: name in ignore)
    return all(skip(p.name) for p in path.iterdir())


class LockHeld(OSError):
    """:func:`lock_directory` found the lock taken; ``holder`` is what the holder wrote in it
    (its pid and host), or "" if unreadable."""

    def __init__(self, path, holder: str):
        super().__init__(f"{path} is locked by {holder or 'another process'}")
        self.path = Path(path)
        self.holder = holder


#: Lock file descriptors this process holds (closed in forked children: only the process
#: that took a lock holds it).
_held_fds: set[int] = set()


def _close_in_child() -> None:
    for fd in list(_held_fds):
        try:
            os.close(fd)
        except OSError:
            pass
    _held_fds.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_in_child)


class DirectoryLock:
    """A held :func:`lock_directory` lock; ``release()`` (or leaving the ``with`` block) frees
    it. The lock file stays (removing it would let a third process lock a new inode)."""

    def __init__(self, path: Path, fd: int | None):
        self.path = path
        self._fd = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        _held_fds.discard(fd)
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> DirectoryLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_directory(lock_file) -> DirectoryLock:
    """Take an advisory exclusive lock on ``lock_file`` (created if missing) without waiting.

    Writes ``pid <pid> on <host>`` into the file once held. Raises :class:`LockHeld` if another
    process (or another open of the file in this process) holds it. Without ``fcntl``
    (Windows) nothing is locked: a :class:`DirectoryLock` that holds nothing is returned.
    """
    path = Path(os.fspath(lock_file))
    if fcntl is None:  # pragma: no cover - Windows
        log.debug("no fcntl on this platform: %s is not locked", path)
        return DirectoryLock(path, None)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        try:
            holder = os.pread(fd, 256, 0).decode("utf-8", "replace").strip()
        except OSError:
            holder = ""
        os.close(fd)
        raise LockHeld(path, holder) from e
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {os.uname().nodename}\n".encode(), 0)
    except OSError:  # the lock is what matters; the note is for the message
        pass
    _held_fds.add(fd)
    return DirectoryLock(path, fd)


__all__ = ["DirectoryLock", "LockHeld", "atomic_write", "atomic_write_json", "is_empty_dir",
           "lock_directory"]
