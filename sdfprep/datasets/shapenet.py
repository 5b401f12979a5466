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

import io
import logging
import os
import pickle
import re

import numpy as np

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

_SAFE_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


def model_dir(shapenet_root: str, class_id: str, model_id: str) -> str:
    """``<shapenet_root>/<class_id>/<model_id>/models`` after checking both ids are plain names.

    Raises
    ------
    DatasetError
        An id that is empty, ``.``/``..`` or contains a path separator.
    """
    for what, value in (("class_id", class_id), ("model id", model_id)):
        if not isinstance(value, str) or not _SAFE_NAME.match(value) or value in (".", ".."):
            raise DatasetError(f"ShapeNet {what} {value!r} is not a plain directory name")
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
def parse_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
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

    Returns
    -------
    vertices : (V, 3) float64, the file's unit and frame
    faces : (F, 3) int64

    Raises
    ------
    DatasetError
        Missing/unreadable file or a line that does not parse (message names the line).
    MeshError
        No triangles, an index of 0 or out of range, NaN/inf vertices, degenerate mesh.

    A file that does not fit in memory is a DatasetError too (the parser holds ~100 bytes of
    Python objects per number; an OBJ declares no size that could be checked first).
    """
    try:
        return _parse_obj(path)
    except MemoryError:
        raise DatasetError(f"OBJ {path} is too large to parse in memory") from None


def _parse_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    raw = read_bytes(path)
    text = raw.decode("utf-8", errors="replace")
    verts: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    n_short = 0
    n_groups = 0
    bad_index = None
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line or line[0] not in "vfog":
            continue
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        try:
            if key == "v":
                if len(parts) < 4:
                    raise ValueError("a vertex needs 3 coordinates")
                verts.append([float(parts[1]), float(parts[2]), float(parts[3])])
            elif key == "f":
                nv = len(verts)
                idx = []
                for tok in parts[1:]:
                    i = int(tok.split("/", 1)[0])
                    if i > 0:
                        i -= 1
                    elif i < 0:
                        i += nv
                    else:
                        i = -1
                    if (i < 0 or i >= nv) and bad_index is None:
                        bad_index = (lineno, tok, nv)
                    idx.append(i)
                n = len(idx)
                if n < 3:
                    n_short += 1
                elif n == 3:
                    faces.append((idx[0], idx[1], idx[2]))
                elif n == 4:
                    faces.append((idx[0], idx[1], idx[2]))
                    faces.append((idx[2], idx[3], idx[0]))
                else:
                    faces.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, n - 1))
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
    v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    logger.debug("parsed %s: %d vertices, %d triangles, %d o/g lines",
                 path, len(v), len(f), n_groups)
    return as_mesh_arrays(v, f, str(path))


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


__all__ = ["OBMAN_SYNSETS", "model_dir", "restricted_load", "parse_obj", "read_model_cache",
           "load_shapenet_model"]
