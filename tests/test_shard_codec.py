"""The shard's point encoding and block-table check, unit by unit (issue 17).

Expected values are written out by hand from the format's definition (docs/format.md:
int32 multiples of the quantum, rounded to nearest; the positive blocks' own SDF never
stored as 0 or below; blocks ``[start, stop)`` on chunk boundaries, in order), not computed
with sdfprep. Fast: no build, no HDF5 file (the builds in test_build.py cover the writer).
"""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep.errors import DatasetError
from sdfprep.store import (
    POINT_CHUNK_ROWS,
    decode_points,
    encode_points,
    keep_positive_sign,
    validate_block_rows,
)

Q = 1e-6  # the 1um storage quantum


def test_encode_rounds_to_the_nearest_quantum():
    pts = np.array([[1.4e-6, 1.6e-6, -1.4e-6, -1.6e-6, 0.5],
                    [2.6e-6, -2.6e-6, 0.0, 1e-9, -0.25]])
    got = encode_points(pts, np.int32, Q)
    assert got.dtype == np.int32
    np.testing.assert_array_equal(got, [[1, 2, -1, -2, 500_000], [3, -3, 0, 0, -250_000]])
    assert encode_points(pts, np.int32, 1e-3).tolist()[0] == [0, 0, 0, 0, 500]


def test_encode_divides_in_float64():
    """float32 points are scaled in float64: dividing in float32 moves values near a half
    quantum to the other integer."""
    pts = np.random.default_rng(0).uniform(-0.3, 0.3, (4000, 5)).astype(np.float32)
    exact = np.rint(pts.astype(np.float64) * 1e6)  # reference: float64, multiplied not divided
    np.testing.assert_array_equal(encode_points(pts, np.int32, Q), exact)


def test_encode_float_storage_and_non_finite_values():
    pts = np.array([[0.1, -0.2, 0.3, 1e-7, -1e-7]])
    f32 = encode_points(pts, np.float32, Q)
    assert f32.dtype == np.float32
    np.testing.assert_array_equal(f32, pts.astype(np.float32))
    f16 = encode_points(pts, np.float16, Q)
    assert f16.dtype == np.float16
    np.testing.assert_array_equal(f16, pts.astype(np.float16))
    for bad in (np.nan, np.inf, -np.inf):
        p = pts.copy()
        p[0, 2] = bad
        for dtype in (np.int32, np.float32):
            with pytest.raises(ValueError, match="non-finite"):
                encode_points(p, dtype, Q)


def _blocks():
    """Rows of the four blocks hand_pos 3, hand_neg 2, obj_pos 3, obj_neg 2."""
    col3 = [0, -1, 5, 0, -2, 0, 0, 4, 0, -3]
    col4 = [0, 0, 6, 0, 0, 0, -1, 7, 0, -4]
    s = np.zeros((10, 5), np.int32)
    s[:, 0] = np.arange(10)  # the other columns must not change
    s[:, 3], s[:, 4] = col3, col4
    return s


def test_keep_positive_sign_integer_storage():
    s = _blocks()
    keep_positive_sign(s, [3, 2, 3, 2])
    # hand_pos rows 0-2, column 3: 0, -1 -> 1 (one quantum); obj_pos rows 5-7, column 4
    assert s[:, 3].tolist() == [1, 1, 5, 0, -2, 0, 0, 4, 0, -3]
    assert s[:, 4].tolist() == [0, 0, 6, 0, 0, 1, 1, 7, 0, -4]
    assert s[:, 0].tolist() == list(range(10))


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_keep_positive_sign_float_storage(dtype):
    s = (_blocks() * 1e-3).astype(dtype)  # metres: positive values below 1 stay
    keep_positive_sign(s, [3, 2, 3, 2])
    tiny = np.finfo(dtype).smallest_subnormal
    assert tiny > 0
    np.testing.assert_array_equal(s[:3, 3], np.array([tiny, tiny, 0.005], dtype))
    np.testing.assert_array_equal(s[5:8, 4], np.array([tiny, tiny, 0.007], dtype))
    np.testing.assert_array_equal(s[3:5, 3], np.array([0, -0.002], dtype))  # negative blocks
    np.testing.assert_array_equal(s[8:, 4], np.array([0, -0.004], dtype))


def test_decode_integer_and_float_storage():
    stored = np.array([[1, -2, 500_000, 0, -1_234_567]], np.int32)
    got = decode_points(stored, Q)
    assert got.dtype == np.float32
    want = np.array([1e-6, -2e-6, 0.5, 0.0, -1.234567])
    np.testing.assert_allclose(got[0], want, rtol=2 ** -23, atol=0)  # one float32 ulp
    np.testing.assert_array_equal(stored, [[1, -2, 500_000, 0, -1_234_567]])  # input intact
    f16 = np.array([[0.5, -0.25, 1.0, 0.0, 2.0]], np.float16)
    out = decode_points(f16, Q)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, [[0.5, -0.25, 1.0, 0.0, 2.0]])


C = POINT_CHUNK_ROWS


def _valid():
    """Two samples in 6 chunks: blocks touching, an empty one, the last ending at n."""
    return np.array([
        [[0, 10], [C, 2 * C], [2 * C, 2 * C], [2 * C, 2 * C + 7]],
        [[3 * C, 3 * C + 1], [4 * C, 4 * C + 3], [5 * C, 5 * C], [5 * C, 6 * C]],
    ])


def test_validate_block_rows_accepts_valid_layouts():
    n = 6 * C
    for dtype in (np.int64, np.int32, np.uint32):
        got = validate_block_rows(_valid().astype(dtype), n, "shard-x.h5")
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, _valid())
    assert validate_block_rows(np.zeros((0, 4, 2), np.int64), 0, "w").shape == (0, 4, 2)


EDITS = {
    "negative start": ((1, 0, 0), -C),
    "start after stop": ((1, 1, 1), 4 * C - 1),
    "stop past the end": ((1, 3, 1), 6 * C + 1),
    "off a chunk boundary": ((1, 2, 0), 5 * C + 1),
    "overlapping blocks": ((1, 0, 1), 4 * C + 1),
    "overlapping later blocks": ((1, 1, 1), 5 * C + 1),
}


@pytest.mark.parametrize("name", list(EDITS))
def test_validate_block_rows_names_the_first_bad_row(name):
    index, value = EDITS[name]
    b = _valid()
    b[index] = value
    if name == "off a chunk boundary":
        b[1, 1, 1] = 4 * C + 3  # stays in order
    with pytest.raises(DatasetError, match=r"shard-x\.h5: block_rows of sample row 1 "):
        validate_block_rows(b, 6 * C, "shard-x.h5")
    two_bad = b.copy()
    two_bad[0] = b[1]
    with pytest.raises(DatasetError, match="sample row 0 "):
        validate_block_rows(two_bad, 6 * C, "w")


@pytest.mark.parametrize("bad", [np.zeros((2, 4), np.int64), np.zeros((2, 3, 2), np.int64),
                                 np.zeros((2, 4, 3), np.int64), np.zeros((2, 4, 2), np.float64)])
def test_validate_block_rows_refuses_other_shapes_and_dtypes(bad):
    with pytest.raises(DatasetError, match="block_rows must be"):
        validate_block_rows(bad, 6 * C, "w")
