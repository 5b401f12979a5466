"""Loading MANO model files without chumpy.

The official ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` are Python-2 pickles whose
``shapedirs`` is a chumpy object (``chumpy.reordering.Select`` over a ``chumpy.ch.Ch``);
chumpy does not import on numpy >= 1.24 / Python 3.11. :func:`load_mano` reads them with
a restricted unpickler: chumpy (and scipy.sparse) classes are replaced by inert stubs that
only keep their pickled state, and every other global outside a short allow-list
(numpy array reconstruction, builtins containers) is refused, so a model file cannot run
code. It also reads cleaned pickles (plain arrays, e.g. from smplx's ``clean_ch.py``) and
the ``.npz`` written by :func:`convert_mano`.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np

from .._files import atomic_write
from .._npz import read_npz_member
from .._pickle import RestrictedUnpickler, short_repr
from ..errors import ModelFileError
from .constants import (
    KINTREE_ROOT,
    NUM_BETAS,
    NUM_FACES,
    NUM_JOINTS,
    NUM_PCA_COMPS,
    NUM_VERTS,
    PARENTS,
    REQUIRED_KEYS,
    TIP_VERTEX_IDS,
)

logger = logging.getLogger(__name__)

#: Format tag stored in the npz written by :func:`convert_mano`.
NPZ_FORMAT = "sdfprep-mano-1"
#: Bytes a MANO model file (pkl or npz) may have. The official ``MANO_RIGHT.pkl`` /
#: ``MANO_LEFT.pkl`` are ~3.8 MB and :func:`convert_mano`'s npz ~3 MB; 16x headroom. The
#: whole file is read into memory, so a larger one is refused before it is read.
MANO_MAX_FILE_BYTES = 64 << 20
#: Elements of MANO's largest array, ``posedirs`` (778 x 3 x 135 = 315,090). No array a MANO
#: file declares may be larger: a scipy sparse matrix's dense shape is checked against it
#: before ``toarray()`` allocates it (a 100-byte state can declare (10**6, 10**6), 7 TiB), and
#: so is every member of an npz before it is read.
MANO_MAX_ELEMENTS = NUM_VERTS * 3 * 9 * (NUM_JOINTS - 1)
#: The members :func:`convert_mano` writes (only these are read from an npz).
_NPZ_KEYS = ("format", "side", "v_template", "faces", "J_regressor", "weights", "parents",
             "posedirs", "shapedirs", "hands_components", "hands_mean")
_FILE_NAMES = {"right": "MANO_RIGHT", "left": "MANO_LEFT"}


@dataclasses.dataclass(frozen=True, eq=False)
class ManoModel:
    """A MANO hand model as plain, read-only numpy arrays (float64, metres).

    Attributes
    ----------
    v_template : (778, 3) float64
        Rest-pose vertices, metres, MANO frame (right hand: fingers along -x).
    faces : (1538, 3) int64
        Triangles of the open mesh (one 16-vertex hole at the wrist).
    J_regressor : (16, 778) float64
        Dense joint regressor; rows sum to 1.
    weights : (778, 16) float64
        Linear-blend-skinning weights; rows sum to 1.
    parents : (16,) int64
        Parent of each native joint, -1 for the wrist.
    posedirs : (778, 3, 135) float64
        Pose blend shapes, metres per unit of ``(R_j - I)`` for joints 1..15.
    shapedirs : (778, 3, 10) float64
        Shape blend shapes, metres per unit beta.
    hands_components : (45, 45) float64
        PCA articulation basis, one component per row (axis-angle, radians).
    hands_mean : (45,) float64
        Mean articulation (axis-angle, radians), added unless ``flat_hand_mean``.
    side : {"right", "left"}
    source : str
        The file the model was read from.
    """

    v_template: np.ndarray
    faces: np.ndarray
    J_regressor: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    posedirs: np.ndarray
    shapedirs: np.ndarray
    hands_components: np.ndarray
    hands_mean: np.ndarray
    side: str
    source: str

    @property
    def tip_vertex_ids(self) -> tuple[int, ...]:
        """Fingertip vertex ids (thumb, index, middle, ring, pinky) for this side."""
        return TIP_VERTEX_IDS[self.side]

    @property
    def rest_joints(self) -> np.ndarray:
        """(16, 3) float64: native joints of the template, metres."""
        return self.J_regressor @ self.v_template


# ----------------------------------------------------------------------------- unpickling
class _StateStub:
    """Stand-in for a pickled object of a class we do not import: keeps its state."""

    _pickled_as = "?"

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        self._state = state

    @property
    def state(self):
        st = getattr(self, "_state", None)
        if isinstance(st, tuple) and len(st) == 2 and isinstance(st[1], dict):
            st = st[1]  # (dict_state, slots_state) form
        return st if isinstance(st, dict) else {}


def _stub_class(module: str, name: str):
    return type(f"Stub_{name}", (_StateStub,), {"_pickled_as": f"{module}.{name}"})


_CHUMPY_CH = _stub_class("chumpy.ch", "Ch")
_CHUMPY_SELECT = _stub_class("chumpy.reordering", "Select")
_SPARSE_STUBS = {}
for _fmt in ("csc", "csr"):
    _cls = _stub_class("scipy.sparse", f"{_fmt}_matrix")
    for _mod in (f"scipy.sparse.{_fmt}", f"scipy.sparse._{_fmt}", "scipy.sparse"):
        _SPARSE_STUBS[(_mod, f"{_fmt}_matrix")] = _cls
        _SPARSE_STUBS[(_mod, f"{_fmt}_array")] = _cls


class _RestrictedUnpickler(RestrictedUnpickler):
    refused = "is not allowed in a MANO model file"
    build_types = (_StateStub,)

    def resolve_extra(self, module, name):
        if module == "chumpy.ch" and name == "Ch":
            return _CHUMPY_CH
        if module == "chumpy.reordering" and name == "Select":
            return _CHUMPY_SELECT
        if module.split(".")[0] == "chumpy":
            return _stub_class(module, name)  # reported as unsupported when used
        return _SPARSE_STUBS.get((module, name))


def _value(obj, path: Path, key: str):
    """Turn stubs into numpy arrays (chumpy Ch/Select, scipy sparse)."""
    if isinstance(obj, _StateStub):
        cls = type(obj)
        st = obj.state
        if cls is _CHUMPY_CH:
            if "x" not in st:
                raise ModelFileError(f"{path}: '{key}' is a chumpy Ch without 'x'")
            return np.asarray(_value(st["x"], path, key))
        if cls is _CHUMPY_SELECT:
            try:
                a = np.asarray(_value(st["a"], path, key))
                idxs = np.asarray(st["idxs"], dtype=np.int64)
                shape = tuple(int(s) for s in st["preferred_shape"])
            except KeyError as exc:
                raise ModelFileError(f"{path}: '{key}' is a chumpy Select without "
                                     f"{short_repr(exc.args[0])}") from None
            except (TypeError, ValueError, OverflowError) as exc:
                raise ModelFileError(f"{path}: '{key}': chumpy Select with malformed idxs or "
                                     f"preferred_shape ({exc})") from None
            try:
                return a.ravel()[idxs].reshape(shape)
            except (IndexError, ValueError) as exc:
                raise ModelFileError(f"{path}: '{key}': chumpy Select does not fit its "
                                     f"array ({exc})") from None
        if cls in _SPARSE_STUBS.values():
            import scipy.sparse as sp

            try:
                shape = tuple(int(s) for s in st.get("_shape", st.get("shape")))
            except (TypeError, ValueError, OverflowError) as exc:
                raise ModelFileError(f"{path}: '{key}': sparse matrix without a valid shape "
                                     f"({exc})") from None
            if len(shape) != 2 or min(shape) < 0 or shape[0] * shape[1] > MANO_MAX_ELEMENTS:
                raise ModelFileError(
                    f"{path}: '{key}': sparse matrix of dense shape {short_repr(shape)}; a "
                    f"MANO array has at most {MANO_MAX_ELEMENTS} elements (posedirs)")
            try:
                fmt = cls._pickled_as.rsplit(".", 1)[1][:3]
                make = sp.csc_matrix if fmt == "csc" else sp.csr_matrix
                m = make((np.asarray(st["data"]), np.asarray(st["indices"]),
                          np.asarray(st["indptr"])), shape=shape)
                return m.toarray()
            except (KeyError, TypeError, ValueError, OverflowError) as exc:
                raise ModelFileError(f"{path}: '{key}': unreadable sparse matrix "
                                     f"({exc})") from None
        raise ModelFileError(f"{path}: '{key}' is an unsupported pickled object "
                             f"({cls._pickled_as})")
    if hasattr(obj, "toarray") and callable(obj.toarray):  # a real scipy.sparse object
        return np.asarray(obj.toarray())
    return obj


def _read_file(path: Path) -> bytes:
    """The bytes of a MANO model file, at most :data:`MANO_MAX_FILE_BYTES`."""
    try:
        size = path.stat().st_size
        if size > MANO_MAX_FILE_BYTES:
            raise ModelFileError(f"{path}: {size} bytes; a MANO model file has at most "
                                 f"{MANO_MAX_FILE_BYTES} (the official files are ~4 MB)")
        with open(path, "rb") as fh:  # read(n) allocates n bytes first: n from the size
            data = fh.read(size + 1)
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read MANO model file ({exc.strerror})") from None
    if len(data) > size:
        raise ModelFileError(f"{path}: grew while it was read; not a stable MANO model file")
    return data


def _read_pickle(path: Path) -> dict:
    data = _read_file(path)
    try:
        obj = _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except pickle.UnpicklingError as exc:
        raise ModelFileError(f"{path}: not a readable MANO pickle ({exc})") from None
    except Exception as exc:  # the pure-Python unpickler raises many types on corrupt input:
        # EOFError, struct.error (a truncated BININT: found by tests/hostile/test_fuzz.py),
        # KeyError (a memo index), IndexError (stack underflow), MemoryError, ...
        raise ModelFileError(f"{path}: truncated or corrupt MANO pickle "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(obj, dict):
        raise ModelFileError(f"{path}: expected a pickled dict, found {type(obj).__name__}")
    return obj


def _read_npz(path: Path) -> dict:
    """The members of :data:`_NPZ_KEYS`, each checked against :data:`MANO_MAX_ELEMENTS`
    before it is read (``np.load`` allocates a declared shape first)."""
    data = _read_file(path)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = {n[:-4] for n in z.namelist() if n.endswith(".npy")}
            d = {k: read_npz_member(z, k, path, max_elements=MANO_MAX_ELEMENTS,
                                    max_bytes=8 * MANO_MAX_ELEMENTS, kinds="biufU",
                                    error=ModelFileError,
                                    rule=f"a MANO array has at most {MANO_MAX_ELEMENTS} "
                                         "numeric elements (posedirs)")
                 for k in _NPZ_KEYS if k in names}
    except ModelFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise ModelFileError(f"{path}: truncated or corrupt npz ({exc})") from None
    if str(d.get("format", "")) != NPZ_FORMAT:
        raise ModelFileError(f"{path}: not an sdfprep MANO npz (format tag "
                             f"{short_repr(str(d.get('format', 'missing')))}, expected "
                             f"{NPZ_FORMAT!r})")
    missing = [k for k in _NPZ_KEYS if k not in d]
    if missing:
        raise ModelFileError(f"{path}: sdfprep MANO npz lacks {', '.join(missing)}")
    d["f"] = d.pop("faces")
    d["kintree_table"] = np.stack([d.pop("parents"), np.arange(NUM_JOINTS)])
    return d


def _check(name, arr, shape, path, integer=False):
    try:
        a = np.asarray(arr)
    except Exception as exc:  # pragma: no cover - exotic objects
        raise ModelFileError(f"{path}: '{name}' is not an array ({exc})") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number)):
        raise ModelFileError(f"{path}: '{name}' has non-numeric dtype {a.dtype}")
    if a.shape != shape:
        raise ModelFileError(f"{path}: '{name}' has shape {a.shape}, expected {shape}")
    if integer:
        if not np.issubdtype(a.dtype, np.integer):
            raise ModelFileError(f"{path}: '{name}' must be integer, has dtype {a.dtype}")
        return a.astype(np.int64)
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ModelFileError(f"{path}: '{name}' contains NaN or inf")
    return a


def _detect_side(v_template, J_regressor) -> str | None:
    """'right' when the fingers point along -x from the wrist (MANO's right-hand frame).

    Uses the wrist joint minus the mean of the four finger MCP joints; under the mirror
    x -> -x that relates MANO's left and right files this flips sign. None if ambiguous.
    """
    j = J_regressor @ v_template
    d = j[0, 0] - j[[1, 4, 7, 10], 0].mean()
    if abs(d) < 1e-3:
        return None
    return "right" if d > 0 else "left"


def _side_from_name(path: Path) -> str | None:
    stem = path.name.upper()
    if "RIGHT" in stem and "LEFT" not in stem:
        return "right"
    if "LEFT" in stem and "RIGHT" not in stem:
        return "left"
    return None


def model_from_dict(d: dict, source="<dict>", side: str | None = None) -> ManoModel:
    """Validate a MANO dict (real, cleaned or synthetic) and build a :class:`ManoModel`.

    Parameters
    ----------
    d : dict
        Keys as in the real file (``v_template``, ``f``, ``J_regressor``, ``weights``,
        ``kintree_table``, ``posedirs``, ``shapedirs``, ``hands_components``,
        ``hands_mean``); values may be arrays, scipy sparse matrices or unpickling stubs.
    source : str or Path
        Named in every error message.
    side : {"right", "left"}, optional
        Requested side; a model of the other hand raises :class:`ModelFileError`.

    Raises
    ------
    ModelFileError
        Naming `source`, for anything the values do not allow (also numpy's own TypeError,
        ValueError, ... on a ragged or non-numeric value, and MemoryError).
    """
    try:
        return _model_from_dict(d, source, side)
    except ModelFileError:
        raise
    except MemoryError:
        raise ModelFileError(f"{source}: not enough memory for the arrays this MANO file "
                             "declares") from None
    except (TypeError, ValueError, IndexError, KeyError, AttributeError, OverflowError) as exc:
        raise ModelFileError(f"{source}: malformed MANO data ({type(exc).__name__}: "
                             f"{str(exc)[:200]})") from None


def _model_from_dict(d: dict, path, side: str | None) -> ManoModel:
    missing = [k for k in REQUIRED_KEYS if k not in d]
    if missing:
        raise ModelFileError(f"{path}: missing MANO key(s) {missing} "
                             f"(found {sorted(map(str, d))})")
    vals = {k: _value(d[k], path, k) for k in REQUIRED_KEYS}
    v_template = _check("v_template", vals["v_template"], (NUM_VERTS, 3), path)
    faces = _check("f", vals["f"], (NUM_FACES, 3), path, integer=True)
    if faces.min() < 0 or faces.max() >= NUM_VERTS:
        raise ModelFileError(f"{path}: 'f' indexes vertices outside 0..{NUM_VERTS - 1}")
    jreg = _check("J_regressor", vals["J_regressor"], (NUM_JOINTS, NUM_VERTS), path)
    weights = _check("weights", vals["weights"], (NUM_VERTS, NUM_JOINTS), path)
    kintree = _check("kintree_table", vals["kintree_table"], (2, NUM_JOINTS), path, integer=True)
    parents = kintree[0].copy()
    parents[(parents == KINTREE_ROOT) | (parents == -1)] = -1
    if not np.array_equal(parents, PARENTS):
        raise ModelFileError(f"{path}: kintree_table parents {parents.tolist()} are not "
                             f"MANO's {PARENTS.tolist()}")
    posedirs = _check("posedirs", vals["posedirs"], (NUM_VERTS, 3, 9 * (NUM_JOINTS - 1)), path)
    sd = np.asarray(vals["shapedirs"])
    if sd.ndim != 3 or sd.shape[:2] != (NUM_VERTS, 3) or sd.shape[2] < NUM_BETAS:
        raise ModelFileError(f"{path}: 'shapedirs' has shape {sd.shape}, expected "
                             f"({NUM_VERTS}, 3, {NUM_BETAS})")
    if sd.shape[2] != NUM_BETAS:
        # cleaned files keep 10; more usually means chumpy's stored array was taken raw
        logger.warning("%s: shapedirs has %d components; using the first %d",
                       path, sd.shape[2], NUM_BETAS)
    shapedirs = _check("shapedirs", sd[:, :, :NUM_BETAS], (NUM_VERTS, 3, NUM_BETAS), path)
    comps = _check("hands_components", vals["hands_components"],
                   (NUM_PCA_COMPS, NUM_PCA_COMPS), path)
    mean = _check("hands_mean", np.ravel(vals["hands_mean"]), (NUM_PCA_COMPS,), path)
    for name, arr in (("J_regressor", jreg), ("weights", weights)):
        if not np.allclose(arr.sum(axis=1), 1.0, atol=1e-4):
            raise ModelFileError(f"{path}: rows of '{name}' do not sum to 1")
    found = _detect_side(v_template, jreg)
    if found is None:
        found = _side_from_name(Path(str(path)))
    if found is None:
        raise ModelFileError(f"{path}: cannot tell whether this is a right or a left hand")
    named = _side_from_name(Path(str(path)))
    if named is not None and named != found:
        raise ModelFileError(f"{path}: file name says {named} hand but the geometry is a "
                             f"{found} hand (fingers along {'-' if found == 'right' else '+'}x)")
    if side is not None and side != found:
        raise ModelFileError(f"{path}: contains a {found} hand model but side={side!r} was "
                             "requested")
    arrays = dict(v_template=v_template, faces=faces, J_regressor=jreg, weights=weights,
                  parents=parents, posedirs=posedirs, shapedirs=shapedirs,
                  hands_components=comps, hands_mean=mean)
    for a in arrays.values():
        a.setflags(write=False)
    return ManoModel(**arrays, side=found, source=str(path))


def _resolve(path, side: str) -> Path:
    p = Path(os.fspath(path)).expanduser()
    if p.is_dir():
        for ext in (".pkl", ".npz"):
            cand = p / (_FILE_NAMES[side] + ext)
            if cand.is_file():
                return cand
        raise ModelFileError(f"{p}: folder has no {_FILE_NAMES[side]}.pkl or "
                             f"{_FILE_NAMES[side]}.npz (needed for side={side!r})")
    if not p.exists():
        raise ModelFileError(f"{p}: MANO model file does not exist")
    return p


def load_mano(path, side: str = "right") -> ManoModel:
    """Read a MANO model without chumpy.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.pkl`` (official chumpy-format file, or a cleaned one with plain arrays), an
        ``.npz`` written by :func:`convert_mano`, or a folder holding ``MANO_RIGHT.pkl`` /
        ``MANO_LEFT.pkl`` (or the ``.npz`` equivalents).
    side : {"right", "left"}
        The hand wanted; checked against the model's geometry (and the file name).

    Returns
    -------
    ManoModel

    Raises
    ------
    ModelFileError
        Naming the file: missing file, truncated/corrupt data, a global outside the
        allow-list, missing keys, wrong shapes/dtypes, rows not summing to one, a model of
        the other hand.
    """
    if side not in _FILE_NAMES:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    p = _resolve(path, side)
    if p.suffix.lower() == ".npz" or zipfile.is_zipfile(p):
        d = _read_npz(p)
    else:
        d = _read_pickle(p)
    model = model_from_dict(d, source=p, side=side)
    logger.debug("loaded MANO %s model from %s", model.side, p)
    return model


def convert_mano(src, dst, side: str | None = None) -> Path:
    """Convert a MANO file once into a plain, pickle-free ``.npz``.

    Parameters
    ----------
    src : str or os.PathLike
        Anything :func:`load_mano` reads (a folder needs `side`).
    dst : str or os.PathLike
        Output ``.npz`` path (written atomically; parent folders created). If it is an
        existing folder, ``MANO_RIGHT.npz`` / ``MANO_LEFT.npz`` is written inside it.
    side : {"right", "left"}, optional
        Default: taken from the file name, else from the geometry.

    Returns
    -------
    Path
        The written file. Arrays: ``v_template``, ``faces`` (int64), ``J_regressor``
        (dense), ``weights``, ``parents`` (-1 root), ``posedirs``, ``shapedirs`` (10),
        ``hands_components``, ``hands_mean``, plus ``side`` and ``format`` strings.
        The npz holds licensed MANO data: keep it out of repositories, like the pkl.
    """
    srcp = Path(os.fspath(src))
    if side is None:
        side = _side_from_name(srcp)
    if side is None:
        if srcp.is_dir():
            raise ModelFileError(f"{srcp}: a folder needs side='right' or side='left'")
        d = _read_npz(srcp) if zipfile.is_zipfile(srcp) else _read_pickle(srcp)
        model = model_from_dict(d, source=srcp)
    else:
        model = load_mano(srcp, side)
    dstp = Path(os.fspath(dst))
    if dstp.is_dir():
        dstp = dstp / f"{_FILE_NAMES[model.side]}.npz"
    dstp.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, format=np.array(NPZ_FORMAT), side=np.array(model.side),
             v_template=model.v_template, faces=model.faces,
             J_regressor=model.J_regressor, weights=model.weights,
             parents=model.parents, posedirs=model.posedirs, shapedirs=model.shapedirs,
             hands_components=model.hands_components, hands_mean=model.hands_mean)
    atomic_write(dstp, buf.getvalue())
    logger.info("converted MANO %s model %s -> %s", model.side, srcp, dstp)
    return dstp


__all__ = ["ManoModel", "load_mano", "convert_mano", "model_from_dict", "NPZ_FORMAT"]
