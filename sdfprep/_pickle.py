"""Restricted unpickling shared by every reader of pickled dataset and model files.

ObMan's meta files, ShapeNet's ``model_normalized.pkl`` caches and MANO's model files are
pickles. Loading them with plain ``pickle.load`` would execute whatever a (corrupt or
malicious) file references; :class:`RestrictedUnpickler` resolves only numpy's array, dtype and
scalar reconstruction and builtin containers, and refuses every other global. Readers extend it
with stubs for the few foreign classes their files contain (MANO: chumpy, scipy.sparse).

Allowed globals can still be steered by their arguments, so three of them are wrapped:

* ``numpy.dtype``: only numeric, boolean and fixed-size string dtypes, and a BUILD step may
  only restore the state such a dtype has anyway (a byte order at most). A forged state (a
  void dtype with an object field over raw bytes, a field past the item) would let
  ``_reconstruct`` read or write arbitrary memory: the build segfaulted, or kept a sample
  with heap bytes as joints.
* ``bytes`` / ``bytearray``: not from an integer (``bytearray(1_500_000_000)`` is 44 bytes
  of pickle).
* ``_codecs.encode``: only the latin-1 encoding of a string (how protocol-2 pickles store
  array bytes), which cannot grow its input (nested ``'hex'`` encodings double per level).

BUILD is handled by the pure-Python unpickler (``pickle._Unpickler``), whose dispatch table can
be extended; the files are small or mostly raw array bytes, so this costs little.
"""

from __future__ import annotations

import functools
import pickle

import numpy as np


@functools.cache
def allowed_globals() -> dict:
    """(module, name) -> object for numpy reconstruction helpers and builtin containers."""
    import builtins
    import codecs
    import copyreg

    recon = np.ndarray.__reduce__(np.zeros(1))[0]  # numpy's multiarray._reconstruct
    scalar = np.float64(0).__reduce__()[0]  # numpy's multiarray.scalar
    allowed = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(mod, "_reconstruct")] = recon
        allowed[(mod, "scalar")] = scalar
    try:  # protocol-5 pickles of arrays
        frombuffer = np.ndarray.__reduce_ex__(np.zeros(1), 5)[0]
        for mod in ("numpy.core.numeric", "numpy._core.numeric"):
            allowed[(mod, "_frombuffer")] = frombuffer
    except Exception:  # pragma: no cover - older numpy
        pass
    allowed[("numpy", "ndarray")] = np.ndarray
    allowed[("numpy", "dtype")] = safe_dtype
    for mod in ("builtins", "__builtin__"):
        for name in ("list", "dict", "set", "frozenset", "tuple", "object", "int", "float",
                     "complex", "bool", "str", "slice"):
            if hasattr(builtins, name):
                allowed[(mod, name)] = getattr(builtins, name)
        allowed[(mod, "bytes")] = _safe_bytes
        allowed[(mod, "bytearray")] = _safe_bytearray
    allowed[("copy_reg", "_reconstructor")] = copyreg._reconstructor
    allowed[("copyreg", "_reconstructor")] = copyreg._reconstructor
    allowed[("_codecs", "encode")] = _latin1_encode  # protocol-2 bytes (latin-1 strings)
    del codecs
    return allowed


#: dtype kinds a dataset or model pickle may hold: bool, signed/unsigned int, float, complex,
#: fixed-size bytes and unicode strings. No object ('O') or void/structured ('V') dtypes.
SAFE_DTYPE_KINDS = frozenset("biufcSU")


def _check_dtype(dt: np.dtype) -> np.dtype:
    if dt.kind not in SAFE_DTYPE_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise pickle.UnpicklingError(f"dtype {dt!r} is not allowed (only numeric, boolean and "
                                     f"fixed-size string dtypes)")
    return dt


def safe_dtype(*args):
    """``numpy.dtype(*args)`` for the allowed kinds only (stands in for ``numpy.dtype``)."""
    try:
        dt = np.dtype(*args)
    except (TypeError, ValueError) as exc:
        raise pickle.UnpicklingError(f"invalid dtype arguments {args!r} ({exc})") from None
    return _check_dtype(dt)


def _safe_bytes(*args):
    if args and isinstance(args[0], int):
        raise pickle.UnpicklingError("bytes(<int>) is not allowed (allocates from a number)")
    return bytes(*args)


def _safe_bytearray(*args):
    if args and isinstance(args[0], int):
        raise pickle.UnpicklingError("bytearray(<int>) is not allowed (allocates from a number)")
    return bytearray(*args)


def _latin1_encode(obj, encoding="utf-8", errors="strict"):
    if not isinstance(obj, str) or str(encoding).lower().replace("_", "-") not in (
            "latin1", "latin-1", "iso-8859-1"):
        raise pickle.UnpicklingError(f"_codecs.encode of {type(obj).__name__} with "
                                     f"{encoding!r} is not allowed (only latin-1 strings)")
    return obj.encode("latin-1", errors)


def _dtype_state_ok(dt: np.dtype, state) -> bool:
    """Whether ``state`` is what a fresh ``dt`` would restore anyway, up to the byte order."""
    fresh = dt.__reduce__()[2]
    if not isinstance(state, tuple) or len(state) != len(fresh):
        return False
    return (state[0] in (3, 4) and state[1] in ("<", ">", "|", "=")
            and tuple(state[2:]) == tuple(fresh[2:]))


class RestrictedUnpickler(pickle._Unpickler):
    """An Unpickler that refuses every global outside :func:`allowed_globals`.

    Subclasses override :meth:`resolve_extra` to map a few more (module, name) pairs to
    stand-ins, and :attr:`refused` to say in which kind of file a global was refused.
    A BUILD step on a dtype is checked (:func:`_dtype_state_ok`); see the module doc.
    """

    refused = "is not allowed"
    dispatch = dict(pickle._Unpickler.dispatch)

    def load_build(self):
        state = self.stack[-1]
        inst = self.stack[-2]
        if isinstance(inst, np.dtype):
            if not _dtype_state_ok(inst, state):
                raise pickle.UnpicklingError(
                    f"the state given to dtype {inst!r} is not that dtype's own state "
                    f"({state!r:.120})")
            # the state differs from the dtype's own at most in its byte order: safe to apply
            # in place (other references to the dtype, through the memo, see it too)
        super().load_build()

    dispatch[pickle.BUILD[0]] = load_build

    def resolve_extra(self, module: str, name: str):
        return None

    def find_class(self, module, name):
        extra = self.resolve_extra(module, name)
        if extra is not None:
            return extra
        if module.startswith(("numpy.dtypes", "numpy._core.dtypes")) and name.endswith("DType"):
            import numpy.dtypes as nd  # numpy >= 2 pickles dtypes by their DType class

            if hasattr(nd, name):
                return getattr(nd, name)
        try:
            return allowed_globals()[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"global '{module}.{name}' {self.refused}") from None
