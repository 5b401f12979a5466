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

Nothing may allocate from a declared size or do work beyond the file's own size either (issue
12, found by ``tests/hostile/test_fuzz.py`` and its hand-written worst cases):

* ``numpy.ndarray`` resolves to a token that only ``_reconstruct`` accepts, never to the
  class: ``ndarray((10**5, 10**5))`` (REDUCE, NEWOBJ or INST) is 40 bytes of pickle for
  75 GiB. ``_reconstruct`` must declare numpy's empty placeholder shape (its data come with
  BUILD, which numpy checks against the shape); ``_frombuffer`` and the ``numpy.dtypes``
  classes give only the dtypes ``numpy.dtype`` gives (``ObjectDType()`` was ``dtype('O')``).
* ``bytes`` / ``bytearray`` refuse anything with ``__index__``: a numpy integer too.
* ``str``, ``set``, ``frozenset``, ``dict`` and SETITEM(S) / ADDITEMS / FROZENSET take only
  strings, numbers and flat tuples as keys, members or ``str()`` arguments: the memo lets
  a 200-byte pickle share a tuple ``t_{k+1} = (t_k, t_k)`` 40 levels deep, whose ``hash`` or
  ``str`` takes 2^40 steps (in C: no timeout interrupts it). APPEND(S) go to lists only,
  SETITEM(S) to dicts only (``ndarray[...] = value`` would convert a nested value), BUILD
  only to arrays, dtypes and the reader's stubs (:attr:`RestrictedUnpickler.build_types`),
  ``copyreg._reconstructor`` only makes a plain ``object.__new__(cls)``.
* The loaded value is walked once (:func:`check_expansion`): with every shared reference
  followed it may hold at most :data:`PICKLE_NODES_SLACK` plus one node per byte of pickle
  (a file without sharing has at most one object per opcode byte), nested at most
  :data:`PICKLE_MAX_DEPTH` deep, so what readers do with it (``np.asarray``, ``repr`` in a
  message, MANO's recursive stub conversion) is bounded by the file's size. Cycles are
  counted once and not followed.

BUILD is handled by the pure-Python unpickler (``pickle._Unpickler``), whose dispatch table can
be extended; the files are small or mostly raw array bytes, so this costs little.
"""

from __future__ import annotations

import copyreg
import functools
import itertools
import math
import pickle
import reprlib

import numpy as np

#: Nesting depth of containers and objects a loaded pickle may have. numpy arrays have at most
#: 32 dimensions in numpy 1.x (64 in 2.x); the real files nest at most ~6 deep (MANO: dict ->
#: chumpy Select -> state -> Ch -> state -> array). Deeper values make ``np.asarray`` and
#: ``repr`` recurse into RecursionError.
PICKLE_MAX_DEPTH = 32
#: Nodes a loaded pickle may expand to beyond one per byte of the file (see the module doc):
#: room for the few small values real files share (dtypes, the ``(0,)`` shape placeholder).
PICKLE_NODES_SLACK = 10_000
#: Elements of a flat tuple accepted as a dict key or set member.
PICKLE_MAX_KEY_TUPLE = 64

_short = reprlib.Repr()
_short.maxstring = _short.maxother = 80
short_repr = _short.repr  # a repr of bounded size and cost, for messages about file content


@functools.cache
def allowed_globals() -> dict:
    """(module, name) -> object for numpy reconstruction helpers and builtin containers."""
    import builtins
    import codecs

    scalar = np.float64(0).__reduce__()[0]  # numpy's multiarray.scalar
    allowed = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(mod, "_reconstruct")] = _safe_reconstruct
        allowed[(mod, "scalar")] = scalar
    for mod in ("numpy.core.numeric", "numpy._core.numeric"):  # protocol-5 pickles of arrays
        allowed[(mod, "_frombuffer")] = _safe_frombuffer
    allowed[("numpy", "ndarray")] = NDARRAY
    allowed[("numpy", "dtype")] = safe_dtype
    for mod in ("builtins", "__builtin__"):
        for name in ("list", "tuple", "object", "int", "float", "complex", "bool", "slice"):
            if hasattr(builtins, name):
                allowed[(mod, name)] = getattr(builtins, name)
        allowed[(mod, "str")] = _safe_str
        allowed[(mod, "set")] = _safe_set
        allowed[(mod, "frozenset")] = _safe_frozenset
        allowed[(mod, "dict")] = _safe_dict
        allowed[(mod, "bytes")] = _safe_bytes
        allowed[(mod, "bytearray")] = _safe_bytearray
    allowed[("copy_reg", "_reconstructor")] = _safe_reconstructor
    allowed[("copyreg", "_reconstructor")] = _safe_reconstructor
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
    """``numpy.dtype(spec[, align[, copy]])`` for a type string and the allowed kinds only
    (stands in for ``numpy.dtype``; numpy pickles dtypes as ``dtype('f8', False, True)``)."""
    if not (1 <= len(args) <= 3 and isinstance(args[0], (str, bytes)) and len(args[0]) <= 64
            and all(isinstance(a, int) and a in (0, 1) for a in args[1:])):
        raise pickle.UnpicklingError(f"dtype arguments {short_repr(args)} are not allowed (a "
                                     "type string and two flags, as numpy pickles dtypes)")
    try:
        dt = np.dtype(*args)
    except (TypeError, ValueError) as exc:
        raise pickle.UnpicklingError(f"invalid dtype arguments {short_repr(args)} "
                                     f"({exc})") from None
    return _check_dtype(dt)


def _dtype_class(cls):
    """A ``numpy.dtypes`` DType class (numpy >= 2) that gives only the allowed dtypes."""

    def make(*args):
        try:
            dt = np.dtype(cls(*args))
        except (TypeError, ValueError) as exc:
            raise pickle.UnpicklingError(f"{cls.__name__}{short_repr(args)}: {exc}") from None
        return _check_dtype(dt)

    return make


class _NdarrayToken:
    """What the global ``numpy.ndarray`` resolves to: an argument for :func:`_safe_reconstruct`
    only. Calling it, NEWOBJ or ``copyreg._reconstructor`` with it fail: the class itself,
    which allocates any declared shape, never reaches the pickle."""

    __slots__ = ()

    def __call__(self, *args, **kwargs):
        raise pickle.UnpicklingError("calling numpy.ndarray is not allowed (it allocates a "
                                     "declared shape; numpy's pickles use _reconstruct)")

    def __repr__(self):
        return "numpy.ndarray"


NDARRAY = _NdarrayToken()
_RECONSTRUCT = np.ndarray.__reduce__(np.zeros(1))[0]  # numpy's multiarray._reconstruct


def _int_tuple(shape, what: str) -> tuple:
    if not (isinstance(shape, tuple) and len(shape) <= PICKLE_MAX_DEPTH
            and all(type(n) is int for n in shape)):
        raise pickle.UnpicklingError(f"{what} {short_repr(shape)} is not a tuple of at most "
                                     f"{PICKLE_MAX_DEPTH} ints")
    return shape


def _safe_reconstruct(subtype, shape, typecode):
    """numpy's ``_reconstruct(ndarray, (0,), b'b')``: an empty array that BUILD then fills
    (numpy checks the data's length against the shape BUILD declares)."""
    if subtype is not NDARRAY:
        raise pickle.UnpicklingError(f"_reconstruct of {short_repr(subtype)} is not allowed "
                                     "(only numpy.ndarray)")
    if math.prod(_int_tuple(shape, "_reconstruct shape")) != 0:
        raise pickle.UnpicklingError(f"_reconstruct declares shape {short_repr(shape)}; numpy "
                                     "pickles an empty placeholder (0,) and sends the data "
                                     "with BUILD")
    dt = typecode if isinstance(typecode, np.dtype) else safe_dtype(typecode)
    return _RECONSTRUCT(np.ndarray, shape, _check_dtype(dt))


def _safe_frombuffer(buf, dtype, shape, order):
    """numpy's protocol-5 ``_frombuffer``: the array over in-band bytes, an allowed dtype."""
    if not isinstance(buf, (bytes, bytearray)):
        raise pickle.UnpicklingError(f"_frombuffer of a {type(buf).__name__} is not allowed")
    dt = dtype if isinstance(dtype, np.dtype) else safe_dtype(dtype)
    return np.frombuffer(buf, dtype=_check_dtype(dt)).reshape(
        _int_tuple(shape, "_frombuffer shape"), order=order)


def _safe_reconstructor(cls, base, state):
    """``copyreg._reconstructor`` as protocol 0/1 use it for plain classes:
    ``object.__new__(cls)``. Other bases would run their constructor on ``state``."""
    if base is not object or state is not None:
        raise pickle.UnpicklingError(f"copyreg._reconstructor with base {short_repr(base)} is "
                                     "not allowed (only object, without state)")
    return copyreg._reconstructor(cls, base, state)


def _no_size(args, name: str) -> None:
    if args and hasattr(type(args[0]), "__index__"):
        raise pickle.UnpicklingError(f"{name}(<{type(args[0]).__name__}>) is not allowed "
                                     "(allocates from a number)")


def _safe_bytes(*args):
    _no_size(args, "bytes")
    return bytes(*args)


def _safe_bytearray(*args):
    _no_size(args, "bytearray")
    return bytearray(*args)


#: Values whose ``hash`` and ``str`` cost at most their own size.
_ATOMIC = (str, bytes, int, float, complex, bool, type(None), np.generic)


def _flat(x) -> bool:
    return isinstance(x, _ATOMIC) or (type(x) is tuple and len(x) <= PICKLE_MAX_KEY_TUPLE
                                      and all(isinstance(e, _ATOMIC) for e in x))


def _check_flat(values, what: str) -> None:
    for v in values:
        if not _flat(v):
            raise pickle.UnpicklingError(
                f"a {type(v).__name__} as {what} is not allowed (only strings, numbers and "
                "flat tuples: hashing a nested shared value can take exponential time)")


def _safe_str(*args):
    if args and not isinstance(args[0], _ATOMIC + (bytearray,)):
        raise pickle.UnpicklingError(f"str() of a {type(args[0]).__name__} is not allowed "
                                     "(only of strings, bytes and numbers)")
    return str(*args)


def _members(args, name: str) -> list:
    if len(args) > 1:
        raise pickle.UnpicklingError(f"{name}() takes at most one argument")
    items = list(args[0]) if args else []
    _check_flat(items, f"a {name} member")
    return items


def _safe_set(*args):
    return set(_members(args, "set"))


def _safe_frozenset(*args):
    return frozenset(_members(args, "frozenset"))


def _safe_dict(*args, **kwargs):
    if len(args) > 1:
        raise pickle.UnpicklingError("dict() takes at most one positional argument")
    src = args[0] if args else ()
    pairs = list(src.items()) if type(src) is dict else [tuple(p) for p in src]
    if any(len(p) != 2 for p in pairs):
        raise pickle.UnpicklingError("dict() of items that are not pairs")
    _check_flat([k for k, _ in pairs], "a dict key")
    out = dict(pairs)
    out.update(kwargs)
    return out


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


def check_expansion(root, max_nodes: int, max_depth: int = PICKLE_MAX_DEPTH) -> None:
    """Refuse a loaded value that, with every shared reference followed, holds more than
    ``max_nodes`` nodes or nests deeper than ``max_depth`` (UnpicklingError).

    Walks lists, tuples, sets, dicts (keys and values), slices and instance ``__dict__``
    values (the readers' stubs), iteratively; a container met again inside itself (a cycle)
    counts once and is not followed. Stops at the first node past the bound, so the cost is
    at most ``max_nodes`` steps.
    """
    nodes = 0
    path: list[int] = []  # ids of the containers being walked (outermost first)
    on_path: set[int] = set()
    stack = [iter((root,))]  # one iterator per open container, plus the root's
    end = object()
    while stack:
        child = next(stack[-1], end)
        if child is end:
            stack.pop()
            if path:
                on_path.discard(path.pop())
            continue
        nodes += 1
        if nodes > max_nodes:
            raise pickle.UnpicklingError(
                f"the pickle expands to more than {max_nodes} objects once its shared "
                "references are followed (more than its size allows)")
        kids = _children(child)
        if kids is None or id(child) in on_path:
            continue
        if len(path) >= max_depth:
            raise pickle.UnpicklingError(f"the pickle nests containers more than {max_depth} "
                                         "deep")
        path.append(id(child))
        on_path.add(id(child))
        stack.append(iter(kids))


def _children(x):
    t = type(x)
    if t in (list, tuple, set, frozenset):
        return x
    if t is dict:
        return itertools.chain.from_iterable(x.items())
    if t is slice:
        return (x.start, x.stop, x.step)
    d = getattr(x, "__dict__", None)  # stub instances (classes have a mappingproxy)
    return d.values() if type(d) is dict else None


class RestrictedUnpickler(pickle._Unpickler):
    """An Unpickler that refuses every global outside :func:`allowed_globals`.

    Subclasses override :meth:`resolve_extra` to map a few more (module, name) pairs to
    stand-ins, :attr:`build_types` to let BUILD give those stand-ins their state, and
    :attr:`refused` to say in which kind of file a global was refused. A BUILD step on a
    dtype is checked (:func:`_dtype_state_ok`), containers take only flat keys, and the
    loaded value is checked by :func:`check_expansion`; see the module doc.
    """

    refused = "is not allowed"
    #: Classes (besides numpy arrays and dtypes) whose instances BUILD may give a state.
    build_types: tuple[type, ...] = ()
    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, file, **kwargs):
        super().__init__(file, **kwargs)
        self._source = file

    def load(self):
        obj = super().load()
        try:
            size = int(self._source.tell())
        except (AttributeError, OSError, ValueError):  # pragma: no cover - not seekable
            size = 0
        check_expansion(obj, PICKLE_NODES_SLACK + size)
        return obj

    def load_build(self):
        state = self.stack[-1]
        inst = self.stack[-2]
        if isinstance(inst, np.dtype):
            if not _dtype_state_ok(inst, state):
                raise pickle.UnpicklingError(
                    f"the state given to dtype {inst!r} is not that dtype's own state "
                    f"({short_repr(state)})")
            # the state differs from the dtype's own at most in its byte order: safe to apply
            # in place (other references to the dtype, through the memo, see it too)
        elif type(inst) is not np.ndarray and not isinstance(inst, self.build_types):
            raise pickle.UnpicklingError(f"BUILD of a {type(inst).__name__} is not allowed "
                                         "(only arrays, dtypes and the file's known classes)")
        super().load_build()

    dispatch[pickle.BUILD[0]] = load_build

    def _target(self, kind: type, op: str):
        target = self.stack[-1]
        if type(target) is not kind:
            raise pickle.UnpicklingError(f"{op} on a {type(target).__name__} is not allowed "
                                         f"(only on a {kind.__name__})")
        return target

    def load_setitem(self):
        value = self.stack.pop()
        key = self.stack.pop()
        _check_flat((key,), "a dict key")
        self._target(dict, "SETITEM")[key] = value

    def load_setitems(self):
        items = self.pop_mark()
        target = self._target(dict, "SETITEMS")
        if len(items) % 2:
            raise pickle.UnpicklingError("SETITEMS with an odd number of items")
        _check_flat(items[0::2], "a dict key")
        for i in range(0, len(items), 2):
            target[items[i]] = items[i + 1]

    def load_additems(self):
        items = self.pop_mark()
        target = self._target(set, "ADDITEMS")
        _check_flat(items, "a set member")
        target.update(items)

    def load_frozenset(self):
        items = self.pop_mark()
        _check_flat(items, "a frozenset member")
        self.append(frozenset(items))

    def load_append(self):
        value = self.stack.pop()
        self._target(list, "APPEND").append(value)

    def load_appends(self):
        items = self.pop_mark()
        self._target(list, "APPENDS").extend(items)

    dispatch[pickle.SETITEM[0]] = load_setitem
    dispatch[pickle.SETITEMS[0]] = load_setitems
    dispatch[pickle.ADDITEMS[0]] = load_additems
    dispatch[pickle.FROZENSET[0]] = load_frozenset
    dispatch[pickle.APPEND[0]] = load_append
    dispatch[pickle.APPENDS[0]] = load_appends

    def resolve_extra(self, module: str, name: str):
        return None

    def find_class(self, module, name):
        extra = self.resolve_extra(module, name)
        if extra is not None:
            return extra
        if module.startswith(("numpy.dtypes", "numpy._core.dtypes")) and name.endswith("DType"):
            import numpy.dtypes as nd  # numpy >= 2 pickles dtypes by their DType class

            if hasattr(nd, name):
                return _dtype_class(getattr(nd, name))
        try:
            return allowed_globals()[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"global '{module}.{name}' {self.refused}") from None
