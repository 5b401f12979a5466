"""The double-sided test: rejects open sheets and zero-thickness shells, accepts closed meshes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from sdfprep import DoubleSidedCache, DoubleSidedConfig, double_sided_test
from sdfprep.errors import ConfigError
from sdfprep.geometry.double_sided import fibonacci_sphere

from . import geometry_fixtures as fx
from .geometry_fixtures import image_axes, pixel_centres, ray_triangle, spiral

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


# Issue 17, the survivors of mutation testing (docs/testing.md, "Tests added for the
# survivors"). Each reference below is written out from its definition, not taken from sdfprep.

TINY = DoubleSidedConfig(views=6, resolution=24)
# Six unreferenced vertices at distance 1 on the axes: the mesh's box is [-1, 1]^3 (centre 0)
# and its radius 1.03 whenever every face lies inside the unit ball, so a mesh designed in
# normalised units `vn` is given as 1.03 * vn.
OCTAHEDRON = np.vstack([np.eye(3), -np.eye(3)])


def unit_normals(v, f):
    """Per face the unit normal of its winding, (b - a) x (c - a) written out."""
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    p, q = b - a, c - a
    n = np.stack([p[:, 1] * q[:, 2] - p[:, 2] * q[:, 1], p[:, 2] * q[:, 0] - p[:, 0] * q[:, 2],
                  p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]], axis=1)
    return n / np.linalg.norm(n, axis=1)[:, None]


def test_fibonacci_sphere_is_the_golden_angle_spiral():
    """Direction k of n: height z = 1 - (2k + 1) / n, azimuth (k + 1/2) golden angles, where
    the golden angle is 2 pi / phi^2 (phi the golden ratio), on the unit sphere."""
    for n in (1, 2, 7, 40):
        d = fibonacci_sphere(n)
        assert d.shape == (n, 3) and d.dtype == np.float64
        np.testing.assert_allclose(d, spiral(n), rtol=0, atol=1e-12)


def test_normalised_mesh_box_centre_radius_and_degenerate_normals():
    """Centre = the bounding box's centre (not the vertex mean), radius = 1.03 x the largest
    vertex distance from it; per face twice the area and the unit normal of the winding, zero
    for a degenerate face. Values worked out by hand for a corner of a 4 x 2 x 1 box
    (shifted by `offset`; the comments give the unshifted coordinates)."""
    from sdfprep.geometry.double_sided import normalised_mesh

    offset = np.array([-1.0, 2.0, 3.0])  # a different minimum on each axis
    v = offset + [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0],
                  [2.0, 1.0, 0.0]]  # the vertex mean is not the box centre
    f = np.array([[0, 1, 2],    # z = 0 plane, counter-clockwise from +z: normal +z, 2A = 8
                  [0, 3, 2],    # x = 0 plane: (0,0,1) x (0,2,0) = (-2, 0, 0): normal -x, 2A = 2
                  [0, 1, 3],    # y = 0 plane: (4,0,0) x (0,0,1) = (0, -4, 0): normal -y, 2A = 4
                  [1, 4, 2]])   # (2,1,0) lies on the edge from (4,0,0) to (0,2,0): degenerate
    centre = offset + [2.0, 1.0, 0.5]
    radius = math.sqrt(2.0**2 + 1.0**2 + 0.5**2) * 1.03  # (0,0,0), (4,0,0): the far corners
    vn, norm, unit = normalised_mesh(v, f)
    np.testing.assert_allclose(vn, (v - centre) / radius, rtol=0, atol=1e-15)
    assert abs(np.linalg.norm(vn, axis=1).max() - 1.0 / 1.03) < 1e-15
    np.testing.assert_allclose(norm, np.array([8.0, 2.0, 4.0, 0.0]) / radius**2, atol=1e-15)
    assert norm[1] < 1.0  # a small face keeps its normal too
    np.testing.assert_array_equal(unit, [[0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, 0]])


def test_pixel_range_is_the_box_widened_by_one_pixel():
    """Pixel k of `res` covers x in (-1 + 2k/res, -1 + 2(k+1)/res) around its centre. The range
    is every pixel whose centre lies within 1.5 pixel widths of [lo, hi] (the pixels overlapping
    [lo, hi] with one pixel of margin on each side), half-open, None when there is none; found
    here by trying every pixel centre."""
    from sdfprep.geometry.double_sided import _pixel_range

    rng = np.random.default_rng(17)
    for res in (2, 3, 4, 7, 10, 64, 400):
        w = 2.0 / res
        centres = -1.0 + (np.arange(res) + 0.5) * w
        windows = [(-1.0 + 0.3 * w, 1.0 - 0.3 * w), (-0.999, -0.998), (0.998, 0.999)]
        windows += [tuple(np.sort(rng.uniform(-1.0 - 3 * w, 1.0 + 3 * w, 2)))
                    for _ in range(300)]
        windows += [(lo, lo + rng.uniform(0, 0.2 * w)) for lo in rng.uniform(-1, 1, 100)]
        for lo, hi in windows:
            near = [k for k in range(res) if lo - 1.5 * w < centres[k] < hi + 1.5 * w]
            expected = (near[0], near[-1] + 1) if near else None
            assert _pixel_range(lo, hi, res) == expected, (lo, hi, res)
            # what the margin is for: no pixel whose centre is in [lo, hi] is left out
            r = _pixel_range(lo, hi, res)
            inside = np.flatnonzero((centres >= lo) & (centres <= hi))
            assert len(inside) == 0 or (r[0] <= inside[0] and inside[-1] < r[1])


def test_result_carries_the_content_hash_of_the_mesh():
    """The digest is the one `mesh_hash` (sdfprep.geometry.mesh) gives the tested mesh, so
    the cache can key by it; a float32 copy of the same float64 values hashes the same."""
    from sdfprep.geometry.double_sided import double_sided_triangles
    from sdfprep.geometry.mesh import mesh_hash

    v, f = sheet()
    expected = mesh_hash(np.asarray(v, np.float64), np.asarray(f, np.int64))
    assert len(expected) == 64
    r = double_sided_test(v, f, config=TINY)
    assert r.mesh_hash == expected
    r2, bad = double_sided_triangles(v, f, TINY)
    assert r2 == r and r2.mesh_hash == expected
    np.testing.assert_array_equal(bad, [True, True])  # the sheet's two triangles
    assert double_sided_test(v * 2.0, f, config=TINY).mesh_hash != expected


def test_cache_counts_hits_and_misses_and_keeps_results_in_memory(tmp_path, monkeypatch):
    """A known sequence of calls, with the computations counted: each content is computed
    once; later calls are hits served from memory, also after a disk read, and a memory hit
    does not read the disk again."""
    from sdfprep.geometry import double_sided as ds

    computed = []
    real_observe = ds._observe

    def counting_observe(v, f, config, *args, **kwargs):
        computed.append(len(f))
        return real_observe(v, f, config, *args, **kwargs)

    monkeypatch.setattr(ds, "_observe", counting_observe)
    a, fa = sheet()
    b, fb = fx.box()

    memory = DoubleSidedCache(config=TINY)  # no directory
    ra = memory.test(a, fa)
    assert (memory.hits, memory.misses, len(computed)) == (0, 1, 1)
    assert memory.test(a.copy(), fa.copy()) is ra
    assert (memory.hits, memory.misses, len(computed)) == (1, 1, 1)
    rb = memory.test(b, fb)
    assert (memory.hits, memory.misses, len(computed)) == (1, 2, 2)
    assert memory.test(b, fb) is rb and memory.test(a, fa) is ra
    assert (memory.hits, memory.misses, len(computed)) == (3, 2, 2)
    assert ra.rejected and not rb.rejected

    writer = DoubleSidedCache(tmp_path, config=TINY)
    assert writer.test(a, fa) == ra and len(computed) == 3
    (path,) = tmp_path.glob("*.json")
    reader = DoubleSidedCache(tmp_path, config=TINY)
    assert reader.test(a, fa) == ra
    assert (reader.hits, reader.misses, len(computed)) == (1, 0, 3)
    # the disk result is now in memory: neither a corrupt nor a changed file is read again
    path.write_text("{not json")
    assert reader.test(a, fa) == ra
    path.write_text(json.dumps({"observations": 10, "wrong_observations": 0,
                                "bad_triangles": 0, "triangles": 2}))
    assert reader.test(a, fa) == ra
    assert (reader.hits, reader.misses, len(computed)) == (3, 0, 3)
    # a fresh cache reads those counts and judges them with its own thresholds
    fresh = DoubleSidedCache(tmp_path, config=TINY).test(a, fa)
    assert (fresh.observations, fresh.triangles, fresh.rejected) == (10, 2, False)
    assert fresh.mesh_hash == ra.mesh_hash and len(computed) == 3
    lenient = DoubleSidedConfig(views=6, resolution=24, max_wrong_obs_ratio=1.0,
                                max_bad_tri_ratio=1.0)
    path.write_text(json.dumps({k: getattr(ra, k) for k in
                                ("observations", "wrong_observations", "bad_triangles",
                                 "triangles")}))
    judged = DoubleSidedCache(tmp_path, config=lenient)
    r = judged.test(a, fa)
    assert not r.rejected and r.observations == ra.observations and judged.misses == 0


def test_cache_directory_is_made_with_its_parents(tmp_path):
    cache = DoubleSidedCache(tmp_path / "a" / "b" / "ds", config=TINY)
    assert cache.directory == tmp_path / "a" / "b" / "ds" and cache.directory.is_dir()
    assert DoubleSidedCache(config=TINY).directory is None


def test_image_axes_are_level_orthonormal_and_right_handed():
    """Against `image_axes` (the convention written out): e1, e2 orthonormal, perpendicular
    to the viewing direction, e1 x e2 = forward; e1 level away from the poles."""
    from sdfprep.geometry.double_sided import _image_basis

    rng = np.random.default_rng(2)
    s = math.sqrt(0.095)  # |(s, s, 0.9)| = 1: exactly on the pole threshold
    forwards = [d / np.linalg.norm(d) for d in rng.normal(size=(40, 3))]
    forwards += [np.array(d) for d in ([0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0],
                                       [s, s, 0.9], [s, -s, -0.9], [0.6, 0.0, 0.8])]
    forwards += list(-spiral(10))  # the first and last views have |z| = 0.9 exactly
    for fwd in forwards:
        e1, e2 = _image_basis(fwd)
        r1, r2 = image_axes(fwd)
        np.testing.assert_allclose(e1, r1, rtol=0, atol=1e-14)
        np.testing.assert_allclose(e2, r2, rtol=0, atol=1e-14)
        np.testing.assert_allclose([e1 @ e1, e2 @ e2, e1 @ e2, e1 @ fwd, e2 @ fwd],
                                   [1, 1, 0, 0, 0], atol=1e-14)
        np.testing.assert_allclose(np.cross(e1, e2), fwd, atol=1e-14)


def test_view_ray_origins_are_the_pixel_grid_over_the_projected_box():
    """Pixel (row r, column c) starts at 1.1 view + x_c e1 + y_r e2 (float32), rows outer;
    only the rows and columns within 1.5 pixels of the mesh's projected box are cast, which
    includes every pixel whose centre is inside it; None when the box is outside the image."""
    from sdfprep.geometry.double_sided import view_ray_origins

    rng = np.random.default_rng(4)
    res = 12
    pix = pixel_centres(res)
    w = 2.0 / res
    vn = rng.uniform(-0.2, 0.25, (10, 3)) + [0.3, -0.15, 0.2]  # off centre
    views = list(spiral(10)) + [np.array([0.0, 0.0, 1.0])]
    for view in views:
        o = view_ray_origins(vn, view, pix)
        e1, e2 = image_axes(-view)
        pu, pv = vn @ e1, vn @ e2
        cols = [c for c in range(res) if pu.min() - 1.5 * w < pix[c] < pu.max() + 1.5 * w]
        rows = [r for r in range(res) if pv.min() - 1.5 * w < pix[r] < pv.max() + 1.5 * w]
        expected = np.array([1.1 * view + pix[c] * e1 + pix[r] * e2 for r in rows for c in cols])
        assert o.dtype == np.float32 and o.shape == expected.shape
        np.testing.assert_allclose(o, expected, rtol=0, atol=3e-7)
        inside_u = (pix >= pu.min()) & (pix <= pu.max())
        inside_v = (pix >= pv.min()) & (pix <= pv.max())
        assert set(np.flatnonzero(inside_u)) <= set(cols) and inside_u.any()
        assert set(np.flatnonzero(inside_v)) <= set(rows) and inside_v.any()
    # looking down z the image axes are -y and -x: a box beyond the image in one of them
    up = np.array([0.0, 0.0, 1.0])
    for far in ([5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [5.0, 5.0, 0.0]):
        assert view_ray_origins(rng.uniform(-0.1, 0.1, (5, 3)) + far, up, pix) is None


def _observations_by_brute_force(v, f, views, res):
    """(observations, wrong observations, bad-triangle mask) of the double-sided rule, from
    its definition (module docstring) with a float64 ray-triangle test over every pixel of
    every view; also the smallest clearance of any ray from an edge, a grazing angle or a
    depth tie, so that the caller can check that float32 casting cannot differ."""
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    vn = (v - centre) / (1.03 * np.sqrt(((v - centre) ** 2).sum(axis=1)).max())
    a, b, c = vn[f[:, 0]], vn[f[:, 1]], vn[f[:, 2]]
    normal = unit_normals(vn, f)
    pix = pixel_centres(res)
    first_side = {}
    bad = np.zeros(len(f), bool)
    total = wrong = 0
    clearance = np.inf
    for view in spiral(views):
        d = -view
        e1, e2 = image_axes(d)
        o = np.array([1.1 * view + x * e1 + y * e2 for y in pix for x in pix])
        bary, t = ray_triangle(o, d, a, b, c)
        clearance = min(clearance, np.abs(bary[t > 0]).min())
        depth = np.where((bary >= 0) & (t > 0), t, np.inf)
        nearest = np.sort(depth, axis=1)
        tied = np.isfinite(nearest[:, 1])
        if tied.any():
            clearance = min(clearance, (nearest[tied, 1] - nearest[tied, 0]).min())
        cos = normal @ d
        clearance = min(clearance, np.abs(np.abs(cos) - 1e-3).min())
        hit = np.isfinite(nearest[:, 0])
        counts = np.bincount(depth.argmin(axis=1)[hit], minlength=len(f))
        counts[np.abs(cos) < 1e-3] = 0  # grazing
        for k in np.flatnonzero(counts):
            side = 1 if cos[k] < 0 else -1  # +1: the normal faces the camera
            if k not in first_side:
                first_side[k] = side
            elif side != first_side[k]:
                bad[k] = True
        total += int(counts.sum())
        wrong += int(counts[bad].sum())
    return total, wrong, bad, clearance


def test_observation_counts_match_a_brute_force_reference():
    """A soup of six triangles and a closed tetrahedron seen from 7 views of 10 x 10 rays:
    observations, wrong observations and bad triangles equal a brute-force float64 ray
    caster applying the rule as documented (first hit, both sides, wrong from the
    contradicting view on, grazing ignored), for the adaptive and robust traversals and the
    open3d backend. No ray passes within 1e-3 (barycentric) of an edge, so neither the edge
    rule nor float32 rounding plays a part."""
    from sdfprep.geometry.double_sided import _observe_triangles, double_sided_triangles

    rng = np.random.default_rng(17)
    centres = rng.uniform(-0.5, 0.5, (6, 3))
    soup = (centres[:, None, :] + rng.normal(0.0, 0.3, (6, 3, 3))).reshape(-1, 3)
    tet = rng.uniform(-0.3, 0.3, 3) + 0.35 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1],
                                                       [-1, -1, 1]])
    tf = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    outward = (unit_normals(tet, tf) * (tet[tf[:, 0]] - tet.mean(axis=0))).sum(axis=1) > 0
    tf[~outward] = tf[~outward][:, ::-1]
    v = np.vstack([soup, tet])
    f = np.vstack([np.arange(18).reshape(6, 3), tf + 18])
    total, wrong, bad, clearance = _observations_by_brute_force(v, f, 7, 10)
    assert clearance > 1e-3
    assert (total, wrong) == (130, 40)
    np.testing.assert_array_equal(bad, [0, 1, 0, 1, 1, 1, 0, 0, 0, 0])  # the tetrahedron: 0
    for backend, traversal in (("auto", "adaptive"), ("embree", "robust"),
                               ("open3d", "adaptive")):
        config = DoubleSidedConfig(views=7, resolution=10, backend=backend)
        obs, wr, mask = _observe_triangles(v, f, config, traversal)
        assert (obs, wr) == (total, wrong), (backend, traversal)
        np.testing.assert_array_equal(mask, bad)
    r, mask = double_sided_triangles(v, f, DoubleSidedConfig(views=7, resolution=10))
    assert (r.observations, r.wrong_observations, r.bad_triangles) == (130, 40, 4)
    np.testing.assert_array_equal(mask, bad)


def _edge_probe_mesh():
    """One view (the direction of `spiral(1)`), 8 x 8 rays. Flat back-facing triangles
    (sides 0.12, 0.061, 0.061) placed so that one ray passes at a chosen distance from the
    longest edge: 1.5e-6 (inside the 2e-6 margin) with that edge first, second and third
    in the face; 4e-6 (outside it); 1.5e-6 on a front-facing copy; and a long triangle
    (longest edge 0.9) between two rows of rays, which no ray hits. Returns the mesh, the
    designed (face, distance) pairs and the view."""
    view = spiral(1)[0]
    fwd = -view
    e1, e2 = image_axes(fwd)

    def at(x, y):
        return x * e1 + y * e2

    def flat(cx, cy, delta, first, back=True):
        a, b, c = at(cx - 0.06, cy - delta), at(cx + 0.06, cy - delta), at(cx, cy - delta + 0.012)
        # (a, b, c) turns counter-clockwise in (e1, e2): normal e1 x e2 = forward, a back face
        tri = {"ab": [a, b, c], "bc": [c, a, b], "ca": [b, c, a]}[first]
        return tri if back else tri[::-1]

    probes = [(flat(-0.125, 0.125, 1.5e-6, "ab"), 1.5e-6),
              (flat(0.125, 0.125, 1.5e-6, "bc"), 1.5e-6),
              (flat(0.375, 0.125, 1.5e-6, "ca"), 1.5e-6),
              (flat(-0.375, 0.125, 4e-6, "ab"), 4e-6),
              (flat(-0.125, 0.375, 1.5e-6, "ab", back=False), 1.5e-6),
              ([at(-0.45, -0.3), at(0.45, -0.3), at(0.0, -0.22)], None)]
    vn = np.array([t for t, _ in probes]).reshape(-1, 3)
    v = np.vstack([OCTAHEDRON, 1.03 * vn])
    f = np.arange(len(vn)).reshape(-1, 3) + len(OCTAHEDRON)
    return v, f, [d for _, d in probes], view


def test_back_face_hits_near_an_edge_are_not_counted():
    """The edge rule: a back-face hit within 2e-6 (normalised units) of its triangle's edge
    is not counted, a front-face hit there is, and one 4e-6 away is. The margin is measured
    from the longest edge (the smallest altitude) whatever its place in the face, and on the
    edge opposite each vertex (barycentric u, v and 1 - u - v). Of the six triangles, the
    far probe and the front-facing probe count: 2 observations, in every traversal."""
    from sdfprep.geometry.double_sided import _observe_triangles, normalised_mesh

    v, f, distances, view = _edge_probe_mesh()
    vn = normalised_mesh(v, f)[0].astype(np.float32).astype(np.float64)  # as Embree stores it
    np.testing.assert_allclose(unit_normals(vn, f) @ -view, [1, 1, 1, 1, -1, 1], atol=1e-6)
    # the designed distances, for the float32 rays and vertices
    e1, e2 = image_axes(-view)
    pix = pixel_centres(8)
    d32 = (-view).astype(np.float32).astype(np.float64)
    for tri, delta in zip(vn[f], distances, strict=True):
        if delta is None:
            continue
        centre = tri.mean(axis=0)
        x, y = pix[np.argmin(abs(pix - centre @ e1))], pix[np.argmin(abs(pix - centre @ e2))]
        o = ((y * e2 + 1.1 * view).astype(np.float32) + (x * e1).astype(np.float32)).astype(
            np.float64)
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        hit = o + d32 * ((tri[0] - o) @ n) / (d32 @ n)
        lengths = [np.linalg.norm(tri[(i + 1) % 3] - tri[i]) for i in range(3)]
        i = int(np.argmax(lengths))
        edge = tri[(i + 1) % 3] - tri[i]
        dist = np.linalg.norm(np.cross(hit - tri[i], edge)) / lengths[i]
        assert abs(dist - delta) < 0.15e-6, (dist, delta)
    for backend, traversal in (("auto", "adaptive"), ("embree", "robust"),
                               ("open3d", "adaptive")):
        config = DoubleSidedConfig(views=1, resolution=8, backend=backend)
        obs, wrong, bad = _observe_triangles(v, f, config, traversal)
        assert (obs, wrong, int(bad.sum())) == (2, 0, 0), (backend, traversal)


def test_face_on_box_counts_every_pixel_of_its_front_face():
    """A closed box seen face-on (one view, 200 x 200 rays) with its front face's diagonal
    through a line of pixel centres: every ray through the front face counts once, those
    along the diagonal too (fast Embree rays can slip through that edge to the back of the
    box; re-cast robustly they hit the front face near an edge, where hits are counted), the
    side faces are edge-on (grazing) and none counts: 100 x 100 observations."""
    from sdfprep.geometry.double_sided import _observe_triangles

    view = spiral(1)[0]
    e1, e2 = image_axes(-view)
    g = trimesh.creation.box(extents=(1.0, 1.0, 0.6))
    # box axes x, y, z -> e1, e2, forward (a rotation: e1 x e2 = forward)
    corners = np.asarray(g.vertices) @ np.stack([e1, e2, -view])
    v = np.vstack([OCTAHEDRON, corners * 1.03])
    f = np.asarray(g.faces) + len(OCTAHEDRON)
    for backend, traversal in (("auto", "adaptive"), ("embree", "robust"),
                               ("open3d", "adaptive")):
        config = DoubleSidedConfig(views=1, resolution=200, backend=backend)
        obs, wrong, bad = _observe_triangles(v, f, config, traversal)
        assert (obs, wrong, int(bad.sum())) == (100 * 100, 0, 0), (backend, traversal)


@pytest.fixture
def embree_calls(monkeypatch):
    """Every ray cast through Embree, logged: the traversal its scene was built with (robust
    or fast), the rays, their direction, whether barycentrics were asked for and the hits."""
    import embreex.mesh_construction  # noqa: F401  (binds EmbreeScene as a type first)
    import embreex.rtcore_scene as rtcore_scene

    from sdfprep.geometry import double_sided as ds

    robust_of = {}
    real_scene = rtcore_scene.EmbreeScene

    def scene(*args, **kwargs):
        s = real_scene(*args, **kwargs)
        robust_of[id(s)] = bool(kwargs.get("robust", True))  # embreex's default is robust
        return s

    monkeypatch.setattr(rtcore_scene, "EmbreeScene", scene)
    calls = []
    real_first_hits = ds._EmbreeCaster.first_hits

    def first_hits(self, origins, directions, with_uv=True):
        out = real_first_hits(self, origins, directions, with_uv)
        calls.append({"robust": robust_of[id(self.scene)], "origins": np.array(origins),
                      "direction": np.array(directions, np.float64).reshape(-1, 3)[0],
                      "uv": bool(with_uv), "hits": np.array(out[0] if with_uv else out)})
        return out

    monkeypatch.setattr(ds._EmbreeCaster, "first_hits", first_hits)
    return calls, robust_of


def _replay_adaptive(calls, unit):
    """Checks the logged casts against the adaptive scheme as documented in
    `_observe_triangles` and returns, per view, whether it was cast robustly throughout:
    a view is cast with fast rays (triangles only), then the rays whose hit is a back face
    (normal towards the ray's direction) are cast again robustly, with barycentrics; after
    a view with more than 25 % of its hits on back faces the next view is cast robustly,
    with barycentrics, in one go."""
    views = []
    for c in calls:
        if views and np.array_equal(views[-1][0]["direction"], c["direction"]):
            views[-1].append(c)
        else:
            views.append([c])

    def back_face(hits, direction):
        return (hits >= 0) & (unit[np.maximum(hits, 0)] @ direction > 0)

    robust_next, modes = False, []
    for group in views:
        first, direction = group[0], group[0]["direction"]
        modes.append(robust_next)
        if robust_next:
            assert len(group) == 1 and first["robust"] and first["uv"]
            back = back_face(first["hits"], direction)
            final = first["hits"]
        else:
            assert not first["robust"] and not first["uv"]
            back = back_face(first["hits"], direction)
            final = first["hits"].copy()
            if back.any():
                assert len(group) == 2 and group[1]["robust"] and group[1]["uv"]
                np.testing.assert_array_equal(group[1]["origins"], first["origins"][back])
                final[back] = group[1]["hits"]
            else:
                assert len(group) == 1
        robust_next = back.sum() > 0.25 * max((final >= 0).sum(), 1)
    return modes


def _four_ray_mesh(big_back):
    """Two views of 2 x 2 rays. In the first, a large triangle (face 0) takes three rays and
    a small one (face 1) the fourth; one of them faces away from the camera."""
    view = spiral(2)[0]
    e1, e2 = image_axes(-view)
    big = [p[0] * e1 + p[1] * e2 for p in ((-0.55, -0.55), (0.7, -0.55), (-0.55, 0.7))]
    small = [p[0] * e1 + p[1] * e2 for p in ((0.45, 0.45), (0.6, 0.45), (0.45, 0.6))]
    # counter-clockwise in (e1, e2) is a back face (normal along e1 x e2 = forward)
    big, small = (big, small[::-1]) if big_back else (big[::-1], small)
    v = np.vstack([OCTAHEDRON, 1.03 * np.array(big + small)])
    return v, np.array([[6, 7, 8], [9, 10, 11]])


def test_adaptive_traversal_recasts_back_faces_and_switches_after_back_facing_views(
        embree_calls):
    """Which rays go through which Embree traversal, against `_replay_adaptive`. Designed
    cases at the switch: one back-face hit of four (25 %, not more: the next view is fast)
    and three of four (the next view robust); a bowl, whose views switch both ways; and
    traversal="robust", one robust scene for every ray."""
    from sdfprep.geometry.double_sided import _observe
    from sdfprep.tolerances import DOUBLE_SIDED_ROBUST_SWITCH

    assert DOUBLE_SIDED_ROBUST_SWITCH == 0.25  # the designed cases sit at this threshold
    calls, robust_of = embree_calls
    for big_back, modes in ((False, [False, False]), (True, [False, True])):
        calls.clear()
        v, f = _four_ray_mesh(big_back)
        assert _observe(v, f, DoubleSidedConfig(views=2, resolution=2)) == (4, 0, 0)
        assert sorted(calls[0]["hits"]) == [0, 0, 0, 1]  # face 0 is hit thrice
        assert _replay_adaptive(calls, unit_normals(v, f)) == modes
    v, f = bowl()
    config = DoubleSidedConfig(views=16, resolution=40)
    calls.clear()
    _observe(v, f, config)
    modes = _replay_adaptive(calls, unit_normals(v, f))
    assert len(modes) == 16 and 2 <= sum(modes) <= 14
    calls.clear()
    robust_of.clear()
    assert _observe(v, f, config, traversal="robust")[0] > 0
    assert len(calls) == 16 and all(c["robust"] and c["uv"] for c in calls)
    assert list(robust_of.values()) == [True]  # one scene


def test_casters_build_the_traversal_asked_for(embree_calls):
    """Robust unless told otherwise; `robust=False` gives the fast traversal, through each
    backend that uses Embree; the lazy caster builds its (robust) scene on first use and
    answers as the caster it wraps, with or without barycentrics."""
    from sdfprep.geometry import double_sided as ds

    calls, robust_of = embree_calls
    v, f = sheet()
    vn = ds.normalised_mesh(v, f)[0]
    for make, robust in ((lambda: ds._EmbreeCaster(vn, f), True),
                         (lambda: ds._EmbreeCaster(vn, f, robust=False), False),
                         (lambda: ds._make_caster("embree", vn, f), True),
                         (lambda: ds._make_caster("auto", vn, f), True)) + tuple(
            (lambda b=b, r=r: ds._make_caster(b, vn, f, robust=r), r)
            for b in ("embree", "auto") for r in (True, False)):
        robust_of.clear()
        assert type(make()) is ds._EmbreeCaster
        assert list(robust_of.values()) == [robust]
    robust_of.clear()
    lazy = ds._LazyCaster(vn, f)
    assert robust_of == {}
    o = np.array([[0.1, 0.1, 1.0], [0.3, -0.2, 1.0], [2.0, 2.0, 1.0]], np.float32)
    d = np.array([[0.0, 0.0, -1.0]], np.float32)
    ids = lazy.first_hits(o, d, with_uv=False)
    assert list(robust_of.values()) == [True]
    assert isinstance(ids, np.ndarray) and ids.shape == (3,)
    np.testing.assert_array_equal(ids, ds._EmbreeCaster(vn, f).first_hits(o, d, with_uv=False))
    assert ids[0] >= 0 and ids[1] >= 0 and ids[2] == -1
    h, u, w = lazy.first_hits(o, d)
    np.testing.assert_array_equal(h, ids)


def test_casters_take_float64_rays():
    """origins and directions of any float dtype (Embree casts float32)."""
    from sdfprep.geometry import double_sided as ds

    v, f = sheet()
    vn = ds.normalised_mesh(v, f)[0]
    xy = np.stack(np.meshgrid(np.linspace(-0.8, 0.8, 9), np.linspace(-0.8, 0.8, 9)), -1)
    o = np.concatenate([xy.reshape(-1, 2), np.ones((81, 1))], axis=1)
    d = np.array([[0.05, -0.02, -1.0]])
    for robust in (True, False):
        caster = ds._EmbreeCaster(vn, f, robust=robust)
        ref = caster.first_hits(o.astype(np.float32), d.astype(np.float32))
        got = caster.first_hits(o, d)
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(caster.first_hits(o, d, with_uv=False), ref[0])
        assert (ref[0] >= 0).sum() > 10 and (ref[0] < 0).sum() > 10


def test_backend_choice_and_fallback_without_embreex(monkeypatch):
    """"open3d" never uses Embree (also for the re-casts), "embree" never falls back, "auto"
    takes Embree when embreex imports and open3d when it does not."""
    from sdfprep.errors import MissingDependencyError
    from sdfprep.geometry import double_sided as ds

    v, f = bowl()
    vn = ds.normalised_mesh(v, f)[0]
    assert type(ds._make_caster("open3d", vn, f)) is ds._Open3dCaster
    assert type(ds._make_caster("embree", vn, f)) is ds._EmbreeCaster
    assert type(ds._make_caster("auto", vn, f)) is ds._EmbreeCaster
    config = DoubleSidedConfig(views=8, resolution=40, backend="open3d")
    with_embree = double_sided_test(v, f, config)
    real_require = ds.require

    def no_embreex(module):
        if module.startswith("embreex"):
            raise MissingDependencyError(f"{module} is not installed (test)")
        return real_require(module)

    monkeypatch.setattr(ds, "require", no_embreex)
    with pytest.raises(MissingDependencyError):
        ds._make_caster("embree", vn, f)
    with pytest.raises(MissingDependencyError):
        double_sided_test(v, f, DoubleSidedConfig(views=8, resolution=40, backend="embree"))
    caster = ds._make_caster("auto", vn, f)
    assert type(caster) is ds._Open3dCaster
    o = np.array([[0.0, 0.0, 1.5], [3.0, 3.0, 1.5]], np.float32)
    hits = caster.first_hits(o, np.array([[0.0, 0.0, -1.0]], np.float32), with_uv=False)
    assert hits[0] >= 0 and hits[1] == -1
    r = double_sided_test(v, f, config)  # the bowl: back faces seen, none re-cast by Embree
    assert r == with_embree and r.rejected and r.bad_triangles > 0
    assert double_sided_test(v, f, DoubleSidedConfig(views=8, resolution=40)) == r


def test_degenerate_faces_raise_no_float_warnings():
    """A face on one point and a face on a line next to a sheet: no division warning, and
    the degenerate faces are never observed (the sheet's counts are unchanged)."""
    import warnings

    from sdfprep.geometry.double_sided import double_sided_triangles, normalised_mesh

    v, f = sheet()
    line = np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [0.4, 0.4, 0.4]])
    v2 = np.vstack([v, line])
    f2 = np.vstack([f, [[0, 0, 0], [len(v), len(v) + 1, len(v) + 2]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, norm, unit = normalised_mesh(v2, f2)
        r2, bad2 = double_sided_triangles(v2, f2, TINY)
    np.testing.assert_array_equal(unit[2:], 0.0)
    assert norm[2] == 0.0 and norm[3] < 1e-15
    r, bad = double_sided_triangles(v, f, TINY)
    assert (r2.observations, r2.wrong_observations, r2.bad_triangles, r2.triangles) == (
        r.observations, r.wrong_observations, r.bad_triangles, 4)
    np.testing.assert_array_equal(bad2, [True, True, False, False])


def test_outermost_pixels_reach_the_image_border():
    """Pixel centres run from -1 + 1/res to 1 - 1/res: a face-on rhombus whose corners lie
    on the normalised sphere (radius 1/1.03) is met by every centre (x, y) = 2/9 (i, j) of
    the 9 x 9 image with |i| + |j| <= 4, the outermost columns and rows included: 41."""
    from sdfprep.geometry.double_sided import _observe_triangles

    view = spiral(1)[0]
    e1, e2 = image_axes(-view)
    corners = [e1, e2, -e1, -e2]
    hub = 0.05 * e1 + 0.03 * e2  # a fan whose inner edges pass no pixel centre
    # counter-clockwise in (e1, e2) faces away: the fan turns clockwise to face the camera
    v = np.array([hub] + corners)
    f = np.array([[0, 2, 1], [0, 3, 2], [0, 4, 3], [0, 1, 4]])
    for backend, traversal in (("auto", "adaptive"), ("embree", "robust"),
                               ("open3d", "adaptive")):
        config = DoubleSidedConfig(views=1, resolution=9, backend=backend)
        obs, wrong, bad = _observe_triangles(v, f, config, traversal)
        assert (obs, wrong, int(bad.sum())) == (41, 0, 0), (backend, traversal)
