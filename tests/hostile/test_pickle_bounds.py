"""The restricted unpickler bounds the work a pickle can cause, not only the globals it names
(issue 12). Each file is built from opcodes, as an attacker would write it.

The memo lets a pickle share a value: ``t_{k+1} = (t_k, t_k)`` costs ~12 bytes a level and
has 2**k leaves once every reference is followed, which ``hash``, ``str``, ``np.asarray`` and
``repr`` all do. The towers here are 22 levels deep (4M leaves: the old code finished, so
these tests fail on it instead of hanging); the 40-level ones run in a bounded subprocess in
``test_fuzz.py``.
"""

from __future__ import annotations

import io
import pickle
import time

import numpy as np
import pytest

from sdfprep import _pickle
from sdfprep._pickle import PICKLE_MAX_DEPTH, RestrictedUnpickler

from .hostile_files import B, G, I, U, list_tower, tuple_tower, whole

P = pickle
DEPTH = 22


def _load(data: bytes):
    return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()


def refused_fast(data: bytes, match: str):
    t = time.perf_counter()
    with pytest.raises(pickle.UnpicklingError, match=match):
        _load(data)
    assert time.perf_counter() - t < 0.5


@pytest.mark.parametrize("data", [
    whole(P.EMPTY_DICT + tuple_tower(DEPTH) + P.NONE + P.SETITEM),
    whole(P.EMPTY_DICT + P.MARK + tuple_tower(DEPTH) + P.NONE + P.SETITEMS),
    whole(P.EMPTY_SET + P.MARK + tuple_tower(DEPTH) + P.ADDITEMS),
    whole(P.MARK + tuple_tower(DEPTH) + P.FROZENSET),
    whole(G("builtins", "set") + tuple_tower(DEPTH) + P.TUPLE1 + P.TUPLE1 + P.REDUCE),
    whole(G("builtins", "frozenset") + tuple_tower(DEPTH) + P.TUPLE1 + P.TUPLE1 + P.REDUCE),
    whole(G("builtins", "dict") + tuple_tower(DEPTH) + P.NONE + P.TUPLE2 + P.TUPLE1
          + P.TUPLE1 + P.REDUCE),
], ids=["SETITEM", "SETITEMS", "ADDITEMS", "FROZENSET", "set()", "frozenset()", "dict()"])
def test_a_shared_tower_cannot_be_hashed(data):
    refused_fast(data, "flat tuples")


@pytest.mark.parametrize("data", [
    whole(G("builtins", "str") + tuple_tower(DEPTH) + P.TUPLE1 + P.REDUCE),
    whole(G("copyreg", "_reconstructor") + G("builtins", "str") + G("builtins", "str")
          + tuple_tower(DEPTH) + P.TUPLE3 + P.REDUCE),
    whole(G("numpy", "dtype") + tuple_tower(DEPTH) + P.TUPLE1 + P.REDUCE),
], ids=["str()", "_reconstructor(str, str, t)", "dtype(t)"])
def test_a_shared_tower_cannot_be_printed_or_parsed(data):
    refused_fast(data, "not allowed")


def test_a_loaded_value_may_not_expand_beyond_the_file():
    """A dict holding a shared list tower (what ObMan's np.asarray would traverse)."""
    data = whole(P.EMPTY_DICT + U("verts_3d") + list_tower(DEPTH) + P.SETITEM)
    assert len(data) < 500
    refused_fast(data, "expands to more than")


def test_deep_nesting_is_refused():
    data = whole(P.NONE + (P.TUPLE1 * (PICKLE_MAX_DEPTH + 1)))
    refused_fast(data, "deep")
    assert _load(whole(P.NONE + P.TUPLE1 * (PICKLE_MAX_DEPTH - 1))) is not None


def test_values_shared_or_recursive_within_the_bounds_still_load():
    shared = _load(pickle.dumps({"a": (x := [1.0, 2.0]), "b": x}, protocol=2))
    assert shared["a"] is shared["b"]
    rec = []
    rec.append(rec)
    got = _load(pickle.dumps({"r": rec}, protocol=2))
    assert got["r"][0] is got["r"]  # a cycle counts once and is not followed


def test_setitem_into_an_array_is_refused():
    """``arr[key] = value`` converts the value (a tower: 2**k elements) into the array."""
    arr = (G("numpy.core.multiarray", "_reconstruct") + G("numpy", "ndarray") + P.MARK + I(0)
           + P.TUPLE + B(b"b") + P.TUPLE3 + P.REDUCE)
    data = whole(arr + I(0) + P.BINFLOAT + b"\x3f\xe0\x00\x00\x00\x00\x00\x00" + P.SETITEM)
    refused_fast(data, "SETITEM on a ndarray")


def test_build_cannot_change_the_readers_own_functions():
    """BUILD on a global function set its attributes (here the defaults of the latin-1 codec
    stand-in) for every later file the process reads."""
    before = _pickle._latin1_encode.__defaults__
    data = whole(G("_codecs", "encode") + P.NONE + P.EMPTY_DICT + U("__defaults__")
                 + U("hex") + U("strict") + P.TUPLE2 + P.SETITEM + P.TUPLE2 + P.BUILD)
    try:
        refused_fast(data, "BUILD of a function")
    finally:
        assert _pickle._latin1_encode.__defaults__ == before
        _pickle._latin1_encode.__defaults__ = before


def _frombuffer_structured() -> bytes:
    """``_frombuffer(b'\\0' * 8, [('a', '<f8')], (1,), 'C')``: a structured array."""
    spec = P.MARK + U("a") + U("<f8") + P.TUPLE2 + P.LIST
    args = B(b"\0" * 8) + spec + (P.MARK + I(1) + P.TUPLE) + U("C")
    return whole(G("numpy.core.numeric", "_frombuffer") + P.MARK + args + P.TUPLE + P.REDUCE)


@pytest.mark.parametrize("data", [
    whole(G("numpy.dtypes", "ObjectDType") + P.EMPTY_TUPLE + P.REDUCE),
    _frombuffer_structured(),
], ids=["ObjectDType()", "_frombuffer(structured)"])
def test_dtype_constructors_give_only_the_allowed_dtypes(data):
    """``numpy.dtypes.ObjectDType()`` was ``dtype('O')``, past the dtype check."""
    refused_fast(data, "not allowed")


def test_ordinary_pickles_of_the_real_kinds_still_load():
    value = {"verts": np.arange(6.0).reshape(2, 3), "ids": [1, 2, 3], "name": "x",
             "flags": {"a", "b"}, "frozen": frozenset({1}), "pair": (0.5, "y"),
             "nested": {"k": [{"j": np.float32(1.5)}]}, "scale": np.float64(0.2)}
    for proto in (0, 2, 3, 4, 5):
        got = _load(pickle.dumps(value, protocol=proto))
        assert got.keys() == value.keys()
        np.testing.assert_array_equal(got["verts"], value["verts"])
        assert got["flags"] == value["flags"] and got["nested"] == value["nested"]
