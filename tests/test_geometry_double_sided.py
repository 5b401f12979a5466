"""The double-sided test: rejects open sheets and zero-thickness shells, accepts closed meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sdfprep import DoubleSidedCache, DoubleSidedConfig, double_sided_test
from sdfprep.errors import ConfigError
from sdfprep.geometry.double_sided import fibonacci_sphere

from . import geometry_fixtures as fx

# A reduced resolution keeps the suite fast; one test runs the reference default.
FAST = DoubleSidedConfig(views=40, resolution=160)


def bowl():
    """Zero-thickness hemispherical bowl: an open shell seen from inside and outside."""
    v, f = fx.sphere(subdivisions=3)
    return v, f[v[f].mean(axis=1)[:, 2] < 0.1]


def sheet():
    g = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    top = g.vertices[:, 2] > 0
    v = np.asarray(g.vertices)
    f = np.asarray(g.faces)
    return v, f[top[f].all(axis=1)]  # the two triangles of the top face only


@pytest.mark.parametrize("mesh", [sheet, bowl], ids=["open sheet", "zero-thickness bowl"])
def test_rejects_double_sided(mesh):
    r = double_sided_test(*mesh(), config=FAST)
    assert r.rejected
    assert r.bad_tri_ratio > 0.5 and r.wrong_obs_ratio > 0.02


@pytest.mark.parametrize(
    "mesh",
    [lambda: fx.sphere(3), lambda: fx.box(), fx.mug, lambda: fx.capsule_union()[0]],
    ids=["sphere", "box", "mug (two closed parts)", "capsule union (three closed parts)"],
)
def test_accepts_closed(mesh):
    r = double_sided_test(*mesh(), config=FAST)
    assert not r.rejected, r.reason
    assert r.wrong_observations == 0 and r.bad_triangles == 0
    assert r.observations > 0


def test_default_resolution_closed_and_open():
    """Reference parameters: 100 views of 400 x 400 rays."""
    closed = double_sided_test(*fx.mug())
    assert not closed.rejected and closed.bad_triangles == 0
    opened = double_sided_test(*bowl())
    assert opened.rejected


def test_hole_exposes_inner_sides():
    """One missing triangle: views through the hole see far triangles from inside."""
    v, f = fx.sphere(3)
    r = double_sided_test(v, f[1:], config=FAST)
    assert r.bad_triangles > 0 and r.wrong_observations > 0


def test_thresholds_apply():
    v, f = bowl()
    r = double_sided_test(v, f, config=DoubleSidedConfig(views=20, resolution=80,
                                                         max_wrong_obs_ratio=1.0,
                                                         max_bad_tri_ratio=1.0))
    assert not r.rejected


@pytest.mark.parametrize("mesh", ["mug", "bowl", "open sphere"])
def test_backends_agree(mesh):
    """Embree (fast rays, robust re-casts) and open3d agree, also on open meshes whose
    insides are seen through their holes (where bad triangles exist)."""
    v, f = {"mug": fx.mug, "bowl": bowl, "open sphere": fx.open_sphere}[mesh]()
    a = double_sided_test(v, f, DoubleSidedConfig(views=10, resolution=100, backend="embree"))
    b = double_sided_test(v, f, DoubleSidedConfig(views=10, resolution=100, backend="open3d"))
    assert abs(a.observations - b.observations) <= 1e-3 * a.observations
    assert abs(a.wrong_observations - b.wrong_observations) <= 1e-3 * a.observations
    assert abs(a.bad_triangles - b.bad_triangles) <= 0.01 * len(f)
    assert a.rejected == b.rejected
    if mesh == "mug":
        assert a.bad_triangles == b.bad_triangles == 0
    else:
        assert a.bad_triangles > 0.05 * len(f)


def test_cache_by_content(tmp_path):
    v, f = fx.sphere(2)
    cache = DoubleSidedCache(tmp_path / "ds", config=FAST)
    first = cache.test(v, f)
    again = cache.test(v.copy(), f.copy())
    assert again == first and cache.misses == 1 and cache.hits == 1
    # a new process (new cache object) reads the on-disk result
    cache2 = DoubleSidedCache(tmp_path / "ds", config=FAST)
    assert cache2.test(v, f) == first and cache2.misses == 0
    # other content or other parameters: computed anew
    cache2.test(v * 1.01, f)
    assert cache2.misses == 1
    other = DoubleSidedCache(tmp_path / "ds", config=DoubleSidedConfig(views=10, resolution=50))
    other.test(v, f)
    assert other.misses == 1


def test_cache_ignores_corrupt_file(tmp_path):
    v, f = fx.sphere(2)
    cache = DoubleSidedCache(tmp_path, config=FAST)
    r = cache.test(v, f)
    for p in tmp_path.glob("*.json"):
        p.write_text("{not json")
    assert DoubleSidedCache(tmp_path, config=FAST).test(v, f) == r


def test_fibonacci_sphere_is_unit_and_spread():
    d = fibonacci_sphere(100)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(axis=0)).max() < 0.02


def test_bad_config():
    with pytest.raises(ConfigError):
        DoubleSidedConfig(views=0)
    with pytest.raises(ConfigError):
        DoubleSidedConfig(backend="opengl")


@pytest.mark.parametrize(
    "mesh",
    [fx.mug, lambda: fx.capsule_union()[0], bowl, lambda: (fx.sphere(3)[0], fx.sphere(3)[1][1:])],
    ids=["mug", "capsule union", "bowl", "sphere with a hole"],
)
def test_fast_traversal_matches_robust(mesh):
    """Fast rays with robust re-casts of back-face hits ~= robust traversal throughout."""
    from sdfprep.geometry.double_sided import _observe

    v, f = mesh()
    v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
    config = DoubleSidedConfig(views=30, resolution=200)
    obs, wrong, bad = _observe(v, f, config)
    obs_r, wrong_r, bad_r = _observe(v, f, config, traversal="robust")
    assert bad == bad_r
    assert abs(obs - obs_r) <= 1e-5 * obs_r + 2
    assert abs(wrong - wrong_r) <= 1e-5 * obs_r + 2


def test_verdict_rule_and_config_bounds():
    """Rejected when EITHER ratio is above its bound (strictly); a mesh nobody sees is not
    usable; the configuration's bounds are inclusive (issue 17: survivors of mutation)."""
    from sdfprep.geometry.double_sided import _verdict

    cfg = DoubleSidedConfig(max_wrong_obs_ratio=0.1, max_bad_tri_ratio=0.2)
    assert not _verdict(100, 10, 20, 100, cfg, "h").rejected  # both at their bounds
    assert _verdict(100, 11, 0, 100, cfg, "h").rejected  # wrong observations alone
    assert _verdict(100, 0, 21, 100, cfg, "h").rejected  # bad triangles alone
    r = _verdict(0, 0, 0, 10, cfg, "h")
    assert r.wrong_obs_ratio == 1.0 and r.rejected and r.mesh_hash == "h"
    for ok in (dict(views=1), dict(resolution=2), dict(max_wrong_obs_ratio=0.0),
               dict(max_wrong_obs_ratio=1.0), dict(max_bad_tri_ratio=0.0)):
        DoubleSidedConfig(**ok)
    for bad in (dict(views=0), dict(resolution=1), dict(max_bad_tri_ratio=1.01),
                dict(max_wrong_obs_ratio=-0.01)):
        with pytest.raises(ConfigError):
            DoubleSidedConfig(**bad)
