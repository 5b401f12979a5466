"""Reading one array of an untrusted ``.npz`` with its declared size checked first.

``np.load`` allocates an array's declared shape (and inflates its zip member) before any check
of the content, so a 1 kB file can ask for gigabytes: ``(10**9, 3)`` float64 is a 100-byte
header. :func:`read_npz_member` reads the ``.npy`` header from the member stream, checks the
dtype kind and the declared size against the caller's limit, and only then reads exactly that
many bytes (a member inflating to more is refused without inflating the rest). Used for
DexYCB's label files and the MANO ``.npz`` written by :func:`sdfprep.mano.convert_mano`.
"""

from __future__ import annotations

import math
import zipfile

import numpy as np


def read_npz_member(z: zipfile.ZipFile, key: str, path, *, max_elements: int,
                    max_bytes: int | None = None, kinds: str = "biuf",
                    rule: str = "", error=ValueError) -> np.ndarray:
    """The array ``<key>.npy`` of an open npz, read only if its header passes.

    Parameters
    ----------
    z : zipfile.ZipFile
    key : str
        Member name without ``.npy``.
    path : path
        The npz file (named in error messages).
    max_elements : int
        Most elements the declared shape may have.
    max_bytes : int, optional
        Most bytes the declared data may have (default ``16 * max_elements``: complex128).
    kinds : str
        Accepted ``dtype.kind`` letters (default numeric and boolean: no object dtype).
    rule : str
        What the accepted arrays are, for messages ("a DexYCB label array is numeric with
        at most 4096 elements").
    error : type
        The exception raised (the caller's SdfprepError subclass).

    Raises
    ------
    error
        An unknown ``.npy`` version, a dtype of another kind or with fields, a declared size
        over the limits, or data shorter or longer than the header declares.
    KeyError, zipfile.BadZipFile, OSError, ValueError, EOFError
        A missing member or a corrupt zip / header (callers turn these into ``error``).
    """
    if max_bytes is None:
        max_bytes = 16 * max_elements
    fmt = np.lib.format
    with z.open(f"{key}.npy") as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:
            raise error(f"{path}: '{key}' has an unknown .npy version {version}")
        n = math.prod(shape)  # Python ints: (2**32, 2**32) does not wrap to 0
        nbytes = n * dtype.itemsize
        if dtype.kind not in kinds or dtype.fields is not None or any(d < 0 for d in shape) \
                or n > max_elements or nbytes > max_bytes:
            raise error(f"{path}: '{key}' declares {dtype} {shape}; "
                        f"{rule or f'at most {max_elements} elements of kind {kinds}'}")
        data = fh.read(nbytes + 1)
    if len(data) != nbytes:
        raise error(f"{path}: '{key}' holds {len(data)} bytes, its header declares {nbytes}")
    a = np.frombuffer(data, dtype=dtype)
    return a.reshape(shape, order="F" if fortran else "C")


__all__ = ["read_npz_member"]
