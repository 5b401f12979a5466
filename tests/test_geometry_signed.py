"""signed_distance against exact references: analytic shapes and libigl.

Acceptance (issue 2): sign agreement >= 99.99 % on points farther than 1e-4 (normalised units)
from the surface; distance error <= 1e-6 relative to the mesh size.
"""

from __future__ import annotations

import numpy as np
import pytest

import sdfprep
from sdfprep import MeshError, MeshSDF, signed_distance
from sdfprep.geometry.winding import exact_winding_numbers

from . import geometry_fixtures as fx

igl = pytest.importorskip("igl", reason="libigl is the exact reference: pip install -e '.[dev]'")

SIGN_AGREEMENT = 0.9999
FAR = 1e-4  # normalised units
DIST_REL = 1e-6


def mesh_size(v):
    return float(np.linalg.norm(v.max(0) - v.min(0)))


def libigl_reference(v, f, p):
    """Exact unsigned distance and exact generalised winding number (inside: w > 0.5)."""
    sq, _, _ = igl.point_mesh_squared_distance(p, v, f.astype(np.int64))
    w = igl.winding_number(v, f.astype(np.int64), p)
    return np.sqrt(sq), w


def check_against_libigl(v, f, p, expect_method):
    res = signed_distance(v, f, p, return_details=True)
    assert res.method == expect_method
    dist, w = libigl_reference(v, f, p)
    size = mesh_size(v)
    # magnitude: exact point-to-triangle distance
    assert np.max(np.abs(np.abs(res.distance) - dist)) <= DIST_REL * size
    # sign: winding number > 0.5 means inside; judged on points not on the surface
    far = dist > FAR * size / 2
    agree = ((res.distance < 0) == (w > 0.5))[far].mean()
    assert agree >= SIGN_AGREEMENT, f"sign agreement {agree:.6f}"
    return res, dist, w


def test_watertight_single_body_against_libigl():
    v, f = fx.sphere(subdivisions=3)
    p = fx.deepsdf_points(v, f, seed=1)
    res, _, w = check_against_libigl(v, f, p, "ray_winding")
    assert set(np.unique(np.round(w[np.abs(res.distance) > 1e-3]))) <= {0.0, 1.0}


def test_overlapping_closed_parts_against_libigl():
    """A mug whose handle pierces the body: winding 2 in the overlap must be inside."""
    v, f = fx.mug()
    p = fx.deepsdf_points(v, f, seed=2)
    res, dist, w = check_against_libigl(v, f, p, "ray_winding")
    overlap = w > 1.5
    assert overlap.sum() > 20, "fixture must have points inside both parts"
    assert (res.distance[overlap] < 0).all()


def test_open_mesh_against_libigl():
    v, f = fx.open_sphere()
    assert not sdfprep.mesh_topology(v, f).is_closed
    p = fx.deepsdf_points(v, f, seed=3)
    res, _, w = check_against_libigl(v, f, p, "patched_winding")
    # fractional winding numbers exist near the holes, and the rule is w > 0.5
    assert ((w > 0.05) & (w < 0.95)).any()
    assert_patched_winding_exact_where_it_decides(res.winding, w)


def assert_patched_winding_exact_where_it_decides(ours, exact):
    """The patched method is exact (to round-off) within its margin of the 0.5 threshold,
    where every patch is evaluated exactly; elsewhere far patches use their dipole term, whose
    error must stay far below the margin so that the sign is exact (measured ~1.4e-3)."""
    from sdfprep.geometry.winding import PatchedWinding

    near = np.abs(ours - 0.5) < PatchedWinding.MARGIN
    assert near.any()
    assert np.max(np.abs(ours[near] - exact[near])) < 1e-9
    assert np.max(np.abs(ours - exact)) < 0.1 * PatchedWinding.MARGIN


def test_open_mesh_with_many_small_holes_and_pinch_vertices():
    """Random faces removed: holes sharing vertices (pinched boundary) still patch exactly."""
    v, f = fx.sphere(subdivisions=4)
    keep = fx.rng(30).random(len(f)) > 0.03
    p = fx.deepsdf_points(v, f[keep], seed=31)
    res, _, w = check_against_libigl(v, f[keep], p, "patched_winding")
    assert_patched_winding_exact_where_it_decides(res.winding, w)


def test_non_manifold_open_mesh_uses_fast_winding():
    """A fin glued along an edge (three faces on one edge): hierarchical winding numbers."""
    v, f = fx.sphere(subdivisions=3)
    e0, e1 = f[0, 0], f[0, 1]
    tip = v[[e0, e1]].mean(axis=0) * 1.5
    v2 = np.vstack([v, tip])
    f3 = np.vstack([f, [[e0, e1, len(v)]]])  # closed sphere + fin: edge (e0, e1) has 3 faces
    assert sdfprep.mesh_topology(v2, f3).nonmanifold_edges == 1
    p = fx.deepsdf_points(v, f, seed=32)
    check_against_libigl(v2, f3, p, "fast_winding")


def test_inward_oriented_closed_mesh_is_flipped():
    v, f = fx.sphere(subdivisions=2)
    p = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, -0.3], [2.0, 0.0, 0.0]])
    d = signed_distance(v, f[:, ::-1], p)
    assert d[0] < 0 and d[1] < 0 and d[2] > 0


def test_box_exact_analytic():
    ext = (1.0, 0.8, 0.6)
    v, f = fx.box(ext)
    p = fx.rng(4).uniform(-1.0, 1.0, (20000, 3))
    d = signed_distance(v, f, p)
    ref = fx.box_sdf(p, ext)
    assert np.max(np.abs(d - ref)) <= DIST_REL * mesh_size(v)


@pytest.mark.parametrize(
    "c2, method",
    [((0.2, 0.1, 0.07), "ray_winding"),
     # bottom faces of both boxes in the plane z = -0.2: a ray reports one of the two
     # coincident hits, so the mesh is detected and signed by winding numbers instead
     ((0.2, 0.1, 0.05), "fast_winding")],
)
def test_box_union_multipart_exact_analytic(c2, method):
    """Two overlapping closed boxes in one soup: sign of the union, distance to the soup."""
    e1, c1 = (1.0, 0.4, 0.4), (0.0, 0.0, 0.0)
    e2 = (0.4, 1.0, 0.5)
    v, f = fx.concatenate(fx.box(e1, c1), fx.box(e2, c2))
    p = fx.rng(5).uniform(-0.8, 0.8, (20000, 3))
    res = signed_distance(v, f, p, return_details=True)
    assert res.method == method
    s1, s2 = fx.box_sdf(p, e1, c1), fx.box_sdf(p, e2, c2)
    inside = (s1 < 0) | (s2 < 0)
    far = np.minimum(np.abs(s1), np.abs(s2)) > FAR
    assert ((res.distance < 0) == inside)[far].all()
    soup_distance = np.minimum(np.abs(s1), np.abs(s2))
    assert np.max(np.abs(np.abs(res.distance) - soup_distance)) <= DIST_REL * mesh_size(v)
    np.testing.assert_allclose(res.winding[(s1 < -FAR) & (s2 < -FAR)], 2.0, atol=1e-2)


def test_sphere_analytic_within_tessellation_error():
    v, f = fx.sphere(subdivisions=5)
    p = fx.rng(6).uniform(-1.5, 1.5, (20000, 3))
    d = signed_distance(v, f, p)
    ref = np.linalg.norm(p, axis=1) - 1.0
    # icosphere level 5: vertices on the sphere, faces at most ~6e-4 inside it
    tess = 1.0 - np.linalg.norm(v[f].mean(axis=1), axis=1).min()
    assert np.max(np.abs(d - ref)) <= tess + 1e-9
    far = np.abs(ref) > tess
    assert ((d < 0) == (ref < 0))[far].all()


def test_capsule_union_analytic():
    (v, f), caps = fx.capsule_union()
    p = fx.deepsdf_points(v, f, seed=7)
    d = signed_distance(v, f, p)
    per_part = np.stack([fx.capsule_sdf(p, a, b, r) for a, b, r in caps])
    union = per_part.min(axis=0)
    # polygonal capsules lie within ~r(1 - cos(pi/24)) of the analytic surface
    tess = 0.25 * (1 - np.cos(np.pi / 24)) * 1.5
    far = np.abs(per_part).min(axis=0) > tess
    assert ((d < 0) == (union < 0))[far].mean() >= SIGN_AGREEMENT
    soup = np.abs(per_part).min(axis=0)
    assert np.max(np.abs(np.abs(d) - soup)) <= tess


def test_exact_winding_matches_libigl():
    v, f = fx.open_sphere(subdivisions=2)
    p = fx.rng(8).uniform(-1.2, 1.2, (500, 3))
    np.testing.assert_allclose(exact_winding_numbers(v, f, p), igl.winding_number(v, f, p),
                               atol=1e-9)


def test_methods_and_forced_method():
    v, f = fx.sphere(subdivisions=2)
    p = fx.rng(9).uniform(-1.2, 1.2, (300, 3))
    a = signed_distance(v, f, p, method="ray_winding")
    b = signed_distance(v, f, p, method="fast_winding")
    c = signed_distance(v, f, p, method="exact_winding")
    np.testing.assert_array_equal(np.sign(a), np.sign(c))
    np.testing.assert_array_equal(np.sign(b), np.sign(c))
    vo, fo = fx.open_sphere(2)
    po = fx.rng(9).uniform(-1.2, 1.2, (300, 3))
    np.testing.assert_array_equal(
        np.sign(signed_distance(vo, fo, po, method="patched_winding")),
        np.sign(signed_distance(vo, fo, po, method="exact_winding")))
    with pytest.raises(sdfprep.ConfigError):
        MeshSDF(*fx.open_sphere(2), method="ray_winding")
    with pytest.raises(sdfprep.ConfigError):
        MeshSDF(v, f, method="parity")


def test_texture_seam_duplicates_are_still_closed():
    """Duplicated vertices along a seam (YCB textured_simple.obj) must not make it 'open'."""
    v, f = fx.sphere(subdivisions=2)
    v2 = np.vstack([v, v[f[:40].reshape(-1)]])
    f2 = f.copy()
    f2[:40] = len(v) + np.arange(120).reshape(40, 3)
    assert sdfprep.mesh_topology(v2, f2).is_closed
    assert MeshSDF(v2, f2).method == "ray_winding"


def test_batching_and_threads_give_identical_results(monkeypatch):
    v, f = fx.mug()
    p = fx.deepsdf_points(v, f, n_surface=3000, seed=10)
    full = signed_distance(v, f, p, threads=1)
    monkeypatch.setattr("sdfprep.geometry.signed.POINT_BATCH", 777)
    batched = signed_distance(v, f, p, threads=2)
    np.testing.assert_array_equal(full, batched)


def test_far_from_origin_metres_frame():
    """A 10 cm object 0.8 m from the camera: float32 BVH must not cost precision."""
    ext = (0.1, 0.08, 0.06)
    centre = (0.3, -0.2, 0.8)
    v, f = fx.box(ext, centre)
    p = np.asarray(centre) + fx.rng(11).uniform(-0.1, 0.1, (5000, 3))
    d = signed_distance(v, f, p)
    assert np.max(np.abs(d - fx.box_sdf(p, ext, centre))) <= DIST_REL * mesh_size(v)


@pytest.mark.parametrize(
    "vertices, faces, message",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "empty"),
        (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), "NaN"),
        (np.eye(3), np.array([[0, 1, 3]]), "indices"),
        (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.array([[0, 1, 2]]), "degenerate"),
        (np.eye(3), np.array([[0.0, 1.0, 2.0]]), "integers"),
    ],
)
def test_bad_meshes_raise_mesh_error(vertices, faces, message):
    with pytest.raises(MeshError, match=message):
        signed_distance(vertices, faces, np.zeros((1, 3)))


def _posed_stand_in_hand(curl: float):
    from sdfprep.mano import close_wrist, mano_forward, model_from_dict
    from sdfprep.synthetic.mano import make_synthetic_mano

    model = model_from_dict(make_synthetic_mano("right"), source="<syn>", side="right")
    pose = np.zeros(48)
    # flex every finger joint about the same axis: a fist whose fingers press into the palm
    pose[3:] = np.tile([0.0, 0.0, curl], 15)
    out = mano_forward(model, pose, pose_format="axisang", flat_hand_mean=True)
    return out.vertices, close_wrist(model.faces)


@pytest.mark.parametrize("curl", [0.0, 1.6], ids=["open hand", "self-intersecting fist"])
def test_closed_hand_against_libigl(curl):
    """The MANO-topology stand-in closed at the wrist; in a tight fist its fingers overlap."""
    v, f = _posed_stand_in_hand(curl)
    assert sdfprep.mesh_topology(v, f).is_closed
    p = fx.deepsdf_points(v, f, n_surface=6000, seed=40 + int(curl * 10))
    res, dist, w = check_against_libigl(v, f, p, "ray_winding")
    if curl:
        overlap = w > 1.5
        assert overlap.sum() > 0, "the fist must self-intersect for this test to mean anything"
        assert (res.distance[overlap] < 0).all()
