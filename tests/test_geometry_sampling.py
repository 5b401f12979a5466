"""sample_sdf: reference counts and parameters, metres, determinism, consistency."""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep import SamplingConfig, joint_normalisation, sample_sdf, signed_distance
from sdfprep.errors import ConfigError
from sdfprep.geometry.distance import closest_point_on_triangles
from sdfprep.geometry.sampling import NOISE_NARROW, NOISE_UNIFORM, NOISE_WIDE

from . import geometry_fixtures as fx


def pair(scale=1.0):
    """A 'hand' (capsule tripod) touching an 'object' (mug), about hand-object size in metres."""
    (hv, hf), _ = fx.capsule_union()
    ov, of = fx.mug()
    return hv * 0.1 * scale, hf, (ov * 0.08 + [0.05, 0.0, 0.0]) * scale, of


@pytest.fixture(scope="module")
def samples():
    hv, hf, ov, of = pair()
    return sample_sdf(hv, hf, ov, of, seed=7)


def test_reference_counts(samples):
    assert len(samples) == 40_000
    for mesh in (0, 1):
        sel = samples.source_mesh == mesh
        assert sel.sum() == 20_000
        levels = np.bincount(samples.noise_level[sel], minlength=3)
        assert levels.tolist() == [9_400, 9_400, 1_200]
    assert (samples.source_triangle[samples.noise_level == NOISE_UNIFORM] == -1).all()
    assert (samples.source_triangle[samples.noise_level != NOISE_UNIFORM] >= 0).all()


def test_dtypes_and_shapes(samples):
    assert samples.points.shape == (40_000, 3) and samples.points.dtype == np.float64
    assert samples.sdf_hand.dtype == samples.sdf_obj.dtype == np.float64
    assert samples.hand_triangle.dtype == np.int32
    assert samples.source_mesh.dtype == samples.noise_level.dtype == np.uint8
    assert samples.sign_method == {"hand": "ray_winding", "object": "ray_winding"}


def test_joint_normalisation_definition():
    hv, hf, ov, of = pair()
    n = joint_normalisation(hv, ov)
    allv = np.vstack([hv, ov])
    np.testing.assert_allclose(n.centre, 0.5 * (allv.min(0) + allv.max(0)))
    assert n.radius == pytest.approx(np.linalg.norm(allv - n.centre, axis=1).max() * 1.03)
    assert np.linalg.norm(n.to_normalised(allv), axis=1).max() == pytest.approx(1 / 1.03)
    np.testing.assert_allclose(n.offset, -n.centre)
    assert n.scale == pytest.approx(1 / n.radius)


def test_uniform_points_fill_the_normalised_cube(samples):
    u = samples.normalisation.to_normalised(samples.points[samples.noise_level == NOISE_UNIFORM])
    assert np.abs(u).max() <= 1.0
    assert np.abs(u).max() > 0.95  # they reach the cube's corners, not only the sphere
    assert np.abs(u.mean(axis=0)).max() < 0.06


def test_noise_levels_match_sigmas(samples):
    """Each perturbation's component along its source triangle's normal is N(0, sigma^2)
    exactly (the unperturbed point lies on that triangle), for both meshes and both levels:
    sigma = sqrt(0.005) and sqrt(0.0005) normalised units (the reference's variances)."""
    from scipy import stats

    hv, hf, ov, of = pair()
    r = samples.normalisation.radius
    for source, (v, f) in ((0, (hv, hf)), (1, (ov, of))):
        v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
        for level, variance in ((NOISE_WIDE, 0.005), (NOISE_NARROW, 0.0005)):
            sel = (samples.noise_level == level) & (samples.source_mesh == source)
            tri = v[f[samples.source_triangle[sel]]]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            z = np.einsum("ij,ij->i", n, samples.points[sel] - tri[:, 0]) / r
            sigma = np.sqrt(variance)
            # 9,400 draws: the sample std is within ~1 % of sigma (3.5 standard errors here)
            assert abs(z.std() / sigma - 1.0) < 0.025, (source, level, z.std(), sigma)
            assert abs(z.mean()) < 4 * sigma / np.sqrt(len(z))
            assert stats.kstest(z / sigma, "norm").pvalue > 1e-4


def test_sdf_in_metres_and_consistent_with_signed_distance(samples):
    hv, hf, ov, of = pair()
    np.testing.assert_array_equal(samples.sdf_hand, signed_distance(hv, hf, samples.points))
    np.testing.assert_array_equal(samples.sdf_obj, signed_distance(ov, of, samples.points))
    # the nearest hand triangle reproduces |sdf_hand|
    tri = hv[hf[samples.hand_triangle]]
    c = closest_point_on_triangles(samples.points, tri)
    np.testing.assert_allclose(np.linalg.norm(samples.points - c, axis=1),
                               np.abs(samples.sdf_hand), rtol=0, atol=1e-12)
    # inside points exist for both meshes
    assert (samples.sdf_hand < 0).mean() > 0.1 and (samples.sdf_obj < 0).mean() > 0.1


def test_scale_equivariance_metres():
    """Scaling the scene by 2 doubles positions and distances (same seed)."""
    a = sample_sdf(*pair(1.0), seed=3)
    b = sample_sdf(*pair(2.0), seed=3)
    np.testing.assert_allclose(b.points, 2 * a.points, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.sdf_hand, 2 * a.sdf_hand, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.sign(b.sdf_obj), np.sign(a.sdf_obj))


def test_seeded_bit_identical():
    hv, hf, ov, of = pair()
    a = sample_sdf(hv, hf, ov, of, seed=11, threads=1)
    b = sample_sdf(hv, hf, ov, of, seed=11, threads=2)
    c = sample_sdf(hv, hf, ov, of, seed=12)
    for name in ("points", "sdf_hand", "sdf_obj", "hand_triangle", "noise_level",
                 "source_triangle"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert not np.array_equal(a.points, c.points)


def test_custom_config_counts():
    hv, hf, ov, of = pair()
    cfg = SamplingConfig(surface_points=100, uniform_points=10)
    s = sample_sdf(hv, hf, ov, of, seed=0, config=cfg)
    assert len(s) == 2 * 210 == 2 * cfg.points_per_mesh


def test_bad_config():
    with pytest.raises(ConfigError):
        SamplingConfig(surface_points=0, uniform_points=0)
    with pytest.raises(ConfigError):
        SamplingConfig(noise_sigmas=(0.0,))


# ----------------------------------------------------------------------------- mutation kills
# What the statistics above do not pin down (issue 17): where on the surface the points are,
# the configuration's checks, exact-winding bookkeeping.
def test_sample_surface_is_area_weighted_and_uniform_on_each_triangle():
    from scipy import stats

    from sdfprep.geometry.sampling import sample_surface

    # four triangles of areas 0.5, 1, 2 and 4.5 (total 8: the CDF must be normalised)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [0, 0, 1], [2, 0, 1], [0, 1, 1],
                  [0, 0, 2], [2, 0, 2], [0, 2, 2],
                  [0, 0, 3], [3, 0, 3], [0, 3, 3]], np.float64)
    f = np.arange(12).reshape(4, 3)
    areas = np.array([0.5, 1.0, 2.0, 4.5])
    n = 40_000
    pts, tri = sample_surface(v, f, n, np.random.default_rng(5))
    assert pts.shape == (n, 3) and tri.min() >= 0 and tri.max() <= 3
    counts = np.bincount(tri, minlength=4)
    assert stats.chisquare(counts, n * areas / areas.sum()).pvalue > 1e-4
    # barycentric coordinates (right triangles at (0, 0, k) with legs along x and y: x / Lx,
    # y / Ly) are in the triangle and uniform: each vertex's coordinate ~ Beta(1, 2)
    np.testing.assert_allclose(pts[:, 2], tri, atol=1e-12)  # on the triangle's plane z = k
    bx = pts[:, 0] / np.array([1.0, 2.0, 2.0, 3.0])[tri]
    by = pts[:, 1] / np.array([1.0, 1.0, 2.0, 3.0])[tri]
    bary = np.stack([1.0 - bx - by, bx, by], axis=1)
    assert bary.min() >= -1e-12 and bary.max() <= 1 + 1e-12
    for k in range(3):
        assert stats.kstest(bary[:, k], stats.beta(1, 2).cdf).pvalue > 1e-4, k


def test_normalisation_round_trip_float32_and_degenerate_input():
    hv, hf, ov, of = pair()
    n = joint_normalisation(hv, ov)
    x = np.random.default_rng(1).normal(size=(10, 3))
    np.testing.assert_allclose(n.from_normalised(n.to_normalised(x)), x, atol=1e-15)
    np.testing.assert_allclose(n.from_normalised(np.zeros(3)), n.centre)
    n32 = joint_normalisation(hv.astype(np.float32), ov.astype(np.float32))
    n64 = joint_normalisation(hv.astype(np.float32).astype(np.float64),
                              ov.astype(np.float32).astype(np.float64))
    assert n32.radius == n64.radius and np.array_equal(n32.centre, n64.centre)  # float64
    with pytest.raises(ConfigError):
        joint_normalisation(np.ones((4, 3)), np.ones((2, 3)))  # radius 0


def test_config_checks_and_buffer():
    assert SamplingConfig(surface_points=0, uniform_points=5).points_per_mesh == 5
    assert SamplingConfig(surface_points=5, uniform_points=0).points_per_mesh == 10
    for bad in (dict(surface_points=-1), dict(uniform_points=-1), dict(uniform_half=0.0),
                dict(normalisation_buffer=0.99)):
        with pytest.raises(ConfigError):
            SamplingConfig(**bad)
    assert SamplingConfig(normalisation_buffer=1.0).normalisation_buffer == 1.0
    cfg = SamplingConfig(noise_sigmas=[1, 2], surface_points=10, uniform_points=4)
    assert cfg.noise_sigmas == (1.0, 2.0) and all(type(s) is float for s in cfg.noise_sigmas)
    hv, hf, ov, of = pair()
    wide = SamplingConfig(surface_points=20, uniform_points=5, normalisation_buffer=1.5)
    s = sample_sdf(hv, hf, ov, of, seed=0, config=wide)
    assert s.normalisation.radius == pytest.approx(joint_normalisation(hv, ov, 1.5).radius)
    assert s.source_triangle.dtype == np.int32 and s.hand_triangle.dtype == np.int32


def test_exact_winding_points_are_counted_for_both_meshes():
    from sdfprep import MeshSDF

    hv, hf, _, _ = pair()
    ov, of = fx.open_sphere(3)
    ov = ov * 0.05 + [0.05, 0.0, 0.0]
    cfg = SamplingConfig(surface_points=2000, uniform_points=200)
    s = sample_sdf(hv, hf, ov, of, seed=4, config=cfg)
    nh = MeshSDF(hv, hf).query(s.points).n_exact
    no = MeshSDF(ov, of).query(s.points).n_exact
    assert no > 0 and s.exact_winding_points == nh + no
