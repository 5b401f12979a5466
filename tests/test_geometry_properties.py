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
       quat=arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)),
       stored=st.sampled_from(["single", "doubled", "flipped"]),
       seed=st.integers(0, 2**31 - 1))
@settings(max_examples=60, deadline=None)
def test_random_boxes_exact_sdf(ext, centre, quat, stored, seed):
    """Boxes of any size, position and orientation, stored single-sided, with every triangle
    doubled (ShapeNet's two-sided faces) or with a flipped face: the exact analytic SDF."""
    assume(np.linalg.norm(quat) > 1e-3)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(quat / np.linalg.norm(quat)).as_matrix()
    v0, f = fx.box(tuple(ext))
    v = v0 @ R.T + centre
    g = fx.rng(seed)
    if stored == "doubled":
        v = np.vstack([v, v])
        twins = f[:, ::-1] + len(v0)
        f = np.vstack([f, twins])[g.permutation(2 * len(f))]
    elif stored == "flipped":
        f = f.copy()
        k = g.integers(len(f))
        f[k] = f[k, ::-1]
    local = g.uniform(-1.5, 1.5, (500, 3)) * ext
    p = local @ R.T + centre
    d = signed_distance(v, f, p)
    ref = fx.box_sdf(local, tuple(ext))
    assert np.max(np.abs(d - ref)) <= 1e-9 * np.linalg.norm(ext) + 1e-12
