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


# ----------------------------------------------------------------------------- mutation kills
# The rule, the threshold boundary and containment in both directions (issue 17; answers
# worked out from the box and sphere geometry by hand).
def test_contact_rule_and_threshold_boundary():
    from sdfprep.errors import ConfigError
    from sdfprep.geometry.contact import ContactDistances, contact_distance, in_contact

    assert contact_distance("mesh", 0.002, 0.007) == 0.002
    assert contact_distance("vertex", 0.002, 0.007) == 0.007
    assert type(contact_distance("vertex", np.float32(0.5), 1)) is float
    with pytest.raises(ConfigError):
        contact_distance("Mesh", 0.0, 0.0)
    assert in_contact("mesh", 0.005, 1.0, 0.005)  # at most the threshold
    assert not in_contact("mesh", 0.0050001, 0.0, 0.005)
    assert in_contact("vertex", 1.0, 0.004, 0.005) and not in_contact("vertex", 0.0, 0.006, 0.005)
    assert not in_contact("mesh", float("nan"), 0.0, 0.005)  # never measured
    for flags, inter in [((False, False, False), False), ((True, False, False), True),
                         ((False, True, False), True), ((False, False, True), True)]:
        d = ContactDistances(0.003, 0.008, *flags)
        assert d.intersecting is inter
        assert d.distance("vertex") == 0.008 and d.distance("mesh") == 0.003
        assert d.in_contact("mesh", 0.004) and not d.in_contact("vertex", 0.004)


def test_contains_point_box_and_solid():
    from sdfprep.geometry.contact import contains_point

    v, f = fx.sphere(3, radius=0.05)
    assert contains_point(v, f, [0.0, 0.0, 0.0])
    assert contains_point(v, f[:, ::-1], [0.01, -0.02, 0.0])  # either orientation
    assert not contains_point(v, f, [0.049, 0.049, 0.0])  # in the box, outside the ball
    assert not contains_point(v, f, [0.0, 0.0, 0.0501])  # past the box on one axis only
    assert not contains_point(v, f, [-0.06, 0.0, 0.0])
    bv, bf = fx.box((0.1, 0.1, 0.1))
    assert contains_point(bv, bf, [0.0499, -0.0499, 0.0499])  # just inside a corner
    # a soup is never said to contain a point outside its box: two stacked unit squares 1 mm
    # apart have a winding number of ~ +-1 just below and just above the pair
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    sv = np.vstack([sq, sq + [0.0, 0.0, 0.001]])
    sf = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    for z in (-1e-4, 0.0011):
        assert not contains_point(sv, sf, [0.5, 0.5, z]), z
        # the box is per axis: lifted to z = 5, the pair's box starts above its x and y minima
        assert not contains_point(sv + [0.0, 0.0, 5.0], sf, [0.5, 0.5, 5.0 + z]), z


def test_object_inside_hand_is_contact_with_its_depth():
    hand = fx.box((0.1, 0.1, 0.1))
    obj = fx.box((0.02, 0.02, 0.02), centre=(0.01, 0.0, 0.0))
    r = contact_measures(*hand, *obj)
    assert r.object_in_hand and not r.hand_in_object and not r.surfaces_intersect
    assert r.intersecting and r.mesh_distance == 0.0
    # deepest object vertex (0, +-0.01, +-0.01) is 4 cm from the hand's nearest face
    assert r.object_penetration_depth == pytest.approx(0.04, abs=1e-9)
    assert r.penetration_depth == 0.0
    assert r.vertex_distance == pytest.approx(np.linalg.norm([0.03, 0.04, 0.04]), abs=1e-9)
    d = r.as_dict()
    assert d["intersecting"] is True and d["object_penetration_depth"] == r.object_penetration_depth
    crossing = contact_measures(*fx.box((0.1, 0.1, 0.1)),
                                *fx.box((0.04, 0.04, 0.04), centre=(0.06, 0.0, 0.0)))
    assert crossing.surfaces_intersect
    # containment is not tested when the surfaces cross: False, not unknown
    assert crossing.object_in_hand is False and crossing.hand_in_object is False
    # surfaces cross: the small box's near corners are 1 cm inside the big one; no corner
    # of the big box is inside the small one
    assert crossing.object_penetration_depth == pytest.approx(0.01, abs=1e-9)
    assert crossing.penetration_depth == 0.0


def test_soup_does_not_contain_a_mesh_outside_its_box():
    """Two stacked unit squares 1 mm apart (winding number ~1 just below them) and a small
    closed box 0.1 mm below them: no containment either way round, whatever the soup is."""
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    sv = np.vstack([sq, sq + [0.0, 0.0, 0.001]])
    sf = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    bv, bf = fx.box((1e-5, 1e-5, 1e-5), centre=(0.5, 0.5, -1e-4))
    for r in (contact_measures(bv, bf, sv, sf), contact_measures(sv, sf, bv, bf)):
        assert not r.surfaces_intersect and not r.intersecting
        assert r.hand_in_object is False and r.object_in_hand is False
        assert r.mesh_distance == pytest.approx(1e-4 - 5e-6, abs=1e-9)
