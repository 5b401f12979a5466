"""ShapeNetCore.v2 object models as ObMan uses them: paths, the OBJ parser and the pkl cache.

Layout: ``<shapenet_root>/<synset>/<model>/models/model_normalized.obj``, optionally with the
``model_normalized.pkl`` cache (``{'vertices': float32 (V, 3), 'faces': int (F, 3)}``) that
ObMan's ``shapenet_cache.py`` writes next to it. Model-frame coordinates are the file's
(ShapeNet normalises every model to a unit-diagonal bounding box around the origin; unitless
until ObMan's ``affine_transform`` scales them to metres).

Error rule: a file that is missing or cannot be parsed (bad pickle, non-numeric OBJ token)
raises :class:`~sdfprep.errors.DatasetError`; a parsed mesh that is unusable (no triangles,
face index out of range, NaN/inf vertices, all triangles degenerate) raises
:class:`~sdfprep.errors.MeshError`. Messages start with the file path.
"""

from __future__ import annotations

import array
import io
import itertools
import logging
import os
import pickle
import re
from collections.abc import Iterable, Iterator

import numpy as np

from .._files import plain_name
from .._pickle import RestrictedUnpickler
from ..errors import DatasetError, MeshError
from ..geometry.mesh import as_mesh_arrays

logger = logging.getLogger(__name__)

#: The 9 ShapeNetCore.v2 synsets ObMan's grasps use (assets/shapenet_select.csv).
OBMAN_SYNSETS = {
    "mug": "03797390",
    "bottle": "02876657",
    "bowl": "02880940",
    "can": "02946921",
    "jar": "03593526",
    "knife": "03624134",
    "cellphone": "02992529",
    "camera": "02942699",
    "remote": "04074963",
}

def model_dir(shapenet_root: str, class_id: str, model_id: str) -> str:
    """``<shapenet_root>/<class_id>/<model_id>/models`` after checking both ids are plain names.

    Raises
    ------
    DatasetError
        An id that is empty, ``.``/``..`` or contains a path separator.
    """
    for what, value in (("class_id", class_id), ("model id", model_id)):
        plain_name(value, f"ShapeNet {what}", DatasetError)
    return os.path.join(shapenet_root, class_id, model_id, "models")


# ------------------------------------------------------------------ file access
def read_bytes(path: str, kind: str = "file") -> bytes:
    """The bytes of ``path``; a missing or unreadable file is a DatasetError naming the file
    (callers add which sample with :func:`~sdfprep.errors.error_context`)."""
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise DatasetError(f"{kind} not found: {path}") from None
    except MemoryError:
        raise DatasetError(f"{kind} {path} is too large to read into memory") from None
    except OSError as exc:
        raise DatasetError(f"cannot read {kind} {path} ({exc})") from exc


# ------------------------------------------------------------------ restricted unpickling
def restricted_load(path: str):
    """Unpickle ``path`` allowing only numpy arrays/scalars and builtin containers.

    Raises
    ------
    DatasetError
        Missing file, truncated/corrupt pickle or a disallowed global; the message names
        the file.
    """
    data = read_bytes(path)
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except pickle.UnpicklingError as exc:
        raise DatasetError(f"refused or corrupt pickle {path} ({exc})") from exc
    except Exception as exc:  # pickle raises many types on corrupt input (EOF, struct, ...)
        raise DatasetError(
            f"truncated or corrupt pickle {path} ({type(exc).__name__}: {exc})") from exc


# ------------------------------------------------------------------ OBJ
#: Largest OBJ file parsed, bytes (``parse_obj(max_bytes=)``). ShapeNetCore.v2's largest
#: ``model_normalized.obj`` files are ~100-200 MB and YCB's meshes a few MB; the parser holds
#: a few times the file at most (the module's tests measure it), so this bounds it to a few
#: GB, and an OBJ declares no size that could be checked instead.
OBJ_MAX_BYTES = 512 << 20
#: Bytes read at a time: the parser holds one block's lines as Python strings, the mesh read
#: so far as flat arrays.
_OBJ_BLOCK_BYTES = 1 << 16
#: Characters from which a line is tokenised one token at a time (``str.split`` would hold
#: ~60 bytes of Python objects per 2-byte token of a one-line polygon).
_OBJ_LONG_LINE = 4096
_OBJ_TOKEN = re.compile(r"\S+")


def parse_obj(path: str, max_bytes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Parse a Wavefront OBJ into one triangle mesh (all ``o``/``g`` groups concatenated).

    * ``v x y z [w | r g b]``: the first three numbers are kept, in file order (vertex ``i``
      of the result is the file's ``i``-th ``v`` line; unreferenced vertices are kept).
    * ``f`` tokens ``i``, ``i/t``, ``i//n``, ``i/t/n``: only the position index is used;
      1-based, negative indices are relative to the vertices read so far.
    * Triangles as they are; quads split as (0, 1, 2), (2, 3, 0); larger polygons as a fan
      (0, k, k + 1). Faces with fewer than 3 vertices, ``vt``, ``vn``, ``l``, ``mtllib``,
      ``usemtl``, ``s``, ``o`` and ``g`` lines do not add triangles.
    * Faces are int64 (never narrowed: ObMan's reader casts to int16, which wraps above
      32,767 vertices).

    The file is read in blocks of lines and the mesh accumulated in flat arrays, so memory
    is a small multiple of the file (the result's 24 bytes per vertex and per triangle, and
    one block): at most ~4x for a file of minimal triangles, ~13x for one polygon of
    minimal tokens (whose fan is 24 bytes of result per 2-byte token).

    Parameters
    ----------
    path : str
    max_bytes : int, optional
        Largest file parsed (default :data:`OBJ_MAX_BYTES`, read when called).

    Returns
    -------
    vertices : (V, 3) float64, the file's unit and frame
    faces : (F, 3) int64

    Raises
    ------
    DatasetError
        Missing/unreadable file, larger than ``max_bytes``, or a line that does not parse
        (message names the line).
    MeshError
        No triangles, an index of 0 or out of range, NaN/inf vertices, degenerate mesh.

    Running out of memory anyway is a DatasetError naming the file.
    """
    try:
        return _parse_obj(path, OBJ_MAX_BYTES if max_bytes is None else max_bytes)
    except MemoryError:
        raise DatasetError(f"OBJ {path} is too large to parse in memory") from None


def _obj_line_blocks(path: str, max_bytes: int) -> Iterator[list[str]]:
    """The file's lines (``str.splitlines`` of its UTF-8 text, errors replaced), a block of
    about :data:`_OBJ_BLOCK_BYTES` at a time; DatasetError naming the file when it is
    missing, unreadable or larger than ``max_bytes``."""
    def too_large(size):
        return DatasetError(f"OBJ {path} is {size} bytes, larger than the {max_bytes} an OBJ "
                            "may have (parse_obj max_bytes)")

    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > max_bytes:
                raise too_large(size)
            pending: list[bytes] = []  # read, not yet cut (a line longer than a block)
            total = 0
            while True:
                data = fh.read(_OBJ_BLOCK_BYTES)
                total += len(data)
                if total > max_bytes:  # a file that grew, or one without a size (a FIFO)
                    raise too_large(f"more than {total}")
                if not data:
                    if pending:
                        yield b"".join(pending).decode("utf-8", errors="replace").splitlines()
                    return
                # cut after the last \n, or after a \r known not to start a \r\n: every
                # line break splitlines knows is then whole on one side of the cut (neither
                # byte occurs inside a UTF-8 sequence)
                cut = max(data.rfind(b"\n"), data.rfind(b"\r", 0, len(data) - 1))
                if cut < 0:
                    pending.append(data)
                    continue
                if data[cut] == 0x0D and data[cut + 1] == 0x0A:
                    cut += 1
                pending.append(data[:cut + 1])
                block = b"".join(pending)
                pending = [data[cut + 1:]] if cut + 1 < len(data) else []
                del data
                lines = block.decode("utf-8", errors="replace").splitlines()
                del block
                yield lines
    except FileNotFoundError:
        raise DatasetError(f"file not found: {path}") from None
    except OSError as exc:
        raise DatasetError(f"cannot read file {path} ({exc})") from exc


def _parse_obj(path: str, max_bytes: int) -> tuple[np.ndarray, np.ndarray]:
    verts = array.array("d")  # x, y, z of each vertex in turn
    faces = array.array("q")  # 3 indices of each triangle in turn
    nv = 0
    n_short = 0
    n_groups = 0
    bad_index = None
    lineno = 0
    for lines in _obj_line_blocks(path, max_bytes):
        for line in lines:
            lineno += 1
            if not line or line[0] not in "vfog":
                continue
            long_line = len(line) > _OBJ_LONG_LINE
            if long_line:  # its first four tokens, the rest left in the line for "f"
                tokens = _OBJ_TOKEN.finditer(line)
                parts = [m.group() for m in itertools.islice(tokens, 4)]
            else:
                parts = line.split()
            if not parts:
                continue
            key = parts[0]
            try:
                if key == "v":
                    if len(parts) < 4:
                        raise ValueError("a vertex needs 3 coordinates")
                    verts.extend((float(parts[1]), float(parts[2]), float(parts[3])))
                    nv += 1
                elif key == "f":
                    rest = (itertools.chain(parts[1:], (m.group() for m in tokens))
                            if long_line else parts[1:])
                    n, bad = _add_polygon(faces, rest, nv)
                    if bad is not None and bad_index is None:
                        bad_index = (lineno, bad, nv)
                    n_short += n < 3
                elif key in ("o", "g"):
                    n_groups += 1
            except ValueError as exc:
                raise DatasetError(
                    f"corrupt OBJ {path}, line {lineno} {line[:60]!r} ({exc})"
                ) from None
    if bad_index is not None:
        lineno, tok, nv = bad_index
        raise MeshError(
            f"{path}: face index {tok!r} on line {lineno} is out of range "
            f"({nv} vertices defined before it)"
        )
    if n_short:
        logger.debug("%s: skipped %d faces with fewer than 3 vertices", path, n_short)
    v = np.frombuffer(verts, dtype=np.float64).reshape(-1, 3)
    f = np.frombuffer(faces, dtype=np.int64).reshape(-1, 3)
    logger.debug("parsed %s: %d vertices, %d triangles, %d o/g lines",
                 path, len(v), len(f), n_groups)
    return as_mesh_arrays(v, f, str(path))


def _add_polygon(faces: array.array, tokens: Iterable[str], nv: int) -> tuple[int, str | None]:
    """Append the triangles of one face line's ``tokens`` to ``faces`` as they are read (a
    one-line polygon is never held as a list): a triangle as it is, a quad as (0, 1, 2),
    (2, 3, 0), a larger polygon as a fan about its first vertex; OBJ indices from 1,
    negative ones counted back from the last vertex read, 0 out of range.

    Returns
    -------
    n : int
        Vertices of the polygon.
    bad : str or None
        Its first token whose index is out of range.
    """
    bad = None
    head: list[int] = []
    n = i0 = prev = 0
    for tok in tokens:
        i = int(tok.split("/", 1)[0])
        if i > 0:
            i -= 1
        elif i < 0:
            i += nv
        else:
            i = -1
        if (i < 0 or i >= nv) and bad is None:
            bad = tok
        n += 1
        if n < 5:
            head.append(i)
            continue
        if n == 5:  # now known to be a fan (a quad is split differently)
            i0 = head[0]
            faces.extend((i0, head[1], head[2], i0, head[2], head[3]))
            prev = head[3]
        faces.extend((i0, prev, i))
        prev = i
    if n == 3:
        faces.extend(head)
    elif n == 4:
        faces.extend((head[0], head[1], head[2], head[2], head[3], head[0]))
    return n, bad


def read_model_cache(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Read ObMan's ``model_normalized.pkl`` cache (restricted unpickling).

    Returns
    -------
    vertices : (V, 3) float64 (stored as float32)
    faces : (F, 3) int64

    Raises
    ------
    DatasetError
        Corrupt pickle, disallowed global, not a dict with 'vertices' and 'faces'.
    MeshError
        Wrong shapes, non-integer faces, out-of-range indices, NaN vertices.
    """
    d = restricted_load(path)
    if not isinstance(d, dict) or "vertices" not in d or "faces" not in d:
        raise DatasetError(f"{path}: expected a dict with 'vertices' and 'faces'")
    try:
        v = np.asarray(d["vertices"])
        f = np.asarray(d["faces"])
    except Exception as exc:  # e.g. ragged lists
        raise DatasetError(f"{path}: 'vertices'/'faces' are not arrays ({exc})") from exc
    if v.dtype.kind not in "fiu":
        raise MeshError(f"{path}: vertices have dtype {v.dtype}")
    return as_mesh_arrays(v, f, str(path))


def load_shapenet_model(shapenet_root: str, class_id: str, model_id: str,
                        prefer_cache: bool = True) -> tuple[np.ndarray, np.ndarray, str]:
    """Load one ShapeNet model: the pkl cache when present (and preferred), else the OBJ.

    Returns
    -------
    vertices : (V, 3) float64, model frame (unit-diagonal box around the origin)
    faces : (F, 3) int64
    path : str, the file actually read

    Raises
    ------
    DatasetError
        Neither file exists, or the file read is corrupt.
    MeshError
        The mesh is unusable.
    """
    folder = model_dir(shapenet_root, class_id, model_id)
    pkl = os.path.join(folder, "model_normalized.pkl")
    obj = os.path.join(folder, "model_normalized.obj")
    if prefer_cache and os.path.isfile(pkl):
        v, f = read_model_cache(pkl)
        return v, f, pkl
    if not os.path.isfile(obj):
        raise DatasetError(f"ShapeNet model {class_id}/{model_id} not found: {obj} "
                           f"(nor {pkl})")
    v, f = parse_obj(obj)
    return v, f, obj


__all__ = ["OBMAN_SYNSETS", "OBJ_MAX_BYTES", "model_dir", "restricted_load", "parse_obj",
           "read_model_cache", "load_shapenet_model"]
