"""Contact measures against configurations with known answers (metres)."""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep import contact_measures, mesh_mesh_distance, vertex_vertex_distance

from . import geometry_fixtures as fx


def test_separated_boxes_exact_distances():
    a = fx.box((0.1, 0.1, 0.1))
    b = fx.box((0.1, 0.1, 0.1), centre=(0.103, 0.02, 0.0))  # 3 mm gap, 2 cm shift in y
    r = contact_measures(*a, *b)
    assert r.mesh_distance == pytest.approx(0.003, abs=1e-9)
    assert r.vertex_distance == pytest.approx(np.hypot(0.003, 0.02), abs=1e-9)
    assert not r.intersecting and r.penetration_depth == 0.0


def test_vertex_distance_upper_bounds_mesh_distance():
    a = fx.sphere(2, radius=0.04)
    b = fx.box((0.05, 0.05, 0.05), centre=(0.07, 0.01, 0.0))
    d_mesh, inter = mesh_mesh_distance(*a, *b)
    assert not inter
    assert vertex_vertex_distance(a[0], b[0]) >= d_mesh > 0


def test_penetration_depth():
    obj = fx.box((0.1, 0.1, 0.1))
    hand = fx.box((0.02, 0.02, 0.02), centre=(0.05 + 0.01 - 0.004, 0.0, 0.0))  # 4 mm deep
    r = contact_measures(*hand, *obj)
    assert r.intersecting and r.mesh_distance == 0.0
    assert r.penetration_depth == pytest.approx(0.004, abs=1e-9)


def test_hand_entirely_inside_object():
    obj = fx.box((0.1, 0.1, 0.1))
    hand = fx.box((0.02, 0.02, 0.02), centre=(0.01, 0.0, 0.0))
    r = contact_measures(*hand, *obj)
    assert r.intersecting and r.mesh_distance == 0.0  # surfaces apart, solids overlap
    # deepest hand vertex (0, +-0.01, +-0.01) is 4 cm from the object's nearest face
    assert r.penetration_depth == pytest.approx(0.04, abs=1e-9)
    assert r.object_penetration_depth == 0.0
