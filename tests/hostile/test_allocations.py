"""Declared sizes are checked before anything is allocated, and MemoryError is a clear error
(issue 12): hand-written files whose headers or states ask for gigabytes.

The limits come from the formats: a MANO array has at most MANO's largest array's elements
(``posedirs``, :data:`sdfprep.mano.model.MANO_MAX_ELEMENTS`), a MANO file at most
:data:`~sdfprep.mano.model.MANO_MAX_FILE_BYTES`, a DexYCB sequence at most
:data:`~sdfprep.datasets.dexycb.splits.SEQUENCE_MAX_FRAMES` frames, and an array in a pickle
only the data the pickle holds (numpy's own pickles declare an empty placeholder). Each refusal
is typed and names the file. The worst cases also run under ``RLIMIT_AS`` in
``test_fuzz.py::test_worst_cases_in_a_bounded_subprocess``.
"""

from __future__ import annotations

import io
import pickle
import tracemalloc

import numpy as np
import pytest

from sdfprep._pickle import RestrictedUnpickler
from sdfprep.datasets import shapenet
from sdfprep.errors import DatasetError, ModelFileError
from sdfprep.mano import load_mano
from sdfprep.mano import model as mano_model
from sdfprep.synthetic.mano import make_synthetic_mano, synthetic_pickle_bytes

from . import hostile_files as hf

#: Traced memory a refusal may use (bytes): the file and what is read from it before the
#: refusal (a MANO pickle: ~3.5 MB of arrays, converted to float64 once).
REFUSAL_PEAK = 64 << 20


def _load(data: bytes):
    return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()


def refused_within(fn, exc_type, match: str, peak: int = REFUSAL_PEAK):
    tracemalloc.start()
    try:
        with pytest.raises(exc_type, match=match) as info:
            fn()
        used = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert used < peak, f"{used >> 20} MiB traced before the refusal"
    return info.value


# ----------------------------------------------------------------------------- pickles
@pytest.mark.parametrize("data,error,match", [
    (hf.ndarray_call(), pickle.UnpicklingError, "calling numpy.ndarray"),
    (hf.ndarray_newobj(), TypeError, "not a type object"),  # the class never reaches it
    (hf.reconstruct_huge(), pickle.UnpicklingError, "placeholder"),
    (hf.bytes_of_numpy_int(), pickle.UnpicklingError, "allocates from a number"),
], ids=["ndarray-call", "ndarray-newobj", "reconstruct-shape", "bytes-of-numpy-int"])
def test_a_pickle_cannot_allocate_from_a_declared_size(data, error, match):
    assert len(data) < 200
    refused_within(lambda: _load(data), error, match)


def test_numpy_arrays_still_come_from_their_bytes():
    arrays = {"v": np.arange(12.0).reshape(4, 3), "f": np.arange(6, dtype=np.int64)}
    for proto in (2, 4, 5):
        got = _load(pickle.dumps(arrays, protocol=proto))
        for k, a in arrays.items():
            np.testing.assert_array_equal(got[k], a)
            assert type(got[k]) is np.ndarray


def test_shapenet_cache_refusal_names_the_file(tmp_path):
    path = tmp_path / "model_normalized.pkl"
    path.write_bytes(hf.reconstruct_huge())
    exc = refused_within(lambda: shapenet.read_model_cache(str(path)), DatasetError,
                         "placeholder")
    assert str(path) in str(exc)


# ----------------------------------------------------------------------------- MANO
def test_mano_sparse_matrix_of_huge_shape_is_refused_before_toarray(tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(hf.mano_pickle_with_huge_sparse())
    exc = refused_within(lambda: load_mano(path, "right"), ModelFileError,
                         str(mano_model.MANO_MAX_ELEMENTS))
    assert str(path) in str(exc) and "J_regressor" in str(exc)


def test_mano_sparse_matrix_of_the_real_shape_still_loads(tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(synthetic_pickle_bytes("right", chumpy_format=False))  # csc (16, 778)
    assert load_mano(path, "right").J_regressor.shape == (16, 778)


def test_mano_npz_member_of_huge_shape_is_refused_before_reading(tmp_path):
    path = tmp_path / "MANO_RIGHT.npz"
    path.write_bytes(hf.mano_npz_huge_member())
    exc = refused_within(lambda: load_mano(path, "right"), ModelFileError, "at most")
    assert str(path) in str(exc) and "v_template" in str(exc)


def test_mano_npz_inflating_member_is_read_only_as_far_as_declared(tmp_path):
    fmt = np.array("sdfprep-mano-1")
    path = tmp_path / "MANO_RIGHT.npz"
    path.write_bytes(hf.npz_bytes({
        "format": hf.npy_member((), fmt.dtype, fmt.tobytes()),
        "v_template": hf.npy_member((778, 3), "<f8", b"\0" * (64 << 20))}))  # 64 MB zeros
    assert path.stat().st_size < 1 << 20
    refused_within(lambda: load_mano(path, "right"), ModelFileError, "header declares")


def test_mano_file_larger_than_any_mano_file_is_refused_unread(tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    with open(path, "wb") as fh:  # sparse: no disk used
        fh.truncate(mano_model.MANO_MAX_FILE_BYTES + 1)
    refused_within(lambda: load_mano(path, "right"), ModelFileError, "at most")


def test_a_memory_error_while_building_the_model_names_the_file(tmp_path, monkeypatch):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps(make_synthetic_mano("right"), protocol=4))

    def no_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(mano_model, "_check", no_memory)
    with pytest.raises(ModelFileError, match="not enough memory") as info:
        load_mano(path, "right")
    assert str(path) in str(info.value)


@pytest.mark.parametrize("damage", ["ragged-shapedirs", "select-idxs-text", "hands-mean-ragged"])
def test_malformed_mano_values_are_model_file_errors(tmp_path, damage):
    """numpy's ValueError on a ragged or non-numeric value escaped load_mano."""
    d = make_synthetic_mano("right")
    if damage == "ragged-shapedirs":
        d["shapedirs"] = [[1.0], [1.0, 2.0]]
    elif damage == "hands-mean-ragged":
        d["hands_mean"] = [[1.0], [1.0, 2.0]]
    else:  # the chumpy Select of shapedirs with text for its indices
        from sdfprep.synthetic import mano as sm

        sel = sm._build_chumpy_shapedirs(sm.synthetic_shapedirs_stored("right"))
        sel.__dict__["idxs"] = ["a", "b"]
        d["shapedirs"] = sel
    path = tmp_path / "MANO_RIGHT.pkl"
    buf = io.BytesIO()
    from sdfprep.synthetic.mano import _Py2StylePickler

    _Py2StylePickler(buf, protocol=2).dump(d)  # how the real files are written
    path.write_bytes(buf.getvalue())
    with pytest.raises(ModelFileError, match="MANO_RIGHT.pkl"):
        load_mano(path, "right")


# ----------------------------------------------------------------------------- OBJ
def test_a_memory_error_while_parsing_an_obj_names_the_file(tmp_path, monkeypatch):
    path = tmp_path / "model_normalized.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")

    def no_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(shapenet, "as_mesh_arrays", no_memory)
    with pytest.raises(DatasetError, match="too large") as info:
        shapenet.parse_obj(str(path))
    assert str(path) in str(info.value)
