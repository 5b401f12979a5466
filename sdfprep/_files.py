"""Whole-file atomic writes: a reader sees the old file or the new one, never half of one.

:func:`atomic_write` writes the bytes to a temporary file in the same directory (a name
unique to this process and call: ``<name>.tmp-<pid>-<random>``, so concurrent writers on one
or several hosts never share it), fsyncs it, and renames it over ``path`` with
:func:`os.replace` (atomic on POSIX and Windows within one file system; the last rename
wins, whole). On any error the temporary file is removed and the error re-raised.

Files written incrementally by another library (the HDF5 shards staged by
:class:`sdfprep.shards.ShardWriter`) are staged by their writers, not here.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path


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


__all__ = ["atomic_write", "atomic_write_json"]
