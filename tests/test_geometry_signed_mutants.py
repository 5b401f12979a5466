"""MeshSDF's dispatch and query loop, against references that do not use it: libigl's exact
winding numbers and point-mesh distances, the winding functions called directly, and the
contract written in the docstrings (dtypes, shapes, errors, batching). Written against the
survivors of the mutation run of sdfprep/geometry/signed.py (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep import MeshError, MeshSDF, signed_distance
from sdfprep.geometry import signed
from sdfprep.geometry.winding import fast_winding_numbers
from sdfprep.tolerances import WINDING_RAYS

from . import geometry_fixtures as fx

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

TRIANGLE = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))


def _exact(v, f, p):
    return igl.winding_number(np.asarray(v, np.float64), np.asarray(f, np.int64),
                              np.asarray(p, np.float64))


def test_one_triangle_has_its_winding_numbers():
    """A single triangle (one sign face) is not 'nothing left to enclose': just above its
    inside the winding number is ~-0.5 (libigl), not 0."""
    v, f = TRIANGLE
    m = MeshSDF(v, f)
    assert m.method == "fast_winding" and len(m.single.sign_faces) == 1
    p = np.array([[0.25, 0.25, 0.01], [0.25, 0.25, -0.01], [3.0, 3.0, 3.0]])
    w, n_exact = m.winding(p)
    ref = _exact(v, f, p)
    assert abs(ref[0]) > 0.45 and abs(ref[1]) > 0.45
    np.testing.assert_allclose(w, ref, atol=2e-2)
    fw, fk = fast_winding_numbers(m.single.vertices, m.single.sign_faces, p)
    np.testing.assert_array_equal(w, fw)
    assert n_exact == fk < len(p)


def test_nothing_left_to_sign_is_outside_everywhere():
    """The guard for a mesh whose single-sided reduction left no sign face: every winding
    number is 0 (one per point), none computed exactly, every distance positive. (No input
    found reaches it: the outermost faces are always visible and kept; the sign faces are
    emptied by hand here.)"""
    v, f = fx.box()
    m = MeshSDF(v, f)
    m._sign_faces = m._sign_faces[:0]
    p = np.array([[0.0, 0, 0], [0.1, 0.2, 0.1], [2.0, 0, 0]])
    w, n_exact = m.winding(p)
    assert w.shape == (3,) and w.dtype == np.float64 and not w.any() and n_exact == 0
    r = m.query(p)
    assert (r.distance > 0).all() and r.n_exact == 0
    np.testing.assert_allclose(r.distance, np.sqrt(igl.point_mesh_squared_distance(
        p, v, f)[0]), atol=1e-12)


def test_ray_winding_counts_no_exact_points_and_gives_float64():
    v, f = fx.box()
    m = MeshSDF(v, f)
    assert m.method == "ray_winding"
    p = np.array([[0.0, 0, 0], [0.3, 0.2, 0.1], [2.0, 0, 0], [0.0, 1.0, 0.0]])
    w, n_exact = m.winding(p)
    assert n_exact == 0 and w.dtype == np.float64
    np.testing.assert_array_equal(w, np.round(_exact(v, f, p)))
    r = m.query(p)
    assert r.n_exact == 0 and r.method == "ray_winding"
    np.testing.assert_allclose(r.distance, fx.box_sdf(p), atol=1e-12)


def test_patched_winding_is_the_patched_mesh_s_own():
    """An open mesh signed by patched winding: MeshSDF.winding is exactly what its
    PatchedWinding gives (winding numbers and the count of exact ones), not the exact sum
    over every point."""
    v, f = fx.open_sphere()
    m = MeshSDF(v, f)
    assert m.method == "patched_winding"
    p = fx.rng(3).uniform(-1.5, 1.5, (400, 3))
    w, n_exact = m.winding(p)
    w2, k2 = m._patched(p, WINDING_RAYS, None)
    np.testing.assert_array_equal(w, w2)
    assert n_exact == k2 < len(p)
    inside = np.linalg.norm(p, axis=1) < 0.9
    outside = np.linalg.norm(p, axis=1) > 1.1
    assert (w[inside] > 0.5).all() and (w[outside] < 0.5).all()


def test_fast_winding_counts_only_its_exact_points():
    """A mesh signed by fast winding (non-manifold): the count of exact points is the fast
    routine's, well below the number of points (exact_winding would count them all)."""
    (v, f), _ = fx.capsule_union()
    m = MeshSDF(v, f, method="fast_winding")
    p = fx.rng(4).uniform(-1.0, 1.0, (500, 3))
    w, n_exact = m.winding(p)
    fw, fk = fast_winding_numbers(m.single.vertices, m.single.sign_faces, p)
    np.testing.assert_array_equal(w, fw)
    assert n_exact == fk < len(p)
    e = MeshSDF(v, f, method="exact_winding")
    assert e.winding(p)[1] == len(p)


def test_query_checks_the_points_shape():
    m = MeshSDF(*fx.box())
    for bad in (np.zeros(3), np.zeros((4, 2)), np.zeros((2, 3, 1)), np.zeros((4, 4))):
        with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
            m.query(bad)


def test_query_result_dtypes_and_order_for_any_input_dtype():
    """Integer and float32 points give the float64 answers of the same values; nearest
    triangles are int64 indices of the caller's faces."""
    v, f = fx.box()
    m = MeshSDF(v, f)
    p64 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0.25, 0.125, 0.0]])
    ref = m.query(p64)
    assert ref.triangle.dtype == np.int64 and ref.distance.dtype == np.float64
    d2, tri, _ = igl.point_mesh_squared_distance(p64, v, f)
    np.testing.assert_allclose(np.abs(ref.distance), np.sqrt(d2), atol=1e-12)
    for i, t in enumerate(ref.triangle):  # the reported triangle is at that distance
        d_t = igl.point_mesh_squared_distance(p64[i:i + 1], v, f[t:t + 1])[0]
        np.testing.assert_allclose(np.sqrt(d_t), np.sqrt(d2[i]), atol=1e-12)
    for p in (p64.astype(np.float32), np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0]])):
        r = m.query(p)
        n = len(p)
        np.testing.assert_array_equal(r.distance, ref.distance[:n])
        np.testing.assert_array_equal(r.triangle, ref.triangle[:n])


@pytest.mark.parametrize("presorted", [False, True])
def test_batches_give_the_unbatched_answer(monkeypatch, presorted):
    """Points queried in batches of 7 (the last one short): the same distances, triangles,
    winding numbers and exact counts (summed over the batches, which hold the exactly
    recomputed points) as in one batch, in the caller's order."""
    from sdfprep.geometry.distance import spatial_order

    v, f = fx.open_sphere()
    m = MeshSDF(v, f, method="fast_winding")
    p = fx.rng(2).uniform(-1.2, 1.2, (60, 3))  # 5 near the hole are recomputed exactly
    if presorted:
        p = p[spatial_order(p)]
    one = m.query(p, presorted=presorted)
    monkeypatch.setattr(signed, "POINT_BATCH", 7)
    many = m.query(p, presorted=presorted)
    np.testing.assert_array_equal(many.distance, one.distance)
    np.testing.assert_array_equal(many.triangle, one.triangle)
    # the exact sums of the recomputed points differ in the last bit with the batch
    np.testing.assert_allclose(many.winding, one.winding, rtol=0, atol=1e-15)
    fw, fk = fast_winding_numbers(m.single.vertices, m.single.sign_faces, p)
    np.testing.assert_allclose(one.winding, fw, rtol=0, atol=1e-15)
    assert many.n_exact == one.n_exact == fk > 0  # summed over the batches


def test_query_order_is_only_for_locality():
    """Queried in the caller's order (``presorted=True`` on unsorted points) or along the
    space-filling curve: the same answers, bit for bit (each point's query is its own)."""
    (v, f), _ = fx.capsule_union()
    p = fx.rng(6).uniform(-1.0, 1.0, (200, 3))
    for method in ("ray_winding", "fast_winding", "patched_winding"):
        mesh = (v, f) if method != "patched_winding" else fx.open_sphere()
        m = MeshSDF(*mesh, method="auto" if method != "fast_winding" else method)
        a, b = m.query(p), m.query(p, presorted=True)
        np.testing.assert_array_equal(a.distance, b.distance)
        np.testing.assert_array_equal(a.winding, b.winding)
        np.testing.assert_array_equal(a.triangle, b.triangle)


def test_errors_and_attributes_name_the_mesh():
    v, f = fx.box()
    assert MeshSDF(v, f, name="mug").name == "mug"
    bad = v.copy()
    bad[0, 0] = np.nan
    with pytest.raises(MeshError, match=r"^mug\b"):
        MeshSDF(bad, f, name="mug")
    with pytest.raises(MeshError, match=r"^mesh\b"):  # the default name
        MeshSDF(bad, f)


def test_an_empty_reduction_is_a_mesh_error(monkeypatch):
    """If the twin reduction ever left no sign face, the mesh is refused with a MeshError
    naming it (it used to be an IndexError from the topology of an empty mesh)."""
    import dataclasses

    real = signed.single_sided
    monkeypatch.setattr(signed, "single_sided", lambda *a, **k: dataclasses.replace(
        real(*a, **k), sign_faces=np.zeros((0, 3), np.int64)))
    with pytest.raises(MeshError, match=r"^cup: the twin reduction left no face"):
        MeshSDF(*fx.box(), name="cup")


def test_signed_distance_uses_the_method_asked_for():
    v, f = fx.box()
    p = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    for method in ("exact_winding", "fast_winding", "ray_winding"):
        r = signed_distance(v, f, p, method=method, return_details=True)
        assert r.method == method
        np.testing.assert_allclose(r.distance, fx.box_sdf(p), atol=1e-12)
    assert signed_distance(v, f, p, method="exact_winding", return_details=True).n_exact == 2
