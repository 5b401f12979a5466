"""Property tests (hypothesis): exact distances and signs on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sdfprep import signed_distance
from sdfprep.geometry.distance import closest_point_on_triangles

from . import geometry_fixtures as fx

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

coords = arrays(np.float64, (4, 3), elements=st.floats(-1.0, 1.0, allow_nan=False,
                                                       allow_infinity=False, width=64))


@given(coords)
@settings(max_examples=300, deadline=None)
def test_closest_point_on_a_triangle_matches_libigl(c):
    tri, p = c[:3], c[3]
    assume(np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0])) > 1e-6)
    ours = closest_point_on_triangles(p[None], tri[None])[0]
    sq, _, _ = igl.point_mesh_squared_distance(p[None], tri, np.array([[0, 1, 2]]))
    assert abs(np.linalg.norm(p - ours) - np.sqrt(sq[0])) < 1e-9
    # the closest point lies on the triangle: barycentric coordinates in [0, 1]
    A = np.column_stack([tri[1] - tri[0], tri[2] - tri[0]])
    uv, *_ = np.linalg.lstsq(A, ours - tri[0], rcond=None)
    assert uv.min() > -1e-7 and uv.sum() < 1 + 1e-7


@given(ext=arrays(np.float64, 3, elements=st.floats(0.05, 2.0)),
       centre=arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)),
       seed=st.integers(0, 2**31 - 1))
@settings(max_examples=25, deadline=None)
def test_random_boxes_exact_sdf(ext, centre, seed):
    v, f = fx.box(tuple(ext), tuple(centre))
    p = centre + fx.rng(seed).uniform(-1.5, 1.5, (500, 3)) * ext
    d = signed_distance(v, f, p)
    ref = fx.box_sdf(p, tuple(ext), tuple(centre))
    assert np.max(np.abs(d - ref)) <= 1e-6 * np.linalg.norm(ext)
