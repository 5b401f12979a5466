"""Torch files (checkpoints, backbone weights) checked as zip archives before torch reads them.

``torch.load(..., weights_only=True)`` refuses code, but it believes the archive's sizes:
it inflates a compressed record into a buffer of the record's declared size, so a 950 kB
deflated file holding a 10^9-byte tensor makes it allocate a gigabyte (twice, with the
tensor built from it) before anything can be checked. ``torch.save`` writes every record
uncompressed (``ZIP_STORED``), so the records of a genuine file add up to less than the file.
:func:`check_torch_file` reads the archive's end records and central directory with bounds
(:data:`TORCH_MAX_ENTRIES`, :data:`TORCH_MAX_CENTRAL_DIR_BYTES`) and refuses, before torch
materialises anything:

- a file larger than :data:`TORCH_MAX_FILE_BYTES`, or not a zip archive (the legacy
  pre-1.6 format sizes its storages by numbers in the file, which torch allocates first);
- records whose declared sizes add up to more than the file plus
  :data:`TORCH_UNCOMPRESSED_SLACK`, a compressed tensor record, or a compressed record of
  more than the slack;
- a pickle record (``data.pkl``) larger than :data:`TORCH_MAX_PICKLE_BYTES` (the weights-only
  unpickler builds Python objects from it: tens of bytes of memory per byte).

Reading a file that passes costs about its own size in memory (its records, then the tensors
made from them).
"""

from __future__ import annotations

import os
import struct
import zipfile
from pathlib import Path

from ..errors import SdfprepError

#: Largest torch file read, bytes. A training checkpoint of the paper's model with its Adam
#: state is ~0.4 GB, torchvision's ResNet-18 weights 45 MB.
TORCH_MAX_FILE_BYTES = 4 << 30
#: Records a torch file may hold: one per tensor storage plus ~6 (a checkpoint has a few
#: hundred: parameters, Adam's two moments of each, the MANO arrays, the RNG state).
TORCH_MAX_ENTRIES = 65_536
#: Central directory size, bytes (46 bytes plus the name and extras per record; Python's
#: zipfile builds a ZipInfo of ~0.5 kB per record from it).
TORCH_MAX_CENTRAL_DIR_BYTES = 16 << 20
#: Bytes the records' declared sizes may exceed the file by: room for small compressed
#: records (a pickle written by another zip tool), none for an inflated tensor.
TORCH_UNCOMPRESSED_SLACK = 1 << 20
#: Largest ``data.pkl``, bytes. A checkpoint's is ~100 bytes per tensor (a few hundred kB
#: at most).
TORCH_MAX_PICKLE_BYTES = 4 << 20

_EOCD = b"PK\x05\x06"
_EOCD64 = b"PK\x06\x06"
_EOCD64_LOCATOR = b"PK\x06\x07"
_EOCD_SIZE = 22
_MAX_COMMENT = 0xFFFF


def _end_records(fh, size: int) -> tuple[int, int]:
    """(records, central directory bytes) from a zip's end records, the zip64 ones when
    present; ValueError when there are none."""
    tail_len = min(size, _EOCD_SIZE + _MAX_COMMENT)
    fh.seek(size - tail_len)
    tail = fh.read(tail_len)
    at = tail.rfind(_EOCD)
    if at < 0 or len(tail) - at < _EOCD_SIZE:
        raise ValueError("no zip end record")
    _, _, _, _, entries, cd_size, _, _ = struct.unpack("<4s4H2LH", tail[at:at + _EOCD_SIZE])
    loc = at - 20
    if loc >= 0 and tail[loc:loc + 4] == _EOCD64_LOCATOR:
        _, _, rec_off, _ = struct.unpack("<4sLQL", tail[loc:loc + 20])
        if rec_off + 56 <= size:
            fh.seek(rec_off)
            rec = fh.read(56)
            if rec[:4] == _EOCD64:
                entries, cd_size = struct.unpack("<QQ", rec[32:48])
    return entries, cd_size


def check_torch_file(path: str | os.PathLike, what: str, error: type[SdfprepError]) -> None:
    """Refuse a torch file whose archive would make ``torch.load`` allocate beyond its size.

    Parameters
    ----------
    path : path
    what : str
        What the file is ("checkpoint", "backbone weights file"), for messages.
    error : SdfprepError subclass
        Raised, naming the file: missing, unreadable, too large, not a zip archive (legacy
        format), or records beyond the bounds of the module docstring.
    """
    p = Path(os.fspath(path))
    try:
        with open(p, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > TORCH_MAX_FILE_BYTES:
                raise error(f"{p}: {what} of {size} bytes is larger than "
                            f"{TORCH_MAX_FILE_BYTES}; refusing to read it")
            try:
                entries, cd_size = _end_records(fh, size)
            except ValueError:
                raise error(f"{p}: {what} is not a torch zip archive (torch.save's format "
                            "since torch 1.6); a legacy-format file sizes its storages by "
                            "numbers torch believes, so it is not read: re-save it with a "
                            "current torch where you trust it") from None
            if entries > TORCH_MAX_ENTRIES or cd_size > TORCH_MAX_CENTRAL_DIR_BYTES:
                raise error(f"{p}: {what} declares {entries} records in a central directory "
                            f"of {cd_size} bytes (at most {TORCH_MAX_ENTRIES} records, "
                            f"{TORCH_MAX_CENTRAL_DIR_BYTES} bytes); not a torch file")
            fh.seek(0)
            with zipfile.ZipFile(fh) as z:
                infos = z.infolist()
    except FileNotFoundError:
        raise error(f"{p}: {what} does not exist") from None
    except IsADirectoryError:
        raise error(f"{p}: {what} is a directory, not a file") from None
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError,
            struct.error) as exc:
        raise error(f"{p}: unreadable {what} ({type(exc).__name__}: {str(exc)[:200]})") from None
    if len(infos) > TORCH_MAX_ENTRIES:
        raise error(f"{p}: {what} holds {len(infos)} records (at most {TORCH_MAX_ENTRIES}); "
                    "not a torch file")
    total = 0
    for info in infos:
        name = info.filename
        declared = info.file_size
        total += declared
        compressed = info.compress_type != zipfile.ZIP_STORED
        if compressed and ("/data/" in name or declared > TORCH_UNCOMPRESSED_SLACK):
            raise error(f"{p}: {what} record {name[:100]!r} is compressed and declares "
                        f"{declared} bytes from {info.compress_size}; torch.save stores "
                        "records uncompressed, refusing a possible decompression bomb")
        if name.endswith("data.pkl") and declared > TORCH_MAX_PICKLE_BYTES:
            raise error(f"{p}: {what} record {name[:100]!r} is a pickle of {declared} bytes "
                        f"(at most {TORCH_MAX_PICKLE_BYTES}); not a torch file")
    if total > size + TORCH_UNCOMPRESSED_SLACK:
        raise error(f"{p}: {what} records declare {total} bytes in a file of {size}; "
                    "refusing a possible decompression bomb")


__all__ = ["check_torch_file", "TORCH_MAX_FILE_BYTES", "TORCH_MAX_ENTRIES",
           "TORCH_MAX_CENTRAL_DIR_BYTES", "TORCH_UNCOMPRESSED_SLACK", "TORCH_MAX_PICKLE_BYTES"]
