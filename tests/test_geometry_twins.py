"""Twin faces (ShapeNet's two-sided triangles) and certified distances.

Every closed test mesh, stored twice in each of the ways real ShapeNetCore.v2 files do it,
must give the same signed distances as the single-sided original; a doubled sheet must fail the
double-sided test; distances on sliver triangles must be exact (brute force and libigl).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sdfprep import MeshSDF, double_sided_test, signed_distance
from sdfprep.geometry.distance import TriangleScene, closest_point_on_triangles
from sdfprep.geometry.twins import single_sided, weld_positions
from sdfprep.geometry.winding import exact_winding_numbers, hierarchical_exact_winding_numbers

from . import geometry_fixtures as fx

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")


def doubled(v, f, order: str, seed: int = 0, duplicate_positions: bool = False,
            fraction: float = 1.0):
    """The mesh with (a fraction of) its triangles stored twice, the twin reversed.

    order: "first" (outward copy first), "last" (inward copy first), "mixed" (random per
    triangle), "shuffled" (both copies anywhere in the list). With ``duplicate_positions``
    the twins use a second copy of the vertex array (same positions, other indices), like
    ShapeNet's per-token vertices.
    """
    g = np.random.default_rng(seed)
    twin_v = len(v) if duplicate_positions else 0
    vv = np.vstack([v, v]) if duplicate_positions else v
    which = g.random(len(f)) < fraction
    rows = []
    for i, tri in enumerate(f):
        if not which[i]:
            rows.append(tri)
            continue
        inward = tri[::-1] + twin_v
        first = order == "first" or (order in ("mixed", "shuffled") and g.random() < 0.5)
        rows.extend([tri, inward] if first else [inward, tri])
    out = np.asarray(rows)
    if order == "shuffled":
        out = out[g.permutation(len(out))]
    return vv, out


CLOSED = {
    "sphere": lambda: fx.sphere(3),
    "box": lambda: fx.box(),
    "mug (overlapping parts)": fx.mug,
    "capsule union": lambda: fx.capsule_union()[0],
}
WAYS = [("first", False, 1.0), ("last", True, 1.0), ("mixed", True, 1.0),
        ("shuffled", False, 1.0), ("mixed", False, 0.5)]


@pytest.mark.parametrize("name", list(CLOSED))
@pytest.mark.parametrize("way", WAYS, ids=lambda w: f"{w[0]}-dup{int(w[1])}-{w[2]}")
def test_doubled_closed_mesh_gives_the_single_sided_sdf(name, way):
    v, f = CLOSED[name]()
    order, dup, fraction = way
    v2, f2 = doubled(v, f, order, seed=len(name), duplicate_positions=dup, fraction=fraction)
    p = fx.deepsdf_points(v, f, n_surface=1500, n_uniform=300, seed=3)
    ref = MeshSDF(v, f).query(p)
    got = MeshSDF(v2, f2)
    res = got.query(p)
    assert got.method == ref.method == "ray_winding"
    assert got.twins.opposite_sets == len(f2) - len(f) > 0
    # 1 um in a 10 cm object = 1e-5 of its size; exact here up to float64 round-off
    assert np.max(np.abs(res.distance - ref.distance)) <= 1e-9 * np.ptp(v)
    # triangle indices are the caller's, and lie at the same distance as the reference's
    tri = v2[f2[res.triangle]]
    d_tri = np.linalg.norm(closest_point_on_triangles(p, tri) - p, axis=1)
    assert np.max(np.abs(d_tri - np.abs(res.distance))) <= 1e-12 * np.ptp(v) + 1e-15


def test_doubled_soup_without_reduction_has_no_inside():
    """The bug this module exists for: winding numbers of a doubled soup vanish."""
    v, f = fx.sphere(3)
    v2, f2 = doubled(v, f, "last")
    w = igl.winding_number(v2, f2.astype(np.int64), np.zeros((1, 3)))
    assert abs(w[0]) < 1e-9
    assert signed_distance(v2, f2, np.zeros((1, 3)))[0] < 0  # sdfprep: inside


@pytest.mark.parametrize("order", ["first", "last", "mixed"])
def test_doubled_open_mesh_is_oriented_by_what_is_seen(order):
    """An open sphere stored twice: no volume to go by, only the visibility votes orient it."""
    v, f = fx.open_sphere(3)
    v2, f2 = doubled(v, f, order, seed=2, duplicate_positions=True)
    p = fx.deepsdf_points(v, f, n_surface=1500, n_uniform=300, seed=5)
    ref = MeshSDF(v, f)
    got = MeshSDF(v2, f2)
    assert got.method == ref.method == "patched_winding"
    assert got.twins.dropped_faces == 0 and got.twins.opposite_sets == len(f)
    np.testing.assert_allclose(got.query(p).distance, ref.query(p).distance, atol=1e-12)


def test_twin_report_counts_sets_and_windings():
    v, f = fx.box()
    # two same-winding copies of triangle 0, an opposite twin of triangle 1, a degenerate face
    f2 = np.vstack([f, f[:1], f[1:2, ::-1], [[0, 0, 1]]])
    s = single_sided(v, f2)
    assert s.report.twin_sets == 2
    assert s.report.opposite_sets == 1
    assert s.report.duplicate_faces == 2
    assert len(s.sign_faces) == len(f)
    assert len(s.distance_faces) == len(f) + 1  # the degenerate face is a segment: kept
    assert s.distance_index[-1] == len(f2) - 1


def test_weld_merges_signed_zero_and_keeps_first_order():
    v = np.array([[0.0, 1.0, 2.0], [-0.0, 1.0, 2.0], [3.0, 3.0, 3.0], [0.0, 1.0, 2.0]])
    w, inv = weld_positions(v)
    assert len(w) == 2 and np.array_equal(inv, [0, 0, 1, 0])
    assert np.array_equal(w[inv], v + 0.0)


def test_flipped_faces_of_a_closed_mesh_are_corrected():
    v, f = fx.sphere(3)
    g = np.random.default_rng(0)
    flip = g.random(len(f)) < 0.03
    f2 = f.copy()
    f2[flip] = f2[flip][:, ::-1]
    p = fx.deepsdf_points(v, f, n_surface=1500, n_uniform=300, seed=4)
    m = MeshSDF(v, f2)
    assert m.method == "ray_winding" and m.twins.reoriented_faces == flip.sum()
    np.testing.assert_allclose(m.query(p).distance, signed_distance(v, f, p), atol=1e-12)


def test_inward_doubled_wall_inside_a_box_is_left_out():
    """A doubled wall inside a closed box (never seen from outside) adds nothing."""
    v, f = fx.box(extents=(1.0, 1.0, 1.0))
    wall = np.array([[0.0, -0.4, -0.4], [0.0, 0.4, -0.4], [0.0, 0.4, 0.4], [0.0, -0.4, 0.4]])
    wf = np.array([[0, 1, 2], [0, 2, 3]]) + len(v)
    v2 = np.vstack([v, wall])
    f2 = np.vstack([f, wf, wf[:, ::-1]])
    m = MeshSDF(v2, f2)
    assert m.twins.dropped_faces == 2
    p = np.array([[0.01, 0.0, 0.0], [-0.01, 0.1, 0.1], [0.3, 0.3, 0.3], [0.6, 0.0, 0.0]])
    d = m.query(p).distance
    assert (d[:3] < 0).all() and d[3] > 0
    assert d[0] == pytest.approx(-0.01)  # the wall's distance still counts


def sheet(n=16):
    """An open, wavy square sheet (z = height field) of 2 n^2 triangles."""
    x, y = np.meshgrid(np.linspace(-1, 1, n + 1), np.linspace(-1, 1, n + 1))
    z = 0.1 * np.sin(2 * x) * np.cos(3 * y)
    v = np.stack([x, y, z], -1).reshape(-1, 3)
    i = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    return v, np.vstack([np.c_[a, b, c], np.c_[a, c, d]])


def test_doubled_sheet_is_rejected_and_doubled_closed_surface_kept():
    v, f = sheet()
    v2, f2 = doubled(v, f, "mixed", duplicate_positions=True)
    ds = double_sided_test(v2, f2)
    assert ds.rejected and ds.bad_tri_ratio > 0.5
    m = MeshSDF(v2, f2)
    assert m.twins.sheet_faces > 0.5 * len(f)
    sv, sf = doubled(*fx.sphere(3), "last", duplicate_positions=True)
    assert not double_sided_test(sv, sf).rejected


def messy_open_mesh(seed=0):
    """Overlapping parts, holes, flipped faces, a non-manifold fin, partly doubled."""
    g = np.random.default_rng(seed)
    parts = []
    for _ in range(6):
        v, f = fx.sphere(2, radius=g.uniform(0.2, 0.5), centre=g.uniform(-0.5, 0.5, 3))
        keep = g.random(len(f)) > 0.03  # holes
        f = f[keep]
        flip = g.random(len(f)) < 0.02
        f[flip] = f[flip][:, ::-1]
        parts.append((v, f))
    v, f = fx.concatenate(*parts)
    fin = np.array([[f[0, 0], f[0, 1], len(v)]])  # a third face on an existing edge
    v = np.vstack([v, v[f[0, 0]] + [0.0, 0.0, 0.3]])
    f = np.vstack([f, fin])
    return doubled(v, f, "mixed", seed=seed, fraction=0.5)


def test_hierarchical_exact_winding_equals_the_full_sum():
    v, f = messy_open_mesh()
    s = single_sided(v, f)
    p = np.random.default_rng(1).uniform(-1, 1, (400, 3))
    fast = hierarchical_exact_winding_numbers(s.vertices, s.sign_faces, p)
    full = exact_winding_numbers(s.vertices, s.sign_faces, p)
    assert np.max(np.abs(fast - full)) < 1e-9


def test_messy_mesh_is_signed_like_its_single_sided_reference():
    """Against libigl's exact winding number of the un-doubled, un-flipped soup."""
    g = np.random.default_rng(5)
    parts = []
    for _ in range(5):
        parts.append(fx.sphere(2, radius=g.uniform(0.2, 0.5), centre=g.uniform(-0.5, 0.5, 3)))
    v, f = fx.concatenate(*parts)
    f = f[g.random(len(f)) > 0.02]  # holes
    flip = g.random(len(f)) < 0.02
    stored = f.copy()
    stored[flip] = stored[flip][:, ::-1]
    v2, f2 = doubled(v, stored, "shuffled", seed=1, fraction=0.6)
    p = fx.deepsdf_points(v, f, n_surface=1500, n_uniform=300, seed=6)
    res = MeshSDF(v2, f2).query(p)
    w = igl.winding_number(v, f.astype(np.int64), p)
    sq, _, _ = igl.point_mesh_squared_distance(p, v, f.astype(np.int64))
    far = np.sqrt(sq) > 1e-3
    assert ((res.distance < 0) == (w > 0.5))[far].mean() >= 0.999
    np.testing.assert_allclose(np.abs(res.distance), np.sqrt(sq), rtol=1e-9, atol=1e-14)


# ----------------------------------------------------------------- certified distances
def exact_point_triangle_sq(p, a, b, c):
    """Squared distance from p to triangle abc in exact rational arithmetic (floats are exact
    rationals): Ericson's region tests, whose float evaluation is unreliable on needles."""
    from fractions import Fraction as Q

    p, a, b, c = ([Q(float(x)) for x in q] for q in (p, a, b, c))

    def sub(x, y):
        return [x[i] - y[i] for i in range(3)]

    def dot(x, y):
        return sum(x[i] * y[i] for i in range(3))

    def at(o, d, t):
        return [o[i] + t * d[i] for i in range(3)]

    ab, ac, ap = sub(b, a), sub(c, a), sub(p, a)
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = sub(p, b), sub(p, c)
    d3, d4, d5, d6 = dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    if d1 <= 0 and d2 <= 0:
        q = a
    elif d3 >= 0 and d4 <= d3:
        q = b
    elif d6 >= 0 and d5 <= d6:
        q = c
    elif vc <= 0 and d1 >= 0 and d3 <= 0:
        q = at(a, ab, d1 / (d1 - d3))
    elif vb <= 0 and d2 >= 0 and d6 <= 0:
        q = at(a, ac, d2 / (d2 - d6))
    elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        q = at(b, sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6)))
    else:
        den = va + vb + vc
        q = [a[i] + ab[i] * vb / den + ac[i] * vc / den for i in range(3)]
    d = sub(p, q)
    return dot(d, d)


def brute_force_distance(v, f, p):
    """Distance to every triangle, minimum: the definition, no search structure.

    Every triangle in extended precision (np.longdouble); then, per point, the triangles
    within 1e-3 of the minimum again in exact rational arithmetic: on needles of quality 1e-9
    the closest-point formula loses ~1e-5 of the distance even in extended precision (found
    by hypothesis)."""
    wide = np.longdouble
    vl, pl = np.asarray(v, wide), np.asarray(p, wide)
    all_d = np.empty((len(p), len(f)), dtype=wide)
    for t in range(len(f)):
        tri = np.broadcast_to(vl[f[t]], (len(p), 3, 3))
        all_d[:, t] = np.sqrt(((closest_point_on_triangles(pl, tri) - pl) ** 2).sum(axis=1))
    best = all_d.min(axis=1)
    out = best.astype(np.float64)
    for i in range(len(p)):
        near = np.flatnonzero(all_d[i] <= best[i] * (1 + 1e-3) + 1e-12)
        sq = min(exact_point_triangle_sq(p[i], *v[f[t]]) for t in near)
        out[i] = np.sqrt(float(sq))
    return out


def sliver_mesh(g, n_tri: int, quality_exp: float):
    """Random triangles, many of them slivers of quality ~10^quality_exp or near-degenerate."""
    tris = []
    for _ in range(n_tri):
        a, b = g.uniform(-1, 1, 3), g.uniform(-1, 1, 3)
        n = np.cross(b - a, g.normal(size=3))
        n /= np.linalg.norm(n)
        q = 10.0 ** g.uniform(quality_exp, 0)
        c = a + g.random() * (b - a) + n * q * np.linalg.norm(b - a)
        tris.append([a, b, c])
    v = np.asarray(tris).reshape(-1, 3)
    return v, np.arange(len(v)).reshape(-1, 3)


@given(seed=st.integers(0, 2**31 - 1), quality_exp=st.floats(-9, -1))
@example(seed=2178, quality_exp=-9.0)  # libigl's closest point 2.1e-8 too far (see below)
@example(seed=16191, quality_exp=-9.0)
@example(seed=117, quality_exp=-9.0)
# derandomize: the same 40 examples in every run, so CI cannot meet a new one by chance; the
# cases random runs found are pinned above (seeds 117, 2178 and 16191 failed libigl's bound,
# and sdfprep's before it searched slivers as their edges too: tolerances.SLIVER_QUALITY).
# 3,000 seeds at quality_exp=-9 (the worst) all pass; the largest error was 0.92 of the bound.
@settings(max_examples=40, deadline=None, derandomize=True)
def test_distances_on_slivers_are_exact(seed, quality_exp):
    g = np.random.default_rng(seed)
    v, f = sliver_mesh(g, 40, quality_exp)
    p = np.vstack([v[g.integers(0, len(v), 150)] + g.normal(0, 10.0 ** g.uniform(-6, -1),
                                                          (150, 3)),
                   g.uniform(-1.5, 1.5, (50, 3))])
    got = np.abs(MeshSDF(v, f, method="exact_winding").query(p).distance)
    ref = brute_force_distance(v, f, p)
    sq, _, _ = igl.point_mesh_squared_distance(p, v, f.astype(np.int64))
    # 1e-6 of the distance, plus 1e-10 of the mesh size: float64 cannot place the plane of a
    # needle of quality 1e-9 more precisely (a point 2.8e-6 from one was off by 3.6e-11, 1.8e-11
    # of the size, in libigl and sdfprep alike, against exact rational arithmetic)
    bound = 1e-6 * ref + 1e-10 * np.ptp(v)
    assert np.all(np.abs(got - ref) <= bound)
    # libigl's own closest point can miss by up to ~the height of a flat sliver (seed=2178,
    # quality_exp=-9: 2.1e-8 too far, height 1.8e-8, a 2-unit mesh); sdfprep bounds it by the
    # triangle's edges, so it is never farther than libigl
    assert np.all(got <= np.sqrt(sq) + bound)


def sliver_strip(n=100, width=1e-3, bend=0.05):
    """A CAD-like ruled surface: n long slivers (1 x ``width``) side by side, gently curved."""
    ys = np.arange(n + 1) * width
    z = bend * np.sin(ys / ys.max() * 3)
    v = np.vstack([np.c_[np.zeros(n + 1), ys, z], np.c_[np.ones(n + 1), ys, z]])
    i = np.arange(n)
    f = np.vstack([np.c_[i, n + 1 + i, i + 1], np.c_[i + 1, n + 1 + i, n + 2 + i]])
    return v, f


def test_float32_search_is_not_enough_on_slivers():
    """The previous engine (open3d's float32 candidate, float64 distance to it) fails the bound
    on a strip of slivers (up to 12x the true distance); the certified search does not."""
    v, f = sliver_strip()
    g = np.random.default_rng(0)
    p = np.c_[g.uniform(0, 1, 3000), g.uniform(0, 0.1, 3000), g.uniform(-0.02, 0.02, 3000)]
    ref = brute_force_distance(v, f, p)
    old, _, _ = TriangleScene(v, f).distance(p, threads=1, refine=True)
    assert np.mean(np.abs(old - ref) > 1e-6 * ref) > 0.05  # float32 search: wrong often
    new = np.abs(signed_distance(v, f, p))
    assert np.all(np.abs(new - ref) <= 1e-6 * ref)


def test_flat_sheet_has_no_inside():
    """Patching a flat sheet's hole puts the patch on the sheet itself (coincident faces, which
    a ray reports once): the patched method must not be used there (it called 13 % of the
    points near the sheet inside); exact winding numbers never exceed 0.5."""
    v, f = sheet()
    v[:, 2] = 0.0
    m = MeshSDF(v, f)
    assert m.method == "fast_winding"
    p = np.random.default_rng(0).normal(0, 0.05, (3000, 3))
    res = m.query(p)
    assert (res.distance > 0).all() and np.abs(res.winding).max() < 0.5


def test_row_keys_give_the_scalar_keys_sets(monkeypatch):
    """Above 2,000,000 vertices the position triples are compared as rows instead of int64
    keys: forced here on a messy doubled mesh, the single-sided mesh is the same (the same
    representatives, sets and orientations)."""
    from sdfprep.geometry import twins

    v, f = fx.capsule_union()[0]
    rng = fx.rng(8)
    doubled = np.concatenate([f, f[:, ::-1]])[rng.permutation(2 * len(f))]
    doubled = np.concatenate([doubled, doubled[:50]])  # same-winding duplicates too
    scalar = twins.single_sided(v, doubled)
    monkeypatch.setattr(twins, "_SCALAR_KEY_MAX_VERTICES", 0)
    rows = twins.single_sided(v, doubled)
    for name in ("vertices", "sign_faces", "distance_faces", "distance_index"):
        np.testing.assert_array_equal(getattr(rows, name), getattr(scalar, name), name)
    assert rows.report == scalar.report
    assert scalar.report.twin_sets == len(f) and scalar.report.opposite_sets == len(f)


def test_every_kind_of_degenerate_face_is_kept_for_distances_only():
    """Faces with two equal corners (first-second, second-third, first-third) sign nothing:
    the sign faces are the box's; the distance faces hold them after the box's, with their
    input indices."""
    from sdfprep.geometry.twins import single_sided

    v, f = fx.box()
    bad = np.array([[0, 0, 1], [2, 3, 3], [4, 5, 4]])
    s = single_sided(v, np.concatenate([f, bad]))
    ref = single_sided(v, f)
    np.testing.assert_array_equal(s.sign_faces, ref.sign_faces)
    assert s.distance_index[-3:].tolist() == [12, 13, 14]
    assert len(s.distance_faces) == 15


def test_twin_report_as_dict_is_its_fields():
    from sdfprep.geometry.twins import TwinReport

    r = TwinReport(twin_sets=3, opposite_sets=2, duplicate_faces=4, reoriented_faces=1,
                   dropped_faces=5, sheet_faces=6, patches=7, welded_vertices=8)
    assert r.as_dict() == {"twin_sets": 3, "opposite_sets": 2, "duplicate_faces": 4,
                           "reoriented_faces": 1, "dropped_faces": 5, "sheet_faces": 6,
                           "patches": 7, "welded_vertices": 8}
