"""Writing into output folders safely, and the names that may become paths.

Output folders (an export's ``--to``, a build's ``--out``, a training run, ``show --out``)
may hold links planted by someone else; names read from records and dataset files (a
manifest's ids and dataset name, ``build.json`` fields, DexYCB and ShapeNet names) may be
crafted. Everything sdfprep writes goes through this module:

- :class:`Target` ``(root)``: one output folder. ``.dir(rel)`` returns a folder checked to
  be a real directory at every level below ``root`` (``lstat`` from the root down, missing
  ones made with :func:`os.mkdir`; a link or a file among them is an error naming it;
  verified folders cached per object, so a 100k-file export checks each folder once);
  ``.write_bytes(rel, data)``, ``.write_json(rel, obj)`` and ``.open(rel)`` (a context
  manager yielding a binary or text file object, for writers that stream) write a file;
  ``.append_text(rel, text)`` appends (``metrics.jsonl``), refusing a link or hard link;
  ``.lmdb_dir(rel)`` is a folder ready for ``lmdb.open`` (its ``data.mdb`` / ``lock.mdb``, if
  present, regular files of their own).
- Every file is written under a unique temporary name in its final folder
  (``<name>.tmp-<pid>-<random>``, created with ``O_CREAT | O_EXCL | O_NOFOLLOW``: a planted
  link or file at any name is never opened, so concurrent writers never share one either),
  fsynced and renamed onto the final name with :func:`os.replace` (atomic within one file
  system; a link or hard link at the final name is replaced, not written through; the last
  rename wins, whole). On any error the temporary file is removed and the error re-raised.
- :func:`atomic_write` / :func:`atomic_write_json` / :func:`atomic_open` do the same for
  one path; with ``root=`` the folders from ``root`` down are checked as by :class:`Target`.
- :func:`plain_name`: the one check of a string that becomes a path component (a non-empty
  ``str`` of letters, digits, ``_``, ``.``, ``-``, at most 255 characters, not ``.``/``..``);
  a failure names the file and field it came from.

The checks defend against links planted before or between sdfprep's writes, not against a
process racing each system call (that would need ``openat2``); HDF5 shards, which h5py opens
itself, are created with HDF5's exclusive mode under a unique name by
:class:`sdfprep.store.shard.ShardWriter`.

Also here: :func:`read_bounded` (a small untrusted file, bounded), :func:`is_empty_dir`
(what a first build or an export may write into) and :func:`lock_directory`, an advisory,
non-blocking ``fcntl.flock`` on a lock file that only the process that took it holds (forked
children close their copy), released by ``release()``; where ``fcntl`` is missing (Windows)
it is skipped.
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path, PurePath
from typing import IO

try:  # POSIX only
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

log = logging.getLogger(__name__)

#: What a name from a record or a dataset file may be made of to become one path component.
PLAIN_NAME = re.compile(r"[A-Za-z0-9_.\-]+")
#: Longest plain name (characters): the common file-system limit on one component.
PLAIN_NAME_MAX = 255
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
#: A file created by this call only: never an existing file, never through a link.
_NEW_FILE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC


def read_bounded(path, limit: int, what: str, error=None) -> bytes:
    """The bytes of a small untrusted file, read with bounded memory.

    Refused before it is opened: a path that is not a regular file (a FIFO or device would
    block or never end) and a file larger than ``limit`` bytes; the read itself is capped at
    ``limit + 1`` bytes in case the file grows meanwhile. ``error`` (default
    :class:`~sdfprep.errors.ConfigError`) is raised with a message naming ``path`` and
    ``what`` ("id list", "face-label file").
    """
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


def _error_class(error):
    if error is None:
        from .errors import ConfigError as error
    return error


def plain_name(value, what: str, error=None, *, max_length: int = PLAIN_NAME_MAX) -> str:
    """``value`` if it can be used as one path component; else ``error`` naming ``what``.

    A plain name is a non-empty ``str`` of at most ``max_length`` characters from
    :data:`PLAIN_NAME` (letters, digits, ``_``, ``.``, ``-``: so no ``/``, ``\\``, NUL, space
    or drive letter), and not ``.`` or ``..``. Every string read from a record or a dataset
    file that becomes part of a path passes this check first.

    Parameters
    ----------
    value : object
        The candidate name (anything: it comes from a file).
    what : str
        What it is and where it came from, e.g. ``"manifest.json: field 'dataset'"``.
    error : type, optional
        The :class:`~sdfprep.errors.SdfprepError` subclass raised (default
        :class:`~sdfprep.errors.DatasetError`).
    max_length : int
        Longest accepted name (characters).
    """
    if error is None:
        from .errors import DatasetError as error
    if (not isinstance(value, str) or not 0 < len(value) <= max_length
            or PLAIN_NAME.fullmatch(value) is None or value in (".", "..")):
        shown = repr(value) if not isinstance(value, str) or len(value) <= 80 \
            else repr(value[:80]) + "..."
        raise error(f"{what} {shown} is not a plain file name (1 to {max_length} letters, "
                    "digits, '_', '.' or '-'; not '.' or '..'); refusing to use it as a path")
    return value


def _create_unique(directory: Path, name: str, readable: bool = False) -> tuple[int, Path]:
    """A new, empty file next to ``directory / name``, created by this call (``O_EXCL``: a
    link or file already there is never opened), and its descriptor (write-only, or
    read-write if ``readable``)."""
    flags = _NEW_FILE_FLAGS if not readable else \
        (_NEW_FILE_FLAGS & ~os.O_WRONLY) | os.O_RDWR
    for _ in range(16):
        tmp = directory / f"{name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        try:
            return os.open(tmp, flags, 0o644), tmp
        except FileExistsError:  # a planted name (or a 2^-32 collision): draw another
            continue
    raise FileExistsError(f"{directory}: no free temporary name for {name} after 16 tries")


@contextmanager
def _staged(path: Path, mode: str, fsync: bool, encoding: str | None) -> Iterator[IO]:
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    fd, tmp = _create_unique(path.parent, path.name)
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else
                                     {"encoding": encoding or "utf-8", "newline": ""})) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        # replace() renames onto the final name; a link there is replaced, never followed
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


class Target:
    """A folder sdfprep writes into, with nothing written outside it or through a link in it.

    ``root`` is the folder the user named (``--to``, ``--out``, a run folder); it is created
    if missing and may itself be a link the user chose. Everything below it is checked:

    - every folder between ``root`` and a file is ``lstat``-ed from the root down and must
      be a real directory (a symbolic link or anything else is a ``error`` naming it);
      missing ones are created with :func:`os.mkdir`, which never follows a link. Folders
      verified once are remembered by this object (so writing 100k files into ``rgb/``
      checks ``rgb/`` once); a :class:`Target` is meant to live for one command;
    - every file is written under a unique temporary name in its final folder, created with
      ``O_CREAT | O_EXCL | O_NOFOLLOW`` (a link or file planted at any name is never
      opened), fsynced and renamed onto the final name with :func:`os.replace`, which
      replaces a link or hard link found there instead of writing through it;
    - names are relative paths (``"rgb/00000000.jpg"``): absolute ones and ``..`` are
      refused.

    Parameters
    ----------
    root : path
        The target folder.
    error : type, optional
        The :class:`~sdfprep.errors.SdfprepError` subclass raised for a refused path
        (default :class:`~sdfprep.errors.ConfigError`: the target is the user's).
    create : bool
        Create ``root`` (and its parents) if missing; else it must exist.
    """

    def __init__(self, root, *, error=None, create: bool = True):
        self.root = Path(os.fspath(root))
        self.error = _error_class(error)
        self._verified: set[tuple[str, ...]] = {()}
        try:
            if create:
                self.root.mkdir(parents=True, exist_ok=True)
            if not stat.S_ISDIR(os.stat(self.root).st_mode):
                raise self.error(f"{self.root} is not a directory")
        except FileNotFoundError:
            raise self.error(f"{self.root}: directory not found") from None
        except FileExistsError:
            raise self.error(f"{self.root} exists and is not a directory") from None
        except OSError as exc:
            raise self.error(f"{self.root}: cannot use it as an output folder ({exc})") from exc

    def _parts(self, rel) -> tuple[str, ...]:
        pure = PurePath(os.fspath(rel))
        parts = tuple(p for p in pure.parts if p != ".")
        if pure.is_absolute() or pure.anchor or ".." in parts:
            raise self.error(f"{rel!s}: not a relative path inside {self.root}")
        return parts

    def relative(self, path) -> tuple[str, ...]:
        """The components of ``path`` (absolute, or relative to the working directory)
        below :attr:`root`; ``error`` if it is not lexically inside it."""
        p = Path(os.fspath(path))
        try:
            rel = p.relative_to(self.root)
        except ValueError:
            try:
                rel = Path(os.path.abspath(p)).relative_to(os.path.abspath(self.root))
            except ValueError:
                raise self.error(f"{p}: not inside the output folder {self.root}") from None
        return self._parts(rel)

    def _verify(self, parts: tuple[str, ...], create: bool) -> Path:
        for i in range(1, len(parts) + 1):
            key = parts[:i]
            if key in self._verified:
                continue
            p = self.root.joinpath(*key)
            try:
                try:
                    st = os.lstat(p)
                except FileNotFoundError:
                    if not create:
                        raise self.error(f"{p}: directory not found") from None
                    try:
                        os.mkdir(p, 0o755)
                    except FileExistsError:  # made meanwhile: checked below as any other
                        pass
                    st = os.lstat(p)
            except OSError as exc:
                raise self.error(f"{p}: cannot create or inspect this folder ({exc})") from exc
            if stat.S_ISLNK(st.st_mode):
                raise self.error(f"{p} is a symbolic link; refusing to write through it "
                                 f"(everything is written inside {self.root})")
            if not stat.S_ISDIR(st.st_mode):
                raise self.error(f"{p} exists and is not a directory")
            self._verified.add(key)
        return self.root.joinpath(*parts)

    def dir(self, rel="", *, create: bool = True) -> Path:
        """``root / rel`` checked (and created, unless not ``create``) as a real directory
        at every level; the :class:`~pathlib.Path`."""
        return self._verify(self._parts(rel), create)

    def path(self, rel) -> Path:
        """The final path of file ``rel``, its folders checked and created (the file itself
        is not looked at: :meth:`write_bytes` and :meth:`open` replace whatever is there)."""
        parts = self._parts(rel)
        if not parts:
            raise self.error(f"{rel!s}: a file name is needed inside {self.root}")
        self._verify(parts[:-1], True)
        return self.root.joinpath(*parts)

    def write_bytes(self, rel, data, *, fsync: bool = True) -> Path:
        """Write ``data`` (bytes-like) to ``rel`` atomically (see the class). Returns the
        path. OSError (disk full, permissions) propagates, the temporary removed."""
        path = self.path(rel)
        with _staged(path, "wb", fsync, None) as fh:
            fh.write(data)
        return path

    def write_json(self, rel, payload, *, fsync: bool = True, **dumps_kwargs) -> Path:
        """:meth:`write_bytes` of ``json.dumps(payload, **dumps_kwargs)`` in UTF-8."""
        return self.write_bytes(rel, json.dumps(payload, **dumps_kwargs).encode("utf-8"),
                                fsync=fsync)

    @contextmanager
    def open(self, rel, mode: str = "wb", *, fsync: bool = True,
             encoding: str | None = None) -> Iterator[IO]:
        """A new file object (``mode`` ``"wb"`` or ``"w"``, UTF-8) for writing ``rel``
        incrementally; renamed onto ``rel`` when the block ends without an error, removed
        otherwise. For writers that stream (``np.savez`` into a file object, JSON lines)."""
        path = self.path(rel)
        with _staged(path, mode, fsync, encoding) as fh:
            yield fh

    @contextmanager
    def scratch(self, rel, mode: str = "w+", *, encoding: str = "utf-8") -> Iterator[IO]:
        """A new scratch file next to ``rel`` (unique name, created as the temporaries
        above), open for writing and reading back (``mode`` ``"w+"`` or ``"w+b"``); removed
        when the block ends, whatever happens."""
        if mode not in ("w+", "w+b"):
            raise ValueError(f"mode must be 'w+' or 'w+b', got {mode!r}")
        path = self.path(rel)
        fd, tmp = _create_unique(path.parent, path.name, readable=True)
        try:
            with os.fdopen(os.dup(fd), mode, **({} if "b" in mode else
                                                 {"encoding": encoding})) as fh:
                yield fh
        finally:
            os.close(fd)
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass

    def append_text(self, rel, text: str, *, fsync: bool = False) -> Path:
        """Append ``text`` (UTF-8) to ``rel``, created if missing; a link or a file with
        other hard links at ``rel`` is refused (appending would write into another file)."""
        path = self.path(rel)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _NOFOLLOW | _CLOEXEC,
                         0o644)
        except OSError:
            if os.path.islink(path):
                raise self.error(f"{path} is a symbolic link; refusing to append through "
                                 "it") from None
            raise
        with os.fdopen(fd, "ab") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
                raise self.error(f"{path} is not a regular file of its own (a hard link or "
                                 "a special file); refusing to append to it")
            fh.write(text.encode("utf-8"))
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        return path

    def lmdb_dir(self, rel) -> Path:
        """The folder of an LMDB environment at ``rel``, safe to hand to ``lmdb.open``.

        ``lmdb.open`` creates or opens ``data.mdb`` and ``lock.mdb`` following links, so
        the folder is checked as any other and each of the two, if present, must be a
        regular file with no other hard link; the caller opens the environment right away.
        """
        d = self.dir(rel)
        for name in ("data.mdb", "lock.mdb"):
            p = d / name
            try:
                st = os.lstat(p)
            except FileNotFoundError:
                continue
            if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
                kind = "a symbolic link" if stat.S_ISLNK(st.st_mode) else \
                    "not a regular file of its own"
                raise self.error(f"{p} is {kind}; refusing to open an LMDB environment "
                                 "through it")
        return d


def atomic_write(path, data: bytes, fsync: bool = True, *, root=None) -> Path:
    """Write ``data`` to ``path`` atomically: a unique temporary file in the same directory
    created with ``O_CREAT | O_EXCL | O_NOFOLLOW``, fsync, :func:`os.replace`.

    Parameters
    ----------
    path : str or os.PathLike
        The final file; without ``root`` its directory must exist.
    data : bytes
    fsync : bool
        Flush the temporary file to disk before the rename (default), so a crash never leaves
        a renamed but empty file. Tests and throw-away trees may pass False.
    root : path, optional
        The output folder ``path`` must be inside: every folder from ``root`` down to
        ``path`` is checked to be a real directory and missing ones are created
        (:class:`Target`); a link among them is a ConfigError naming it.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(os.fspath(path))
    if root is not None:
        t = Target(root)
        t.path(Path(*t.relative(path)))
    with _staged(path, "wb", fsync, None) as fh:
        fh.write(data)
    return path


def atomic_write_json(path, payload, *, fsync: bool = True, root=None, **dumps_kwargs) -> Path:
    """:func:`atomic_write` of ``json.dumps(payload, **dumps_kwargs)`` encoded as UTF-8."""
    return atomic_write(path, json.dumps(payload, **dumps_kwargs).encode("utf-8"), fsync=fsync,
                        root=root)


@contextmanager
def atomic_open(path, mode: str = "wb", *, fsync: bool = True, root=None,
                encoding: str | None = None) -> Iterator[IO]:
    """The streaming form of :func:`atomic_write`: a file object (``"wb"`` or ``"w"``)
    renamed onto ``path`` when the block ends without an error, removed otherwise."""
    path = Path(os.fspath(path))
    if root is not None:
        t = Target(root)
        t.path(Path(*t.relative(path)))
    with _staged(path, mode, fsync, encoding) as fh:
        yield fh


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
    # the lock file is truncated and written below: never through a planted link or hard link
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | _NOFOLLOW | _CLOEXEC, 0o644)
    except OSError:
        if os.path.islink(path):
            from .errors import ConfigError

            raise ConfigError(f"{path} is a symbolic link; refusing to use it as a lock "
                              "file") from None
        raise
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        os.close(fd)
        from .errors import ConfigError

        raise ConfigError(f"{path} is not a regular file of its own (a hard link or a "
                          "special file); refusing to use it as a lock file")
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


__all__ = ["PLAIN_NAME", "DirectoryLock", "LockHeld", "Target", "atomic_open", "atomic_write",
           "atomic_write_json", "is_empty_dir", "lock_directory", "plain_name", "read_bounded"]
