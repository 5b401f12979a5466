"""Small exact checks of sdfprep/geometry/winding.py, written against the survivors of its
mutation run (issue 17, docs/testing.md "Mutation testing"). References are independent of the
code under test: solid angles worked out analytically, libigl's winding numbers, and a
scripted stand-in for the ray scene whose crossing counts are chosen by the test."""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep.geometry.winding import (
    RAY_DIRECTIONS,
    PatchedWinding,
    _patch_lies_on_mesh,
    exact_winding_numbers,
    fast_winding_numbers,
    hierarchical_exact_winding_numbers,
    ray_winding_numbers,
)

from . import geometry_fixtures as fx

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

SQUARE_V = np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])  # counter-clockwise seen from +z: normal +z


def square_winding(d):
    """Winding number of SQUARE at (0, 0, d): the solid angle of a 2 x 2 square seen from
    distance |d| on its axis is 4 asin(1 / (1 + d^2)); negative in front of the face."""
    return -np.sign(d) * 4.0 * np.arcsin(1.0 / (1.0 + d * d)) / (4.0 * np.pi)


@pytest.mark.parametrize("batch_elems", [1, 3, 4, 5, 4_000_000])
def test_exact_winding_of_a_square_on_its_axis(batch_elems):
    d = np.array([0.3, -0.3, 2.0, -5.0, 1e-3, 40.0, -0.7])
    p = np.c_[np.zeros((len(d), 2)), d]
    got = exact_winding_numbers(SQUARE_V, SQUARE_F, p, batch_elems=batch_elems)
    assert got.dtype == np.float64 and got.shape == (len(d),)
    np.testing.assert_allclose(got, square_winding(d), rtol=1e-12, atol=1e-15)
    # and of each triangle alone: half of it by symmetry
    np.testing.assert_allclose(exact_winding_numbers(SQUARE_V, SQUARE_F[:1], p, batch_elems),
                               square_winding(d) / 2, rtol=1e-12, atol=1e-15)


def test_exact_winding_of_a_box_inside_outside_and_reversed():
    v, f = fx.box()
    p = np.array([[0.1, 0.05, -0.1], [2.0, 0.0, 0.0], [0.0, 0.0, 0.29], [0.0, -0.5, 0.0]])
    want = [1.0, 0.0, 1.0, 0.0]
    np.testing.assert_allclose(exact_winding_numbers(v, f, p), want, atol=1e-12)
    np.testing.assert_allclose(exact_winding_numbers(v, f[:, ::-1], p), -np.array(want),
                               atol=1e-12)
    np.testing.assert_allclose(exact_winding_numbers(v.astype(np.float32), f.astype(np.int32),
                                                     p.astype(np.float32)), want, atol=1e-6)
    assert exact_winding_numbers(v, f, np.zeros((0, 3))).shape == (0,)
    g = np.random.default_rng(1)
    q = g.uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(exact_winding_numbers(v, f, q, batch_elems=37),
                               igl.winding_number(v, f.astype(np.int64), q), atol=1e-12)


def test_fast_winding_is_exact_near_the_threshold():
    v, f = fx.open_sphere(3)
    v = v + [30.0, -20.0, 5.0]  # off the origin: centred internally
    g = np.random.default_rng(2)
    p = v[g.integers(0, len(v), 300)] + g.normal(0, 0.05, (300, 3))
    p = np.vstack([p, [30.0, -20.0, 0.9 + 5.0], [30.0, -20.0, 5.0], [40.0, 0.0, 0.0]])
    exact = igl.winding_number(v, f.astype(np.int64), p)
    w, n_exact = fast_winding_numbers(v, f, p)
    assert w.dtype == np.float64 and w.shape == (len(p),)
    assert np.max(np.abs(w - exact)) < 0.05
    # every point whose true winding number is near 0.5 was recomputed exactly
    sure = np.abs(exact - 0.5) < 0.25 - 0.05
    assert sure.sum() > 10
    np.testing.assert_allclose(w[sure], exact[sure], atol=1e-10)
    assert sure.sum() <= n_exact <= (np.abs(exact - 0.5) < 0.25 + 0.05).sum()
    # far from the mesh the approximation is kept (not recomputed): n_exact counts only those
    w2, n2 = fast_winding_numbers(v, f, np.array([[100.0, 0, 0], [-100.0, 0, 0]]))
    assert n2 == 0 and np.all(np.abs(w2) < 1e-3)


def test_hierarchical_winding_edge_cases():
    v, f = fx.box()
    assert hierarchical_exact_winding_numbers(v, f, np.zeros((0, 3))).shape == (0,)
    w = hierarchical_exact_winding_numbers(v, f.astype(np.int32),
                                           np.array([[0.0, 0, 0]], np.float32))
    assert w.dtype == np.float64 and w.shape == (1,) and abs(w[0] - 1.0) < 1e-12


class ScriptedScene:
    """A stand-in for TriangleScene: for ray direction k the crossings of a point are
    counts[k][its id], the id being the point's x coordinate. Triangle 2k has its normal along
    direction k (a crossing +1), triangle 2k + 1 against it (-1)."""

    def __init__(self, counts):
        self.counts = counts
        self.vertices = np.array([[-10.0, -10, -10], [10.0, 10, 10]])
        self.calls = []  # (direction, point ids)
        self.normals = np.vstack([[d, -d] for d in RAY_DIRECTIONS])

    def list_intersections(self, origins, directions, threads=None):
        k = int(np.argmin(np.linalg.norm(RAY_DIRECTIONS - directions[0], axis=1)))
        assert np.allclose(directions, RAY_DIRECTIONS[k])
        ids = origins[:, 0].astype(int)
        assert np.all((np.abs(origins) <= 10).all(axis=1)), "a ray from outside the box"
        self.calls.append((k, ids.tolist()))
        rays, tris = [], []
        for r, i in enumerate(ids):
            n = self.counts[k][i]
            rays += [r] * abs(n)
            tris += [2 * k + (n < 0)] * abs(n)
        # a crossing pair that cancels (enter and leave), so the count is a signed sum
        rays += [0, 0]
        tris += [2 * k, 2 * k + 1]
        return np.array(rays, np.int64), np.array(tris, np.int64)


def points(ids):
    return np.c_[np.asarray(ids, float), np.zeros((len(ids), 2))]


def test_ray_winding_median_and_the_rays_it_casts():
    # per point: the counts of rays 0..4
    table = {0: [1, 1, 1, 1, 1], 1: [1, 0, 0, 5, 5], 2: [2, 1, 1, 1, 1], 3: [-1, -1, 0, 0, 0],
             4: [0, 1, 1, 1, 1], 5: [2, 2, 0, 0, 0], 6: [0, 3, 2, 2, 9]}
    counts = [[table[i][k] for i in range(7)] for k in range(5)]
    s = ScriptedScene(counts)
    p = points(range(7))
    got = ray_winding_numbers(s, s.normals, p, n_rays=3)
    assert got.dtype == np.int64
    # rays 0 and 1 to every point, ray 2 only where they disagree
    assert got.tolist() == [1, 0, 1, -1, 1, 2, 2]
    assert s.calls == [(0, list(range(7))), (1, list(range(7))), (2, [1, 2, 4, 6])]
    s.calls.clear()
    got = ray_winding_numbers(s, s.normals, p, n_rays=5)
    assert got.tolist() == [1, 1, 1, 0, 1, 0, 2]
    assert s.calls[:3] == [(k, list(range(7))) for k in range(3)]
    assert s.calls[3:] == [(3, [1, 2, 3, 4, 5, 6]), (4, [1, 2, 3, 4, 5, 6])]
    s.calls.clear()
    got = ray_winding_numbers(s, s.normals, p, n_rays=1)
    assert got.tolist() == [1, 1, 2, -1, 0, 2, 0] and s.calls == [(0, list(range(7)))]
    s.calls.clear()
    # the default is 3 rays
    assert ray_winding_numbers(s, s.normals, p).tolist() == [1, 0, 1, -1, 1, 2, 2]


def test_ray_winding_casts_no_ray_outside_the_box():
    counts = [[1] * 8 for _ in range(5)]
    s = ScriptedScene(counts)
    p = points([0, 1, 2, 3])
    p[1] = [1.0, 11.0, 0.0]   # outside the box in y
    p[3] = [3.0, 0.0, -12.0]  # outside in z
    got = ray_winding_numbers(s, s.normals, p, n_rays=3)
    assert got.tolist() == [1, 0, 1, 0]
    assert s.calls == [(0, [0, 2]), (1, [0, 2])]
    s.calls.clear()
    got = ray_winding_numbers(s, s.normals, points([20, 30]), n_rays=3)
    assert got.tolist() == [0, 0] and got.dtype == np.int64 and s.calls == []


@pytest.mark.parametrize("n_rays", [0, 2, 4, 6, -1])
def test_ray_winding_refuses_bad_ray_counts(n_rays):
    s = ScriptedScene([[1] * 3 for _ in range(5)])
    with pytest.raises(ValueError):
        ray_winding_numbers(s, s.normals, points([0]), n_rays=n_rays)


def test_ray_winding_of_real_boxes():
    from sdfprep.geometry.distance import TriangleScene
    from sdfprep.geometry.mesh import face_cross

    v1, f1 = fx.box((1.0, 1.0, 1.0))
    v2, f2 = fx.box((1.0, 1.0, 1.0), centre=(0.5, 0.0, 0.0))
    v, f = np.vstack([v1, v2]), np.vstack([f1, f2 + len(v1)])
    p = np.array([[0.25, 0.1, 0.05], [-0.3, 0.1, 0.2], [0.8, -0.2, 0.1], [0.0, 0.7, 0.0]])
    for n_rays in (1, 3, 5):
        got = ray_winding_numbers(TriangleScene(v, f), face_cross(v, f), p, n_rays, threads=1)
        assert got.tolist() == [2, 1, 1, 0]
        got = ray_winding_numbers(TriangleScene(v, f[:, ::-1]), face_cross(v, f[:, ::-1]), p,
                                  n_rays)
        assert got.tolist() == [-2, -1, -1, 0]


def flat_patch(k_probe: int):
    """A patch triangle and a tiny mesh triangle around one of the 7 documented probe
    points (centroid; 2/3 towards each corner: weights (4, 1, 1); edge points (2, 2, 1))."""
    corners = np.array([[0.0, 0, 0], [3.0, 0, 0], [0.0, 3, 0]])
    w = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4], [2, 2, 1], [1, 2, 2],
                  [2, 1, 2]], float)[k_probe]
    probe = (w / w.sum()) @ corners
    e = 1e-3
    tiny = probe + np.array([[-e, -e, 0], [2 * e, -e, 0], [-e, 2 * e, 0]])
    return corners[None], tiny, np.array([[0, 1, 2]])


@pytest.mark.parametrize("k", range(7))
def test_patch_on_the_mesh_is_found_at_each_probe(k):
    patch, v, f = flat_patch(k)
    assert _patch_lies_on_mesh(v, f, patch) is True
    # lifted off the mesh's plane by 1e-6 of the mesh's size: not on it
    size = np.linalg.norm(np.ptp(v, axis=0))
    assert _patch_lies_on_mesh(v, f, patch + [0, 0, 1e-6 * size]) is False
    # within 1e-9 of the size: on it (the bound, relative to the mesh's size)
    assert _patch_lies_on_mesh(v, f, patch + [0, 0, 0.5e-9 * size]) is True
    assert _patch_lies_on_mesh(v, f, patch + [0, 0, 2e-9 * size]) is False


def test_patch_probes_are_only_the_seven_points():
    """A mesh triangle on the patch but away from every probe is not seen (the check is the
    documented 7 points, not a full overlap test)."""
    corners = np.array([[[0.0, 0, 0], [3.0, 0, 0], [0.0, 3, 0]]])
    e = 1e-3
    spot = np.array([0.2, 0.2, 0.0])  # near corner 0, far from all probes
    v = spot + np.array([[-e, -e, 0], [2 * e, -e, 0], [-e, 2 * e, 0]])
    assert _patch_lies_on_mesh(v, np.array([[0, 1, 2]]), corners) is False


def open_box(offset=(0.0, 0.0, 0.0)):
    """The unit cube, outward, without its top (z = +0.5) face: one square hole."""
    v, f = fx.box((1.0, 1.0, 1.0))
    top = v[f].mean(axis=1)[:, 2] > 0.49
    return v + offset, f[~top]


def tube():
    """The unit cube without its top and bottom faces: two square holes."""
    v, f = fx.box((1.0, 1.0, 1.0))
    z = v[f].mean(axis=1)[:, 2]
    return v, f[np.abs(z) < 0.49]


def test_patched_winding_build_of_one_and_two_holes():
    v, f = fx.box((1.0, 1.0, 1.0))
    assert PatchedWinding.build(v, f) is None  # closed
    v, f = open_box()
    pw = PatchedWinding.build(v, f)
    assert pw.n_patches == 1
    np.testing.assert_allclose(pw.patch_centres, [[0.0, 0.0, 0.5]], atol=1e-15)
    np.testing.assert_allclose(pw.patch_radii, [np.sqrt(0.5)], rtol=1e-15)
    # the patch closes the box outward: its vector area is +z times its area (1)
    np.testing.assert_allclose(pw.patch_vector_areas, [[0.0, 0.0, 1.0]], atol=1e-15)
    assert pw.patch_slices.tolist() == [[0, 4]] and pw.patch_tris.shape == (4, 3, 3)
    assert len(pw.scene.vertices) == len(v) + 1 and len(pw.scene.faces) == len(f) + 4
    np.testing.assert_allclose(pw.scene.vertices[-1], [0.0, 0.0, 0.5])
    # the closed mesh is a closed box: winding 1 inside by exact sums (libigl)
    w = igl.winding_number(pw.scene.vertices, pw.scene.faces.astype(np.int64),
                           np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.6]]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-12)
    # each patch triangle: two ring corners and the centre, last
    np.testing.assert_allclose(pw.patch_tris[:, 2], np.tile([0.0, 0.0, 0.5], (4, 1)))
    v2, f2 = tube()
    pw2 = PatchedWinding.build(v2, f2)
    assert pw2.n_patches == 2 and pw2.patch_slices.tolist() == [[0, 4], [4, 8]]
    order = np.argsort(pw2.patch_centres[:, 2])
    np.testing.assert_allclose(pw2.patch_centres[order], [[0, 0, -0.5], [0, 0, 0.5]],
                               atol=1e-15)
    np.testing.assert_allclose(pw2.patch_vector_areas[order], [[0, 0, -1.0], [0, 0, 1.0]],
                               atol=1e-15)


def test_patched_winding_equals_the_exact_sum():
    v, f = open_box((5.0, -3.0, 2.0))
    pw = PatchedWinding.build(v, f)
    g = np.random.default_rng(4)
    p = np.vstack([g.uniform(-1.5, 1.5, (300, 3)),
                   g.normal(0, 0.08, (100, 3)) + [0, 0, 0.5]]) + [5.0, -3.0, 2.0]
    exact = igl.winding_number(v, f.astype(np.int64), p)
    for n_rays in (1, 3):
        w, n_amb = pw(p, n_rays=n_rays, threads=1)
        assert w.dtype == np.float64 and w.shape == (len(p),)
        near = np.abs(exact - 0.5) < 0.1 - 1e-3
        np.testing.assert_allclose(w[near], exact[near], atol=1e-10)
        assert np.max(np.abs(w - exact)) < 0.01
        assert near.sum() <= n_amb <= (np.abs(exact - 0.5) < 0.1 + 1e-3).sum()
    w, _ = pw(p)
    assert np.max(np.abs(w - exact)) < 0.01


def test_patches_winding_exact_near_dipole_far():
    v, f = open_box()
    pw = PatchedWinding.build(v, f)
    r = pw.patch_radii[0]
    c = pw.patch_centres[0]
    axis = np.array([0.0, 0.0, 1.0])
    side = np.array([0.6, 0.8, 0.0])
    # reach = r (1 + NEAR) = 3 r: exact inside, the dipole A.(c - p) / (4 pi |c - p|^3) beyond
    near = c + np.array([2.9 * r * axis, 2.9 * r * side, -2.5 * r * axis, 0.3 * side])
    far = c + np.array([3.2 * r * axis, 20 * r * axis, 30 * r * side + 3 * r * axis,
                        -50 * r * axis])
    p = np.vstack([near, far])
    exact = pw.patches_winding(p, all_exact=True)
    ref = np.array([exact_winding_numbers(pw.patch_tris.reshape(-1, 3),
                                          np.arange(12).reshape(-1, 3), p[i:i + 1])[0]
                    for i in range(len(p))])
    np.testing.assert_allclose(exact, ref, atol=1e-14)
    got = pw.patches_winding(p)
    np.testing.assert_allclose(got[:4], ref[:4], atol=1e-14)
    d = c - far
    dipole = d @ pw.patch_vector_areas[0] / (4 * np.pi * np.linalg.norm(d, axis=1) ** 3)
    np.testing.assert_allclose(got[4:], dipole, rtol=1e-12)
    assert np.all(np.abs(got[4:] - ref[4:]) > 1e-12)  # the far ones are not exact
    np.testing.assert_allclose(got[4:], ref[4:], rtol=0.05)
    # two patches: each patch near or far on its own
    v2, f2 = tube()
    pw2 = PatchedWinding.build(v2, f2)
    q = np.array([[0.0, 0.0, 0.6], [0.0, 0.0, -0.6], [0.1, 0.0, 0.0], [0.0, 0.0, 40.0]])
    tris = pw2.patch_tris.reshape(-1, 3)
    ref2 = exact_winding_numbers(tris, np.arange(len(tris)).reshape(-1, 3), q)
    got2 = pw2.patches_winding(q)
    np.testing.assert_allclose(got2[:3], ref2[:3], atol=1e-14)
    np.testing.assert_allclose(got2[3], ref2[3], rtol=0.05)
    np.testing.assert_allclose(pw2.patches_winding(q, all_exact=True), ref2, atol=1e-14)


def test_fast_winding_accepts_float32_vertices_or_points():
    """point-cloud-utils wants one float type for vertices and points: float32 vertices or
    points, or both, work because both are converted to float64."""
    v, f = fx.open_sphere(3)
    g = np.random.default_rng(3)
    p = v[g.integers(0, len(v), 100)] + g.normal(0, 0.05, (100, 3))
    v32, p32 = v.astype(np.float32), p.astype(np.float32)
    for vv, pp in ((v32, p), (v, p32), (v32, p32)):
        exact = igl.winding_number(vv.astype(np.float64), f.astype(np.int64),
                                   pp.astype(np.float64))
        w, _ = fast_winding_numbers(vv, f, pp)
        assert w.dtype == np.float64 and w.shape == (len(p),)
        assert np.max(np.abs(w - exact)) < 0.05


@pytest.mark.filterwarnings("error")
def test_patches_winding_raises_no_warning_at_a_patch_centre():
    """The dipole term divides by |c - p|^3: 0/0 at a patch's centre, x/0 when the cube
    underflows (1e-110 above it); both are masked (the point is near: exact) silently. The
    box is moved so that the patch's centre is the origin (0.5 + 1e-110 would be 0.5)."""
    v, f = open_box((0.0, 0.0, -0.5))
    pw = PatchedWinding.build(v, f)
    assert pw.patch_centres.tolist() == [[0.0, 0.0, 0.0]]
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1e-110]])
    got = pw.patches_winding(p)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, pw.patches_winding(p, all_exact=True), atol=1e-14)


def test_patches_winding_at_exactly_the_reach_is_the_dipole():
    """Near means strictly closer than the reach r (1 + NEAR): the point (0, 0, 0.5 + 3 r)
    is exactly 3 r from the open box's patch centre (0, 0, 0.5) in float64, so it gets the
    dipole term A.(c - p) / (4 pi |c - p|^3) = -1 / (4 pi (3 r)^2), not the exact sum."""
    v, f = open_box()
    pw = PatchedWinding.build(v, f)
    reach = np.sqrt(0.5) * (1.0 + PatchedWinding.NEAR)
    p = np.array([[0.0, 0.0, 0.5 + reach]])
    assert np.linalg.norm(p - [0.0, 0.0, 0.5]) == reach == pw.patch_radii[0] * 3.0
    got = pw.patches_winding(p)
    np.testing.assert_allclose(got, [-1.0 / (4 * np.pi * reach**2)], rtol=1e-12)
    assert abs(got[0] - pw.patches_winding(p, all_exact=True)[0]) > 1e-6


def test_patch_exactly_at_the_bound_is_on_the_mesh():
    """The bound is inclusive: a patch lifted by exactly 1e-9 of the mesh's size, whose
    centroid probe is then exactly that far from the mesh (checked with the float64 search
    itself), lies on it."""
    from sdfprep.geometry.distance import CertifiedDistance

    patch, v, f = flat_patch(0)
    bound = 1e-9 * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    lifted = patch + [0.0, 0.0, bound]
    d, _, _ = CertifiedDistance(v, f).query(lifted[0].mean(axis=0, keepdims=True))
    if d[0] != bound:
        pytest.skip("the centroid probe's distance is not exactly the bound on this platform")
    assert _patch_lies_on_mesh(v, f, lifted) is True


def test_patches_winding_in_several_batches():
    """Points are processed in batches of 2,000,000 // patches: with 400,001 patches a batch
    holds 4 points, and points 4-7 and 8 form a second and a third batch (point indices are
    offset by the batch's start). Patch 0 is the open box's; the others are tiny, zero-area
    and far away (no term). Near points get the exact sum over patch 0 (exact_winding_numbers
    of its triangles), far ones its dipole term, in every batch."""
    v, f = open_box()
    pw = PatchedWinding.build(v, f)
    h = 400_001
    assert 2_000_000 // h == 4
    c, r, a = pw.patch_centres[0], pw.patch_radii[0], pw.patch_vector_areas[0]
    pw.patch_centres = np.vstack([c, 1000.0 + np.arange(h - 1)[:, None] * [1.0, 0, 0]])
    pw.patch_radii = np.r_[r, np.full(h - 1, 1e-3)]
    pw.patch_vector_areas = np.vstack([a, np.zeros((h - 1, 3))])
    pw.patch_slices = np.vstack([[0, 4], np.zeros((h - 1, 2), np.int64)])
    p = c + np.array([[0.0, 0, 0.3], [0, 0, 9.0], [0.1, 0.2, -0.4], [0, 0, -8.0],
                      [0.0, 0, 9.0], [0.2, 0.1, 0.3], [0, 0, -0.2], [0, 7.0, 0],
                      [0.0, 0.1, 0.35]])
    near = np.linalg.norm(p - c, axis=1) < 3 * r
    assert near.tolist() == [True, False, True, False, False, True, True, False, True]
    got = pw.patches_winding(p)
    tris = pw.patch_tris.reshape(-1, 3)
    exact = exact_winding_numbers(tris, np.arange(len(tris)).reshape(-1, 3), p)
    np.testing.assert_allclose(got[near], exact[near], atol=1e-14)
    d = c - p[~near]
    dipole = d @ a / (4 * np.pi * np.linalg.norm(d, axis=1) ** 3)
    np.testing.assert_allclose(got[~near], dipole, rtol=1e-12)


def test_ray_winding_box_is_per_axis_and_closed():
    """The box is the scene's per-axis bounds, closed: a point on a face of the box casts
    rays, a point beyond the bound of one axis (within the others' range) does not."""
    counts = [[1] * 8 for _ in range(5)]
    s = ScriptedScene(counts)
    s.vertices = np.array([[-10.0, -1.0, -10.0], [10.0, 1.0, 10.0]])
    p = points(range(6))
    p[1, 1] = -5.0  # below the y bound, above the lowest bound of all axes (-10)
    p[2, 1] = 5.0   # above the y bound, below the highest bound of all axes (10)
    p[3, 1] = -1.0  # on the box's faces: inside the closed box
    p[4, 1] = 1.0
    p[5, 2] = -10.0
    got = ray_winding_numbers(s, s.normals, p, n_rays=3)
    assert got.tolist() == [1, 0, 0, 1, 1, 1]
    assert s.calls == [(0, [0, 3, 4, 5]), (1, [0, 3, 4, 5])]
