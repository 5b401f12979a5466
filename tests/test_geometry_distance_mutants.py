"""Small exact checks of sdfprep/geometry/distance.py, written against the survivors of its
mutation run (issue 17, docs/testing.md "Mutation testing"). References are independent of the
code under test: hand-worked values, bit-by-bit interleaving in Python, brute force, libigl."""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep.geometry.distance import (
    CertifiedDistance,
    TriangleScene,
    _spread_bits,
    closest_point_on_triangles,
    spatial_order,
)

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")


def interleave_reference(x: int) -> int:
    """Bit i of x (i < 21) moved to bit 3 i; the higher bits dropped."""
    return sum(((x >> i) & 1) << (3 * i) for i in range(21))


def morton_reference(q: np.ndarray) -> list[int]:
    return [interleave_reference(int(a)) | interleave_reference(int(b)) << 1
            | interleave_reference(int(c)) << 2 for a, b, c in q]


def test_spread_bits_matches_bitwise_interleaving():
    g = np.random.default_rng(0)
    xs = [0, 1, 2, 3, 0x1FFFFF, 0x200000, 0x3FFFFF, 2**63 + 5, 2**64 - 1]
    xs += [1 << k for k in range(64)]
    xs += [int(v) for v in g.integers(0, 2**63, 300, dtype=np.uint64)]
    xs += [int(v) for v in g.integers(0, 2**21, 300, dtype=np.uint64)]
    got = _spread_bits(np.array(xs, np.uint64))
    assert got.dtype == np.uint64
    assert [int(v) for v in got] == [interleave_reference(x) for x in xs]


@pytest.mark.parametrize("bits,size", [(3, 1.0), (10, 1.0), (21, 1.0), (10, 1e-4), (4, 1e-3)])
def test_spatial_order_sorts_by_the_morton_code(bits, size):
    g = np.random.default_rng(bits)
    p = (g.uniform(-2.0, 5.0, (400, 3)) * [1.0, 0.3, 2.0] + [100.0, -7.0, 0.0]) * size
    order = spatial_order(p, bits) if bits != 10 else spatial_order(p)
    assert order.dtype == np.int64 and sorted(order.tolist()) == list(range(len(p)))
    lo, hi = p.min(axis=0), p.max(axis=0)
    # the grid cell of each point on 2**bits - 1 steps per axis, in exact rationals
    q = np.floor((p - lo) / (hi - lo) * (2**bits - 1)).astype(np.int64)
    code = np.array(morton_reference(q), dtype=object)
    assert all(code[order][1:] >= code[order][:-1])
    # the code is the order: sorting by the reference code gives the same sequence of codes
    assert code[order].tolist() == sorted(code.tolist())


def test_spatial_order_on_a_flat_set_small_sets_and_ints():
    # z constant: no division by zero, the order is the 2-D Morton order of x, y
    x, y = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
    p = np.c_[x.ravel(), y.ravel(), np.full(16, 3)]  # integer coordinates
    order = spatial_order(p, bits=2)
    q = np.c_[p[:, :2], np.zeros(16, np.int64)]
    code = morton_reference(q)
    assert [code[i] for i in order] == sorted(code)
    assert len(set(code)) == 16  # 4 x 4 cells, one point each: the order is unique
    assert spatial_order(np.zeros((0, 3))).tolist() == []
    assert spatial_order(np.ones((1, 3))).tolist() == [0]
    assert spatial_order(np.array([[1.0, 0, 0], [0.0, 0, 0]])).tolist() == [1, 0]


UNIT = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # a, b, c


@pytest.mark.parametrize("tri", [UNIT, UNIT[[1, 2, 0]], UNIT[[2, 0, 1]], UNIT[[0, 2, 1]]])
def test_closest_point_in_every_region(tri):
    """One point in each of the seven regions of the triangle (x, y >= 0, x + y <= 1), closest
    points worked out by hand; the corner order must not matter."""
    cases = [  # point, closest
        ([-1.0, -2.0, 0.5], [0.0, 0.0, 0.0]),    # vertex (0, 0)
        ([3.0, -0.5, -1.0], [1.0, 0.0, 0.0]),    # vertex (1, 0)
        ([-0.5, 3.0, 2.0], [0.0, 1.0, 0.0]),     # vertex (0, 1)
        ([0.25, -1.0, 0.3], [0.25, 0.0, 0.0]),   # edge y = 0
        ([-2.0, 0.7, -0.1], [0.0, 0.7, 0.0]),    # edge x = 0
        ([1.0, 0.5, 0.2], [0.75, 0.25, 0.0]),    # edge x + y = 1
        ([0.2, 0.3, -0.4], [0.2, 0.3, 0.0]),     # interior
        ([0.6, 0.1, 0.0], [0.6, 0.1, 0.0]),      # on the face
    ]
    p = np.array([c[0] for c in cases])
    want = np.array([c[1] for c in cases])
    got = closest_point_on_triangles(p, np.broadcast_to(tri, (len(p), 3, 3)))
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, want, atol=1e-15)
    # one at a time gives the same (the masks of earlier regions must not leak)
    for i in range(len(p)):
        np.testing.assert_allclose(closest_point_on_triangles(p[i:i + 1], tri[None])[0],
                                   want[i], atol=1e-15)


def test_closest_point_matches_libigl_on_a_mixed_batch_and_keeps_long_double():
    g = np.random.default_rng(3)
    tri = g.normal(size=(500, 3, 3))
    p = g.normal(size=(500, 3)) * 2
    got = closest_point_on_triangles(p, tri)
    for i in range(0, 500, 7):
        sq, _, c = igl.point_mesh_squared_distance(p[i:i + 1], tri[i], np.array([[0, 1, 2]]))
        np.testing.assert_allclose(got[i], c[0], atol=1e-12)
    wide = closest_point_on_triangles(p[:5].astype(np.longdouble), tri[:5])
    assert wide.dtype == np.longdouble
    np.testing.assert_allclose(wide.astype(np.float64), got[:5], atol=1e-12)
    f32 = closest_point_on_triangles(p[:5].astype(np.float32), tri[:5].astype(np.float32))
    assert f32.dtype == np.float64


@pytest.mark.filterwarnings("error")  # 0/0 and x/0 of degenerate triangles raise no warning
def test_closest_point_on_degenerate_triangles():
    p = np.array([[0.5, 1.0, 0.0], [1.5, -1.0, 0.0], [-1.0, 0.0, 0.0], [3.0, 1.0, 0.0],
                  [1.0, 1.0, 1.0]])
    seg = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    want = np.array([[0.5, 0, 0], [1.5, 0, 0], [0, 0, 0], [2, 0, 0], [1, 0, 0]])
    for perm in ([0, 1, 2], [1, 0, 2], [0, 2, 1], [2, 1, 0], [1, 2, 0], [2, 0, 1]):
        tri = np.broadcast_to(np.array(seg)[perm], (5, 3, 3))
        np.testing.assert_allclose(closest_point_on_triangles(p, tri), want, atol=1e-15)
    point = np.broadcast_to(np.array([[1.0, 2.0, 3.0]] * 3), (5, 3, 3))
    np.testing.assert_allclose(closest_point_on_triangles(p, point), [[1.0, 2.0, 3.0]] * 5)
    # repeated last corner: the segment a-b
    tri = np.broadcast_to(np.array([[0.0, 0, 0], [2.0, 0, 0], [2.0, 0, 0]]), (5, 3, 3))
    np.testing.assert_allclose(closest_point_on_triangles(p, tri),
                               [[0.5, 0, 0], [1.5, 0, 0], [0, 0, 0], [2, 0, 0], [1, 0, 0]])


@pytest.mark.filterwarnings("error")
def test_closest_point_nan_fallback_is_on_the_nearest_edge():
    """a == b: the edge a-b gives 0/0; the fallback takes the closest point of the nearest of
    the three edges (here the segment a-c, worked out by hand), for each point of the batch
    separately, mixed with regular triangles. (It used to take the nearest corner: distance
    sqrt(2) instead of 1 for the last point.)"""
    tri = np.array([[[0.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0]]] * 4
                   + [[[0.0, 0, 0], [1.0, 0, 0], [0.0, 1.0, 0]]])
    p = np.array([[0.3, 1.0, 0.0], [1.9, 1.0, 0.0], [0.9, 0.0, 1.0], [-1.0, 2.0, 0.0],
                  [0.2, 0.2, 1.0]])
    got = closest_point_on_triangles(p, tri)
    np.testing.assert_allclose(got, [[0.3, 0, 0], [1.9, 0, 0], [0.9, 0, 0], [0, 0, 0],
                                     [0.2, 0.2, 0]], atol=1e-15)
    one = closest_point_on_triangles(np.array([[1.0, 1.0, 0.0]]), tri[:1])
    np.testing.assert_allclose(one, [[1.0, 0.0, 0.0]], atol=1e-15)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("scale", [1.0, 0.01])
def test_closest_point_nan_fallback_off_the_origin_and_short(scale):
    """The fallback's segments start at a corner away from the origin (a + t (b - a), with
    p - a) and may be shorter than 1 (a zero-length test is `length2 > 0`): the a == b
    triangle of the test above, shrunk and moved; the answers, worked out by hand, move
    with it."""
    off = np.array([3.0, -2.0, 5.0])
    tri = np.array([[[0.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0]]] * 3) * scale + off
    p = np.array([[0.3, 1.0, 0.0], [1.9, -1.0, 0.5], [1.0, 0.0, 1.0]]) * scale + off
    want = np.array([[0.3, 0, 0], [1.9, 0, 0], [1.0, 0, 0]]) * scale + off
    np.testing.assert_allclose(closest_point_on_triangles(p, tri), want, rtol=0,
                               atol=1e-14)


@pytest.mark.skipif(np.finfo(np.longdouble).eps >= np.finfo(np.float64).eps,
                    reason="np.longdouble is float64 here")
def test_closest_point_nan_fallback_compares_in_the_wide_type():
    """Long double input: the fallback's squared distances are compared in long double. The
    point (1e-9, 1, 0) is 1 from the segment a-c (closest point (1e-9, 0, 0)) and
    sqrt(1 + 1e-18) from the corner a = b: equal in float64, where the corner would win."""
    tri = np.array([[[0.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0]]], np.longdouble)
    got = closest_point_on_triangles(np.array([[1e-9, 1.0, 0.0]], np.longdouble), tri)
    assert got.dtype == np.longdouble
    np.testing.assert_allclose(got.astype(np.float64), [[1e-9, 0.0, 0.0]], rtol=1e-12,
                               atol=0)


def far_square(offset):
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, -1.0]]) + offset
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])
    return v, f


def test_certified_distance_far_from_the_origin():
    off = np.array([1e6, -2e6, 3e5])
    v, f = far_square(off)
    cd = CertifiedDistance(v, f)
    np.testing.assert_array_equal(cd.origin, off + [0.5, 0.5, -0.5])
    p = off + np.array([[0.25, 0.75, 1e-7], [0.75, 0.25, 2.0], [3.0, 0.5, 0.0],
                        [0.5, -0.5, -0.5]])
    d, t, c = cd.query(p)
    assert d.dtype == np.float64 and t.dtype == np.int64 and t.shape == (4,)
    assert c.shape == (4, 3)
    # hand-worked: above triangle 1 (0.25, 0.75), above triangle 0, beside the edge x = 1,
    # in front of the third triangle (the plane y = 0 between (0,0,0), (1,0,0), (.5,.5,-1))
    np.testing.assert_allclose(d[:3], [1e-7, 2.0, 2.0], rtol=1e-12, atol=1e-11)
    assert t[0] == 1 and t[1] == 0
    np.testing.assert_allclose(c[:2] - off, [[0.25, 0.75, 0.0], [0.75, 0.25, 0.0]],
                               atol=1e-9)
    sq, _, ref = igl.point_mesh_squared_distance(p - off, v - off, f)
    np.testing.assert_allclose(d, np.sqrt(sq), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c - off, ref, atol=1e-9)
    d0, t0, c0 = cd.query(np.zeros((0, 3)))
    assert d0.shape == (0,) and t0.shape == (0,) and c0.shape == (0, 3)
    assert t0.dtype == np.int64 and d0.dtype == np.float64


#: A flat sliver (height 1.8e-8, length 1.6) and a point 1.4e-6 from it, from the hypothesis
#: test of test_geometry_twins.py (seed=2178, quality_exp=-9): libigl's closest point is
#: 2.1e-8 too far there. The exact distance: rational arithmetic on these float64 values.
SLIVER = np.array([[-0.6317976013467195, 0.045637482864022916, -0.543610438550719],
                   [0.9547054692429131, 0.5202592062972824, -0.49908639510500863],
                   [0.7263220237797474, 0.45193551710467134, -0.5054957906033729]])
SLIVER_POINT = np.array([0.7263207638076455, 0.45193366565022824, -0.505495769006296])
SLIVER_DISTANCE = 1.414218423363147e-06


def exact_segment_distance_sq(p, a, b):
    """Squared distance from p to the segment ab in rational arithmetic."""
    from fractions import Fraction

    p, a, b = ([Fraction(float(x)) for x in y] for y in (p, a, b))
    ab = [b[i] - a[i] for i in range(3)]
    t = sum((p[i] - a[i]) * ab[i] for i in range(3)) / sum(x * x for x in ab)
    t = min(max(t, Fraction(0)), Fraction(1))
    return sum((p[i] - a[i] - t * ab[i]) ** 2 for i in range(3))


#: A point 9.7e-9 from SLIVER's first edge, where libigl's closest point is 0.043 away.
NEAR_EDGE = np.array([-0.31685605596314, 0.13985609233063823, -0.5347718399724062])
NEAR_EDGE_DISTANCE = 9.73965242132428e-09


def test_certified_distance_on_a_flat_sliver_is_right():
    """libigl's closest point on a flat sliver (quality 1.1e-8) is far off near it; sdfprep
    also searches the sliver's edges, so it finds the right distance, in every vertex order
    (the correcting edge in each place), and returns the closest point it measured."""
    f = np.array([[0, 1, 2]])
    edge = min(exact_segment_distance_sq(SLIVER_POINT, SLIVER[i], SLIVER[(i + 1) % 3])
               for i in range(3))
    # every point of the triangle is within its height (1.8e-8) of an edge
    assert SLIVER_DISTANCE <= float(edge) ** 0.5 <= SLIVER_DISTANCE + 1.9e-8
    bound = 1e-6 * SLIVER_DISTANCE + 1e-10 * np.ptp(SLIVER)  # the sliver test's; measured 2e-12
    for face in ([0, 1, 2], [1, 2, 0], [2, 0, 1]):
        d, t, c = CertifiedDistance(SLIVER, np.array([face])).query(SLIVER_POINT[None])
        assert abs(d[0] - SLIVER_DISTANCE) <= bound and t[0] == 0
        np.testing.assert_allclose(np.linalg.norm(c[0] - SLIVER_POINT), d[0], rtol=1e-9)
    sq, _, _ = igl.point_mesh_squared_distance(SLIVER_POINT[None], SLIVER, f)
    assert np.sqrt(sq[0]) - SLIVER_DISTANCE > 1e-8  # what the edges correct (libigl 2.6.3)
    sq, _, _ = igl.point_mesh_squared_distance(NEAR_EDGE[None], SLIVER, f)
    assert np.sqrt(sq[0]) > 0.04
    d, _, _ = CertifiedDistance(SLIVER, f).query(NEAR_EDGE[None])
    assert abs(d[0] - NEAR_EDGE_DISTANCE) <= 1e-6 * NEAR_EDGE_DISTANCE + 1e-10 * np.ptp(SLIVER)


def test_a_sliver_too_far_for_libigl_is_still_found():
    """With a second triangle 0.01 from the point, libigl's search returns that one (its
    distance to the sliver comes out as 0.043); sdfprep returns the sliver and 9.7e-9."""
    n = np.cross(SLIVER[1] - SLIVER[0], SLIVER[2] - SLIVER[0])
    n /= np.linalg.norm(n)
    other = NEAR_EDGE + 0.01 * n + np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]])
    v = np.vstack([SLIVER, other])
    f = np.array([[0, 1, 2], [3, 4, 5]])
    assert np.linalg.norm(other[0] - NEAR_EDGE) < 0.011  # its corner is 0.01 away
    sq, tri, _ = igl.point_mesh_squared_distance(NEAR_EDGE[None], v, f)
    assert tri[0] == 1 and np.sqrt(sq[0]) > 1e-3  # libigl misses the sliver
    d, t, c = CertifiedDistance(v, f).query(NEAR_EDGE[None])
    assert t[0] == 0
    assert abs(d[0] - NEAR_EDGE_DISTANCE) <= 1e-6 * NEAR_EDGE_DISTANCE + 1e-10 * np.ptp(v)


def test_sliver_edges_are_the_edges_of_thin_triangles_once():
    """Quality = 2 area / longest edge^2 below SLIVER_QUALITY (1e-3; exactly 1e-3 is not a
    sliver), whatever the triangle's size and position; zero-area and point triangles
    included, without a floating-point warning; each undirected edge once, owned by its first
    sliver."""
    import warnings

    from sdfprep.geometry.distance import _sliver_edges
    from sdfprep.tolerances import SLIVER_QUALITY

    assert SLIVER_QUALITY == 1e-3
    base = 2.0  # quality = height / base for these triangles (the base is the longest edge)
    o = np.array([5.0, -3.0, 1.0])  # off the origin: edge vectors are differences
    v = o + np.array([[0.0, 0, 0], [base, 0, 0], [1.0, 0.9e-3 * base, 0],
                      [1.0, 1.1e-3 * base, 0], [1.0, 0, 0], [9, 9, 9], [0.6, -0.9e-3 * base, 0],
                      [20, 20, 20], [20.001, 20, 20], [20, 20.001, 20]])
    w = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1e-3, 0]])  # quality exactly 1e-3 in float64
    v = np.vstack([v, w])
    f = np.array([[0, 1, 2],   # sliver
                  [0, 1, 3],   # just above the threshold: not a sliver
                  [1, 0, 6],   # sliver sharing edge 0-1 with the first (owned by face 0)
                  [0, 4, 1],   # zero area (collinear)
                  [5, 5, 5],   # a point
                  [7, 8, 9],   # tiny and well shaped: not a sliver
                  [10, 11, 12]])  # at the threshold: not a sliver
    assert np.linalg.norm(np.cross(w[1] - w[0], w[2] - w[0])) / 1.0 == SLIVER_QUALITY
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        edges, owner = _sliver_edges(v, f)
    want = [((0, 1), 0), ((1, 2), 0), ((0, 2), 0), ((0, 6), 2), ((1, 6), 2), ((0, 4), 3),
            ((1, 4), 3), ((5, 5), 4)]
    assert [(tuple(e), int(o)) for e, o in zip(edges.tolist(), owner, strict=True)] == want
    assert edges.dtype == np.int64 and owner.dtype == np.int64
    e0, o0 = _sliver_edges(v, f[[1, 5, 6]])
    assert e0.shape == (0, 2) and o0.shape == (0,)
    assert e0.dtype == np.int64 and o0.dtype == np.int64


def test_certified_distance_of_float32_input_is_computed_in_float64():
    """float32 vertices and points: the same as their float64 values (the shift to the mesh's
    frame is made in float64: -1e-7 - 0.5 in float32 is off by 3e-8)."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    f = np.array([[0, 1, 2]])
    p = np.array([[-1e-7, -1e-7, 0.0], [0.2, 0.3, 1e-9]], np.float32)
    d, t, c = CertifiedDistance(v, f).query(p)
    p64 = p.astype(np.float64)
    np.testing.assert_allclose(d, [np.hypot(p64[0, 0], p64[0, 1]), p64[1, 2]], rtol=1e-12)
    np.testing.assert_allclose(c, [[0.0, 0.0, 0.0], [p64[1, 0], p64[1, 1], 0.0]], atol=1e-15)


def test_certified_distance_takes_float32_points_and_int_faces():
    v, f = far_square(np.array([10.0, 0, 0]))
    cd = CertifiedDistance(v, f.astype(np.int32))
    d, t, _ = cd.query(np.array([[10.5, 0.6, 0.5]], np.float32))
    assert abs(d[0] - 0.5) < 1e-6 and t[0] == 1


def test_triangle_scene_distances_rays_and_hits_far_from_the_origin():
    off = np.array([500.0, 200.0, -300.0])
    v, f = far_square(off)
    s = TriangleScene(v, f)
    np.testing.assert_array_equal(s.origin, off + [0.5, 0.5, -0.5])
    p = off + np.array([[0.25, 0.75, 0.5], [0.75, 0.25, 2.0], [3.0, 0.5, 0.0]])
    for refine in (True, False):
        d, t, c = s.distance(p, threads=1, refine=refine)
        assert t.dtype == np.int64 and c.dtype == np.float64
        np.testing.assert_allclose(d, [0.5, 2.0, 2.0], atol=1e-4 if not refine else 1e-12)
        np.testing.assert_allclose(c - off, [[0.25, 0.75, 0], [0.75, 0.25, 0], [1.0, 0.5, 0]],
                                   atol=1e-4 if not refine else 1e-12)
        assert t[:2].tolist() == [1, 0]
    assert s.closest_triangle(p[:2]).tolist() == [1, 0]
    assert s.closest_triangle(p[:2], threads=2).tolist() == [1, 0]
    # rays down the z axis: through triangle 1, through 0 and then the third (slanted) one
    o = off + np.array([[0.25, 0.75, 5.0], [0.5, 0.1, 5.0], [7.0, 7.0, 5.0]])
    dirs = np.tile([0.0, 0.0, -1.0], (3, 1))
    rays, tris = s.list_intersections(o, dirs, threads=1)
    assert rays.dtype == np.int64 and tris.dtype == np.int64
    assert sorted(zip(rays.tolist(), tris.tolist(), strict=True)) == [(0, 1), (1, 0), (1, 2)]
    ids = s.first_hits(o, dirs)
    assert ids.dtype == np.int64 and ids.tolist() == [1, 0, -1]
    ids, u, w = s.first_hits(o, dirs, threads=1, with_uv=True)
    assert ids.tolist() == [1, 0, -1]
    # barycentric (u, v) of the hit (0.25, 0.75) in triangle (0,0)-(1,1)-(0,1): p = a + u ab +
    # v ac with ab = (1, 1), ac = (0, 1): u = 0.25, v = 0.5
    assert abs(u[0] - 0.25) < 1e-6 and abs(w[0] - 0.5) < 1e-6
    # and the hit (0.5, 0.1) in triangle (0,0)-(1,0)-(1,1): u = 0.4, v = 0.1
    assert abs(u[1] - 0.4) < 1e-6 and abs(w[1] - 0.1) < 1e-6


def test_triangle_scene_distance_refines_by_default():
    """The default is the float64 closest point on the BVH's triangle: exact here, where the
    float32 closest point is off by ~1e-8."""
    off = np.array([0.1, 0.2, 0.3])
    v, f = far_square(off)
    s = TriangleScene(v, f)
    p = off + np.array([[0.3141592653589793, 0.2718281828459045, 0.5772156649015329]])
    d, t, c = s.distance(p)
    assert t.tolist() == [0]
    np.testing.assert_allclose(c, p * [1, 1, 0] + [0, 0, off[2]], rtol=0, atol=1e-15)
    assert abs(d[0] - 0.5772156649015329) < 1e-15
    d32, _, c32 = s.distance(p, refine=False)
    assert np.abs(c32 - c).max() > 1e-12  # the float32 point: what the default must not be


def test_spatial_order_of_float32_points_uses_float64_cells():
    """21 bits per axis: float32 arithmetic would misplace points near cell boundaries."""
    g = np.random.default_rng(7)
    p = g.uniform(-1.0, 3.0, (3000, 3)).astype(np.float32)
    order = spatial_order(p, bits=21)
    p64 = p.astype(np.float64)
    lo, hi = p64.min(axis=0), p64.max(axis=0)
    q = np.floor((p64 - lo) * ((2**21 - 1) / (hi - lo))).astype(np.int64)
    code = morton_reference(q)
    assert [code[i] for i in order] == sorted(code)
    # a float32 x whose cell is 1 in float64 (x (2^21 - 1) = 1.99999997) and 2 in float32
    # arithmetic: its code (cells (1, 0, 0): 1) must come before (1, 1, 0)'s (3)
    x = np.float32(2 / 2097151)
    b = np.float32(1.5 / 2097151)
    p = np.array([[0, 0, 0], [1, 1, 1], [x, 0, 0], [b, b, 0]], np.float32)
    assert np.floor(np.float64(x) * 2097151) == 1 and np.floor(x * np.float32(2097151)) == 2
    assert spatial_order(p, bits=21).tolist() == [0, 2, 3, 1]


def test_closest_point_takes_the_widest_input_type():
    """Long double corners with float64 points give long double; float32 corners are used at
    their float64 values (edge vectors in float32 would be rounded)."""
    g = np.random.default_rng(11)
    tri = g.normal(size=(40, 3, 3))
    p = g.normal(size=(40, 3))
    wide = closest_point_on_triangles(p, tri.astype(np.longdouble))
    assert wide.dtype == np.longdouble
    tri32 = (tri + [1.0 / 3.0, 100.0, 0.1]).astype(np.float32)
    got = closest_point_on_triangles(p, tri32)
    assert got.dtype == np.float64
    t64 = tri32.astype(np.float64)
    for i in range(len(p)):
        _, _, c = igl.point_mesh_squared_distance(p[i:i + 1], t64[i], np.array([[0, 1, 2]]))
        np.testing.assert_allclose(got[i], c[0], rtol=0, atol=1e-12)
