"""Hostile DexYCB labels npz (issue 12, finding 3): declared shapes and inflation are bounded."""

from __future__ import annotations

import io
import time
import zipfile

import numpy as np
import pytest

from sdfprep.datasets.dexycb.reader import _small_npz_member
from sdfprep.errors import DatasetError


def npy_bytes(shape, dtype, payload: bytes) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape})
    return buf.getvalue() + payload


def npz(path, members: dict):
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(f"{name}.npy", data)
    return path


def test_huge_declared_shape_is_refused_before_allocation(tmp_path):
    p = npz(tmp_path / "labels_000000.npz",
            {"pose_y": npy_bytes((10**9, 3, 4), "<f8", b"\0" * 96)})
    with zipfile.ZipFile(p) as z, pytest.raises(DatasetError, match="at most"):
        _small_npz_member(z, "pose_y", p)


def test_inflating_member_is_read_only_as_far_as_its_header_says(tmp_path):
    p = npz(tmp_path / "labels_000000.npz",
            {"pose_m": npy_bytes((1, 51), "<f4", b"\0" * (200 << 20))})  # 200 MB of zeros
    assert p.stat().st_size < 1 << 20
    t = time.perf_counter()
    with zipfile.ZipFile(p) as z, pytest.raises(DatasetError, match="header declares"):
        _small_npz_member(z, "pose_m", p)
    assert time.perf_counter() - t < 1.0


def test_object_dtype_is_refused_and_normal_arrays_load(tmp_path):
    p = npz(tmp_path / "labels_000000.npz",
            {"joint_3d": npy_bytes((1, 21, 3), "|O", b"\0" * 8),
             "pose_m": npy_bytes((1, 51), "<f4", np.arange(51, dtype="<f4").tobytes())})
    with zipfile.ZipFile(p) as z:
        with pytest.raises(DatasetError, match="numeric"):
            _small_npz_member(z, "joint_3d", p)
        np.testing.assert_array_equal(_small_npz_member(z, "pose_m", p),
                                      np.arange(51, dtype=np.float32).reshape(1, 51))
