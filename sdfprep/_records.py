"""Bounded, typed reads of the JSON records sdfprep reads back from files it does not trust.

Every JSON record of a build or a run (``manifest.json``, shard records, ``scale_factors.json``,
``build.json``, a run's ``config.json``, ``<id>_pred.json``, a shard's per-sample ``meta_json``)
is read through :func:`read_json` or :func:`parse_json`, with these rules:

* **size**: at most ``limit`` bytes, refused before it is read
  (:func:`sdfprep._files.read_bounded`); the parsed value then takes a small multiple of that;
* **encoding**: UTF-8 (a leading BOM is refused too: sdfprep never writes one), else an error
  naming the byte offset;
* **depth**: containers nested at most ``max_depth`` deep, measured on the bytes *before*
  parsing and without recursion (``json.loads`` recurses once per level, so a manifest of
  100,000 ``[`` would otherwise end in RecursionError);
* **duplicate keys** are refused: which of the two values the writer meant is unknowable, and
  sdfprep never writes one;
* **NaN / Infinity**: read as floats where ``constants=True`` (Python's JSON writer emits them
  for a non-finite measurement, so build records may hold them; each field that must be
  finite says so), refused otherwise;
* numbers of more than 4,300 digits (Python's integer-string limit) are refused.

Fields are then read with :func:`field` and :func:`check_list`: type, range and choices, in
one message that names the file and the field and never formats an unbounded value
(:func:`show` cuts a value's ``repr`` to 60 characters).

All failures raise the ``error`` class the caller names (:class:`~sdfprep.errors.DatasetError`
for build files, ``ConfigError`` for configurations, ``TrainingError`` for a run's files).
"""

from __future__ import annotations

import json
import math
from itertools import chain

import numpy as np

from ._files import read_bounded
from ._pickle import short_repr
from .errors import DatasetError

#: Default nesting bound of a record: sdfprep's records nest at most ~6 deep (the manifest's
#: ``config.double_sided`` or a per-sample list inside a column).
MAX_DEPTH = 32

_NOT_SYNTAX = bytes(b for b in range(256) if b not in b'[]{}"')
_BLOCK = 1 << 22


def show(value, limit: int = 60) -> str:
    """``repr(value)`` bounded in cost (:data:`sdfprep._pickle.short_repr`: a few elements
    of a container, a few levels, long strings cut) and cut to ``limit`` characters, for
    messages about values read from a file."""
    text = short_repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def nesting_depth(data: bytes) -> int:
    """The deepest nesting of ``[`` / ``{`` outside JSON strings in ``data`` (UTF-8 bytes).

    Computed without recursion, at C speed: escaped backslashes and escaped quotes are
    dropped (JSON escapes nothing else that matters here: a bracket is never escaped), then
    every byte but quotes and brackets; strings are then masked by the parity of the quotes
    before each bracket, in blocks of 4 MiB (memory: about three copies of ``data`` at most).
    For invalid JSON the result is an upper bound of the depth any parser reaches before it
    fails, which is all the caller needs.
    """
    if b"\\" in data:
        data = data.replace(b"\\\\", b"").replace(b'\\"', b"")
    data = data.translate(None, _NOT_SYNTAX)
    deepest = depth = 0
    inside = 0
    for start in range(0, len(data), _BLOCK):
        a = np.frombuffer(data, np.uint8, count=min(_BLOCK, len(data) - start), offset=start)
        quotes = np.cumsum(a == 0x22, dtype=np.int64)
        outside = ((quotes + inside) & 1) == 0
        step = (outside & ((a == 0x5B) | (a == 0x7B))).astype(np.int32)
        step -= outside & ((a == 0x5D) | (a == 0x7D))
        if step.any():
            running = np.cumsum(step, dtype=np.int64) + depth
            deepest = max(deepest, int(running.max()))
            depth = int(running[-1])
        inside = int((quotes[-1] + inside) & 1)
    return deepest


class _Refused(Exception):
    """A value the JSON hooks refuse (duplicate key, NaN); turned into the caller's error."""


def _unique_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(f"an object has the key {show(k)} twice")
        out[k] = v
    return out


def _refuse_constant(name):
    raise _Refused(f"it holds {name}, which this record may not hold")


def parse_json(data: bytes, where: str, *, what: str = "record", max_depth: int = MAX_DEPTH,
               constants: bool = True, error=DatasetError):
    """Parse the UTF-8 JSON ``data`` read from ``where`` (see the module's rules).

    Parameters
    ----------
    data : bytes
    where : str
        The file (and, for an embedded record, the place in it), for messages.
    what : str
        What the record is ("manifest", "run config"), for messages.
    max_depth : int
        Deepest nesting of arrays and objects allowed.
    constants : bool
        Read ``NaN``, ``Infinity`` and ``-Infinity`` as floats (else refuse them).
    error : type
        The :class:`~sdfprep.errors.SdfprepError` subclass raised.

    Raises
    ------
    error
        Not UTF-8, nested too deep, not JSON, a duplicate key, a refused constant, an
        integer of more than 4,300 digits; the message names ``where`` and ``what``.
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: the {what} is not UTF-8 text (byte {exc.start})") from None
    if text.startswith("\ufeff"):
        raise error(f"{where}: the {what} starts with a byte-order mark; sdfprep writes none")
    depth = nesting_depth(data)
    if depth > max_depth:
        raise error(f"{where}: the {what} nests {depth} levels deep, more than the "
                    f"{max_depth} it may; refusing to parse the JSON")
    try:
        return json.loads(text, object_pairs_hook=_unique_keys,
                          parse_constant=(float if constants else _refuse_constant))
    except _Refused as exc:
        raise error(f"{where}: unreadable {what}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise error(f"{where}: the {what} is not valid JSON (line {exc.lineno}, column "
                    f"{exc.colno}: {exc.msg})") from None
    except (ValueError, RecursionError) as exc:  # a 5,000-digit integer; nesting is bounded
        raise error(f"{where}: unreadable {what} ({type(exc).__name__}: "
                    f"{show(str(exc), 120)})") from None


def read_json(path, what: str, *, limit: int, max_depth: int = MAX_DEPTH,
              constants: bool = True, error=DatasetError):
    """The JSON record in the file ``path``: at most ``limit`` bytes, then :func:`parse_json`.

    Raises
    ------
    error
        Missing, not a regular file, larger than ``limit``, unreadable, or refused by
        :func:`parse_json`; the message names ``path``.
    """
    data = read_bounded(path, limit, what, error=error)
    return parse_json(data, str(path), what=what, max_depth=max_depth, constants=constants,
                      error=error)


def _kind_name(kind) -> str:
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false",
             list: "a list", dict: "an object"}
    if isinstance(kind, tuple):
        return " or ".join(names[k] for k in kind)
    return names[kind]


def is_kind(value, kind, finite: bool = True) -> bool:
    """Whether a parsed JSON ``value`` is of ``kind`` (int, float, str, bool, list, dict, or
    a tuple of them). ``bool`` is not an integer or a number here; an ``int`` is a number; a
    number must be finite unless ``finite`` is False."""
    if isinstance(kind, tuple):
        return any(is_kind(value, k, finite) for k in kind)
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, int) or (isinstance(value, float)
                                          and (not finite or math.isfinite(value)))
    return isinstance(value, kind)


_MISSING = object()


def field(d: dict, name: str, kind, *, where: str, error=DatasetError, default=_MISSING,
          none: bool = False, min=None, max=None, choices=None, finite: bool = True):
    """``d[name]`` checked: of ``kind`` (see :func:`is_kind`), within ``[min, max]``, one of
    ``choices``; None allowed where ``none``. A missing field returns ``default`` (when
    given) or fails. Returns the value (a float for ``kind=float``).

    Raises
    ------
    error
        Naming ``where`` (the file), ``name`` and, cut short, the value found.
    """
    if name not in d:
        if default is not _MISSING:
            return default
        raise error(f"{where}: field {name!r} is missing")
    value = d[name]
    if value is None and none:
        return None
    if not is_kind(value, kind, finite):
        raise error(f"{where}: field {name!r} must be {_kind_name(kind)}"
                    f"{' or null' if none else ''}, not {show(value)}")
    if choices is not None and value not in choices:
        raise error(f"{where}: field {name!r} is {show(value)}, not one of "
                    f"{', '.join(map(repr, choices))}")
    if (min is not None and value < min) or (max is not None and value > max):
        bounds = (f">= {min}" if max is None else f"<= {max}" if min is None
                  else f"in [{min}, {max}]")
        raise error(f"{where}: field {name!r} is {show(value)}, it must be {bounds}")
    return float(value) if kind is float else value


_EXACT = {int: (int,), float: (int, float), str: (str,), bool: (bool,), list: (list,),
          dict: (dict,)}


def _all_of_kind(values: list, kind, none: bool, length, finite: bool) -> bool:
    """True when every item is plainly of ``kind`` (the exact types ``json.loads`` makes),
    checked at C speed over the item types; False means "look item by item" (a manifest
    column of a million samples is checked in tens of milliseconds)."""
    kinds = kind if isinstance(kind, tuple) else (kind,)
    allowed = {t for k in kinds for t in _EXACT[k]}
    if length is None:
        items = values
    else:
        lists = [v for v in values if v is not None] if none else values
        if not set(map(type, lists)) <= {list} or not set(map(len, lists)) <= {length}:
            return False
        items = list(chain.from_iterable(lists))
    types = set(map(type, items))
    if none and length is None:
        types.discard(type(None))
    if not types <= allowed:
        return False
    return not (finite and float in types
                and not all(map(math.isfinite, (v for v in items if type(v) is float))))


def check_list(values: list, kind, *, where: str, name: str, error=DatasetError,
               none: bool = False, length: int | None = None, finite: bool = False):
    """Check every item of the list ``values`` (the field ``name``) is of ``kind`` (None
    allowed where ``none``); with ``length``, a list of that many numbers of ``kind`` (a
    per-sample measurement). Non-finite numbers are allowed unless ``finite``.

    Raises
    ------
    error
        Naming ``where``, ``name`` and the first bad item's position.
    """
    if _all_of_kind(values, kind, none, length, finite):
        return values
    for i, v in enumerate(values):
        if v is None and none:
            continue
        if length is None:
            ok = is_kind(v, kind, finite)
        else:
            ok = (isinstance(v, list) and len(v) == length
                  and all(is_kind(x, kind, finite) for x in v))
        if not ok:
            want = (_kind_name(kind) if length is None
                    else f"a list of {length} ({_kind_name(kind)})")
            raise error(f"{where}: {name}[{i}] must be {want}{' or null' if none else ''}, "
                        f"not {show(v)}")
    return values


__all__ = ["MAX_DEPTH", "check_list", "field", "is_kind", "nesting_depth", "parse_json",
           "read_json", "show"]
