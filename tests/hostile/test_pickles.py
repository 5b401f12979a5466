"""Hostile pickles (issue 12, finding 1 and part of 3): steering allowed globals.

Each file is built here, byte for byte, as an attacker would write it; loading it must end in
a clear refusal (no segfault, no garbage kept, no huge allocation), through every reader that
unpickles: ShapeNet caches, ObMan meta files and MANO model files share the unpickler.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sdfprep._pickle import RestrictedUnpickler
from sdfprep.datasets.shapenet import restricted_load
from sdfprep.errors import DatasetError


class _Forged:
    """Pickles as ``numpy.dtype(*args)`` followed by BUILD(state)."""

    def __init__(self, args, state):
        self.args, self.state = args, state

    def __reduce__(self):
        return (np.dtype, self.args, self.state)


class _Call:
    def __init__(self, fn, args):
        self.fn, self.args = fn, args

    def __reduce__(self):
        return (self.fn, self.args)


def _array_with_dtype(forged) -> bytes:
    """An ndarray whose dtype is ``forged``, pickled as numpy pickles arrays."""
    recon = np.ndarray.__reduce__(np.zeros(1))[0]

    class _Arr:
        def __reduce__(self):
            return (recon, (np.ndarray, (0,), b"b"), (1, (2,), forged, False, b"\0" * 16))

    return pickle.dumps({"vertices": _Arr(), "faces": np.zeros((1, 3), np.int64)}, protocol=2)


def _load(data: bytes):
    import io

    return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()


OBJECT_FIELD_STATE = (3, "|", None, ("a",), {"a": (np.dtype("O"), 0)}, 8, 1, 0x3F)


@pytest.mark.parametrize("args,state", [
    (("V8", False, True), OBJECT_FIELD_STATE),                       # object field over bytes
    (("V8", False, True), (3, "|", None, ("a",), {"a": (np.dtype("f8"), 64)}, 8, 1, 0)),
    (("f8", False, True), (3, "<", None, None, None, 64, 8, 0)),     # itemsize lie
    (("f8", False, True), OBJECT_FIELD_STATE),
    (("O", False, True), None),                                       # object dtype itself
], ids=["void-object-field", "field-past-item", "itemsize", "numeric-with-fields", "object"])
def test_forged_dtype_state_is_refused(args, state):
    data = _array_with_dtype(_Forged(args, state))
    with pytest.raises(pickle.UnpicklingError):
        _load(data)


def test_forged_dtype_in_a_shapenet_cache_is_a_clear_error_not_a_crash(tmp_path):
    """In a separate process: a segfault would show as a signal, not as this exit code."""
    path = tmp_path / "model_normalized.pkl"
    path.write_bytes(_array_with_dtype(_Forged(("V8", False, True), OBJECT_FIELD_STATE)))
    code = textwrap.dedent(f"""
        from sdfprep.datasets.shapenet import restricted_load
        from sdfprep.errors import DatasetError
        try:
            restricted_load({str(path)!r})
        except DatasetError as exc:
            assert "model_normalized.pkl" in str(exc), exc
            raise SystemExit(7)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 7, (res.returncode, res.stderr[-2000:])


def test_legitimate_dtypes_and_byte_orders_still_load():
    arrays = {"f8": np.arange(6.0).reshape(2, 3), "i4be": np.arange(4, dtype=">i4"),
              "u1": np.arange(3, dtype=np.uint8), "S5": np.array([b"ab", b"cdefg"]),
              "U3": np.array(["x", "yz"]), "c16": np.array([1 + 2j]), "bool": np.array([True])}
    for proto in (2, 3, 4, 5):
        data = pickle.dumps(arrays, protocol=proto)
        got, plain = _load(data), pickle.loads(data)  # plain pickle: the reference here
        for k, a in arrays.items():
            np.testing.assert_array_equal(got[k], a)
            assert got[k].dtype == plain[k].dtype


@pytest.mark.parametrize("payload", [
    _Call(bytearray, (1_500_000_000,)),
    _Call(bytes, (1_500_000_000,)),
], ids=["bytearray(int)", "bytes(int)"])
def test_allocation_from_a_number_is_refused(payload):
    data = pickle.dumps(payload, protocol=2)
    assert len(data) < 100
    with pytest.raises(pickle.UnpicklingError, match="allocates"):
        _load(data)


def test_codec_amplification_is_refused():
    import codecs

    inner = _Call(codecs.encode, ("a" * 1000, "latin1"))
    chain = inner
    for _ in range(20):  # each 'hex' level would double the size: 2^20 x
        chain = _Call(codecs.encode, (chain, "hex"))
    data = pickle.dumps(chain, protocol=2)
    with pytest.raises(pickle.UnpicklingError, match="latin-1"):
        _load(data)
    # the latin-1 strings protocol-2 pickles use for array bytes still work
    assert _load(pickle.dumps(inner, protocol=2)) == b"a" * 1000


def test_refusal_names_the_file(tmp_path):
    path = tmp_path / "meta.pkl"
    path.write_bytes(pickle.dumps(_Call(bytearray, (10**9,)), protocol=2))
    with pytest.raises(DatasetError, match="meta.pkl"):
        restricted_load(str(path))
