"""The orientation rules of `sdfprep.geometry.twins` that the doubled-mesh tests do not reach:
what decides a patch no ray sees (the fixed faces' majority, the volume of a closed patch, far
from the origin too, a patch of zero volume, a lone unseen triangle), the visibility votes and
the sheet count (scripted pixel counts), the per-face pixel counts of `_visibility` (a float64
brute-force ray caster written here) and its robust traversal, the vertex-order parity, the
edge keys of `_manifold_pairs` for large vertex ids and the report's fields. Written against
the survivors of the mutation run of sdfprep/geometry/twins.py (docs/testing.md); each test
names the mutants it kills.

The expected orientations are built by hand: an outer box (single-sided, outward) hides what
is inside it from every ray, and the parts inside are stored with known windings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdfprep.geometry import twins
from sdfprep.geometry.twins import _even_permutation, _manifold_pairs, single_sided

from . import geometry_fixtures as fx
from .geometry_fixtures import image_axes, ray_triangle, spiral


def canonical(faces):
    """Oriented triangles as a set: each rotated to start at its smallest vertex."""
    out = set()
    for t in np.asarray(faces).tolist():
        k = t.index(min(t))
        out.add(tuple(t[k:] + t[:k]))
    return out


def outer_box(offset=(0.0, 0.0, 0.0)):
    """A closed, outward 4 x 4 x 4 box: everything inside it is hidden from every ray."""
    return fx.box(extents=(4.0, 4.0, 4.0), centre=offset)


def stored_twice(f, first_reversed):
    """Each face twice, the second copy reversed; where `first_reversed`, the reversed copy is
    stored first (the set's stored winding is then inward)."""
    rows = []
    for tri, rev in zip(f, first_reversed, strict=True):
        rows.extend([tri[::-1], tri] if rev else [tri, tri[::-1]])
    return np.asarray(rows)


def scene(parts):
    """One vertex array and the face arrays of `parts` ((vertices, faces) pairs whose faces
    index their own vertices, the outer box first), renumbered into it. Positions are
    distinct, so welding keeps every vertex in order and the returned indices are the welded
    ones."""
    v, f = [parts[0][0]], [parts[0][1]]
    off = len(parts[0][0])
    for pv, pf in parts[1:]:
        v.append(pv)
        f.append(pf + off)
        off += len(pv)
    return np.vstack(v), f


# ------------------------------------------------------------- unseen patches
@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (1e9, -1e9, 5e8)], ids=["origin", "far"])
def test_hidden_closed_free_shells_are_turned_to_positive_volume(offset):
    """Four small doubled spheres (volume 0.11 each) inside a closed box: no ray reaches them
    and both windings of every face are stored, so only the volume can orient them; the
    stored (first-copy) windings are mixed at random. Every face must come out outward, none
    dropped. Kills in `_orient_patches`: `vol = None`, `weights=None` / no weights for the
    volume (face counts, always positive), `patch_open` from face counts or `>= 0` (every
    patch open), `closed_left` from `decision != 0` / `== 1`, `decision[closed_left] = None`,
    `np.where(None, ...)`, either branch of the volume `np.where` set to None, `< 1`, `+1`;
    in `_manifold_pairs` `bad = None`, `counts == 2`, `counts != 3` (manifold faces called
    open). Far from the origin (`far`, the box at (1e9, -1e9, 5e8)) the triple products must
    be taken about the mesh's centre: `0.5 / (...)`, `1.5 * (...)`, `min - max`,
    `min(axis=None)`, `max(axis=None)` and `v + centre` put the reference point >= 5e8 away
    on two axes (or at infinity), where the rounding of each term (~1e17 x 1e-16) swamps the
    volume (0.11) and turns shells at random. (An offset along one axis is not enough: the
    terms then grow like the distance, not its square.)"""
    g = np.random.default_rng(3)
    off = np.asarray(offset)
    box_v, box_f = outer_box(off)
    spheres = [fx.sphere(1, radius=0.3, centre=off + c)
               for c in ([-0.8, 0.3, 0.2], [0.9, -0.4, -0.5], [0.2, 1.1, -1.0], [-0.3, -1.2, 1.1])]
    first_reversed = [g.random(len(sf)) < 0.5 for _, sf in spheres]
    v, (bf, *sfs) = scene([(box_v, box_f)] + spheres)
    faces = np.vstack([bf] + [stored_twice(sf, r)
                              for sf, r in zip(sfs, first_reversed, strict=True)])
    s = single_sided(v, faces)
    expected = canonical(np.vstack([bf] + sfs))
    assert canonical(s.sign_faces) == expected
    assert s.report.dropped_faces == 0
    assert s.report.reoriented_faces == sum(int(r.sum()) for r in first_reversed)


def pillow(z0):
    """A flat closed surface of four triangles in the plane z = z0: the square's top split along
    one diagonal, its bottom along the other, so every edge has exactly two faces. Its volume is
    exactly 0. Faces listed consistently (top counter-clockwise from +z, bottom clockwise)."""
    v = np.array([[-0.5, -0.5, z0], [0.5, -0.5, z0], [0.5, 0.5, z0], [-0.5, 0.5, z0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    return v, f


def test_hidden_closed_patch_of_zero_volume_is_left_as_stored():
    """A doubled flat pillow (a closed patch of volume exactly 0) hidden in the box: its volume
    gives no reason to turn it, and it keeps the stored winding of its faces (no face
    reoriented). Kills `patch_volume < 0` -> `<= 0`, and `rel = where(cover == ..., 1, -1)` ->
    `!=` (the negated relative orientations cancel against the negated votes everywhere but
    at a volume of exactly 0)."""
    box_v, box_f = outer_box()
    v, (bf, pf) = scene([(box_v, box_f), pillow(0.0)])
    s = single_sided(v, np.vstack([bf, stored_twice(pf, np.zeros(4, bool))]))
    assert canonical(s.sign_faces) == canonical(np.vstack([bf, pf]))
    assert s.report.reoriented_faces == 0 and s.report.dropped_faces == 0
    assert s.report.opposite_sets == 4


def fan(n, radius, centre):
    """An open fan of n triangles around `centre` in a plane z = const, consistently wound
    (counter-clockwise from +z), hub first."""
    ang = np.linspace(0.0, math.pi, n + 1)
    rim = np.c_[radius * np.cos(ang), radius * np.sin(ang), np.zeros(n + 1)]
    v = np.vstack([[0.0, 0.0, 0.0], rim]) + centre
    f = np.array([[0, k + 1, k + 2] for k in range(n)])
    return v, f


def test_hidden_open_patch_of_fixed_faces_follows_their_majority_or_keeps_them():
    """Open single-sided patches no ray reaches (inside the box), stored with inconsistent
    windings: a fan of 5 with 2 faces flipped turns to the majority's winding whichever face
    comes first (the flipped pair holds the hub's smallest-index face in one fan, not in the
    other); a pair of faces with one flipped (a tie) keeps each face as stored. Kills
    `rel = where(..., 2, -1)` and `(..., 1, -2)` (a majority counted with weights 2 : 1) and
    `orientation[still & ~free] = 1` -> `[still & free]` (the tied faces dropped)."""
    box_v, box_f = outer_box()
    fan_a = fan(5, 0.6, [-0.5, -0.5, -1.0])
    fan_b = fan(5, 0.6, [0.5, 0.5, 0.5])
    pair = fan(2, 0.5, [0.0, -0.8, 1.2])
    v, (bf, fa, fb, fp) = scene([(box_v, box_f), fan_a, fan_b, pair])
    flips = [(fa, [0, 1]), (fb, [2, 4]), (fp, [1])]
    stored = []
    for f, which in flips:
        g = f.copy()
        g[which] = g[which][:, ::-1]
        stored.append(g)
    s = single_sided(v, np.vstack([bf] + stored))
    expected = np.vstack([bf, fa, fb, stored[2]])
    assert canonical(s.sign_faces) == canonical(expected)
    assert s.report.reoriented_faces == 4 and s.report.dropped_faces == 0


def test_lone_hidden_free_triangle_is_dropped():
    """A single doubled triangle hidden in the box is an open patch (all three edges are
    boundary edges: one open face) of free faces: left out of the sign mesh. Kills
    `patch_open = bincount(...) > 1` (a patch with one open face called closed and turned
    by its volume instead)."""
    box_v, box_f = outer_box()
    tri = (np.array([[0.1, 0.2, 0.3], [0.9, 0.1, 0.2], [0.3, 0.8, -0.4]]), np.array([[0, 1, 2]]))
    v, (bf, tf) = scene([(box_v, box_f), tri])
    s = single_sided(v, np.vstack([bf, tf, tf[:, ::-1]]))
    assert canonical(s.sign_faces) == canonical(bf)
    assert s.report.dropped_faces == 1 and s.report.opposite_sets == 1


# ------------------------------------------------------------- scripted visibility
def test_votes_and_sheet_count_follow_the_pixel_counts(monkeypatch):
    """Six separate doubled triangles (six free, open patches) with scripted (front, back)
    pixel counts per face: a patch turns its majority-seen side out, an even vote leaves a
    free patch out, and `sheet_faces` counts the faces seen from both sides: (1, 1), (2, 1)
    and (1, 3), i.e. 3. Kills the sheet count's `|` (5), `front >= 0` (4), `front > 1` (1),
    `back >= 0` (4), `back > 1` (1), and in `single_sided` the report without `**info`
    (sheet_faces and patches 0) and without `welded_vertices`."""
    counts = [(1, 1), (0, 2), (3, 0), (2, 1), (1, 3), (0, 0)]
    g = np.random.default_rng(1)
    v = np.vstack([g.uniform(-1, 1, (3, 3)) + 3.0 * k for k in range(6)])
    f = np.arange(18).reshape(6, 3)
    by_face = {tuple(sorted(t)): c for t, c in zip(f.tolist(), counts, strict=True)}

    def scripted(vv, faces, views, resolution):
        c = np.array([by_face[tuple(sorted(t))] for t in faces.tolist()], np.int64)
        return c[:, 0], c[:, 1]

    monkeypatch.setattr(twins, "_visibility", scripted)
    s = single_sided(v, np.vstack([f, f[:, ::-1]]))
    assert s.report.sheet_faces == 3
    assert s.report.patches == 6 and s.report.welded_vertices == 18
    # (3, 0) and (2, 1) keep the stored winding, (0, 2) and (1, 3) are turned, (1, 1) and
    # (0, 0) are left out
    assert canonical(s.sign_faces) == canonical(np.vstack([f[[2, 3]], f[[1, 4], ::-1]]))
    assert (s.report.reoriented_faces, s.report.dropped_faces) == (2, 2)


# ------------------------------------------------------------- _visibility, brute force
def pixel_counts_by_brute_force(v, f, views, res):
    """(front, back) first-hit pixel counts per face by definition: the mesh normalised on its
    own (bounding-box centre, radius 1.03 x the largest vertex distance), for every view an
    orthographic ray per pixel centre x, y in -1 + (k + 1/2) 2 / res from 1.1 view + x e1 +
    y e2 along -view, the nearest triangle hit (float64 Moller-Trumbore), front when the
    winding's normal faces the ray, grazing (|cos| < 1e-3) ignored. Also the smallest
    barycentric clearance of any ray from an edge and the smallest depth gap between the
    first two hits, for the caller to check that float32 rays cannot differ."""
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    vn = (v - centre) / (1.03 * np.sqrt(((v - centre) ** 2).sum(axis=1)).max())
    a, b, c = vn[f[:, 0]], vn[f[:, 1]], vn[f[:, 2]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    pix = -1.0 + (np.arange(res) + 0.5) * 2.0 / res
    front = np.zeros(len(f), np.int64)
    back = np.zeros(len(f), np.int64)
    clearance = gap = np.inf
    for view in spiral(views):
        d = -view
        e1, e2 = image_axes(d)
        o = np.array([1.1 * view + x * e1 + y * e2 for y in pix for x in pix])
        bary, t = ray_triangle(o, d, a, b, c)
        clearance = min(clearance, np.abs(bary).min())
        depth = np.where(bary >= 0, t, np.inf)
        srt = np.sort(depth, axis=1)
        hit = np.isfinite(srt[:, 0])
        two = hit & np.isfinite(srt[:, 1])
        if two.any():
            gap = min(gap, (srt[two, 1] - srt[two, 0]).min())
        first = np.argmin(depth, axis=1)[hit]
        cos = normal[first] @ d
        assert np.abs(cos).min() > 2e-3
        np.add.at(front, first[cos < 0], 1)
        np.add.at(back, first[cos > 0], 1)
    return front, back, clearance, gap


def test_visibility_counts_every_pixel_of_every_view():
    """`_visibility` against the brute-force caster on 6 views of 10 x 10 rays: a half-disc
    (a fan facing the camera of view 0) and a soup of five triangles in front of and behind
    it, face 0 included. Kills the pixel centres (`/ 2.0`, `+ 1.5`, `* 3.0`, `- 2.0`: a grid
    shifted or scaled), `hits > 0` / `>= 1` (face 0 never counted) and `with_uv=True` /
    dropped (the barycentrics read as triangle ids, face 0 counted for other faces' rays)."""
    view0 = spiral(6)[0]
    e1, e2 = image_axes(-view0)
    g = np.random.default_rng(37)  # a seed whose rays all pass > 1e-3 from every edge
    ang = np.linspace(g.uniform(0.02, 0.1), math.pi - g.uniform(0.02, 0.1), 7)
    rim = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
    hub = g.uniform(-0.05, 0.05) * e1 - g.uniform(0.3, 0.45) * e2
    disc_v = np.vstack([hub, rim])
    disc_f = np.array([[0, k + 2, k + 1] for k in range(6)])  # faces the camera of view 0
    centres = g.uniform(-0.4, 0.4, (5, 3))
    soup_v = (centres[:, None, :] + g.normal(0.0, 0.25, (5, 3, 3))).reshape(-1, 3)
    v = np.vstack([soup_v, disc_v])
    f = np.vstack([np.arange(15).reshape(5, 3), disc_f + 15])
    front, back, clearance, gap = pixel_counts_by_brute_force(v, f, 6, 10)
    assert clearance > 1e-3 and gap > 1e-3
    assert front[0] + back[0] > 0 and (front > 0).sum() > 6 and (back > 0).sum() > 3
    got_front, got_back = twins._visibility(v, f, 6, 10)
    np.testing.assert_array_equal(got_front, front)
    np.testing.assert_array_equal(got_back, back)


# ------------------------------------------------------------- small helpers
def test_even_permutation_is_the_parity_of_the_vertex_order():
    """All six orders of distinct triples, against the parity counted by inversions: the
    three rotations of the sorted order are even. Kills `(pos + 1) % 3` -> `pos - 1`,
    `pos + 2`, `!=`, `s[:, 2]` (each the complement: `single_sided` only asks whether both
    parities occur in a set, which the complement answers alike)."""
    g = np.random.default_rng(0)
    rows, expected = [], []
    for _ in range(20):
        t = g.choice(1000, 3, replace=False)
        for perm in ([0, 1, 2], [1, 2, 0], [2, 0, 1], [0, 2, 1], [2, 1, 0], [1, 0, 2]):
            r = t[perm]
            rows.append(r)
            inversions = sum(r[i] > r[j] for i in range(3) for j in range(i + 1, 3))
            expected.append(inversions % 2 == 0)
    f = np.asarray(rows)
    np.testing.assert_array_equal(_even_permutation(f, np.sort(f, axis=1)), expected)


def test_manifold_pairs_keys_are_exact_for_large_vertex_ids():
    """Edge keys of vertex ids up to 2^31 (the key min n + max stays an exact int64): two
    faces sharing the edge (0, n - 1) are a pair, their edges (1, n - 1) and (2, n - 1) are
    boundary edges. Kills `min * n_v` -> `min / n_v` (float keys: n - 1 + a / n rounds to
    n - 1 for every small a, and the three edges at vertex n - 1 become one) and
    `open_face = np.zeros(n_f, bool)` -> `(n_f, None)` / `(n_f, )` (float flags)."""
    n = 2**31
    f = np.array([[0, 1, n - 1], [0, n - 1, 2]])
    f1, f2, same, open_face = _manifold_pairs(f, n)
    pairs = zip(f1.tolist(), f2.tolist(), strict=True)
    assert sorted(tuple(sorted(p)) for p in pairs) == [(0, 1)]
    assert same.tolist() == [False] and open_face.tolist() == [True, True]
    assert open_face.dtype == bool  # the docstring's (F,) bool: kills `np.zeros(n_f, None)`


def test_weld_returns_float64_for_float32_input():
    """The welded positions are float64 (the docstring) whatever the input type: kills
    `np.asarray(vertices, np.float64)` -> `(vertices, None)` / `(vertices, )`."""
    v = np.array([[0.0, 1.0, 2.0], [0.5, 0.25, 3.0], [0.0, 1.0, 2.0]], np.float32)
    w, inv = twins.weld_positions(v)
    assert w.dtype == np.float64 and inv.dtype == np.int64
    np.testing.assert_array_equal(w, v[:2].astype(np.float64))
    assert inv.tolist() == [0, 1, 0]


def test_visibility_reaches_the_outermost_pixels():
    """Pixel centres run from -1 + 1/res to 1 - 1/res: a face-on rhombus whose corners lie on
    the normalised sphere (radius 1/1.03), seen in 1 view of 9 x 9 rays, is met from the front
    by every centre 2/9 (i, j) with |i| + |j| <= 4, the outermost columns and rows included:
    41 (the double-sided test's rhombus). Kills `+ 0.5` -> `- 0.5` (the grid shifted by a
    pixel: the window's one-pixel margin hides it except at the image's border)."""
    view = spiral(1)[0]
    e1, e2 = image_axes(-view)
    hub = 0.05 * e1 + 0.03 * e2  # a fan whose inner edges pass no pixel centre
    v = np.array([hub, e1, e2, -e1, -e2])
    f = np.array([[0, 2, 1], [0, 3, 2], [0, 4, 3], [0, 1, 4]])  # clockwise: faces the camera
    front, back = twins._visibility(v, f, 1, 9)
    assert (int(front.sum()), int(back.sum())) == (41, 0)


def test_visibility_casts_with_robust_traversal(monkeypatch):
    """The visibility rays use Embree's robust traversal (the docstring; fast rays can slip
    through a shared edge to a face behind it, which depends on the machine's Embree
    kernels, so the scene is checked): every Embree scene built by `_visibility` is robust.
    Kills `robust=True` -> `robust=None` / `False`."""
    pytest.importorskip("embreex", reason="the Embree backend")
    import embreex.mesh_construction  # noqa: F401  (binds EmbreeScene as a type first)
    import embreex.rtcore_scene as rtcore_scene

    built = []
    real_scene = rtcore_scene.EmbreeScene

    def scene(*args, **kwargs):
        built.append(bool(kwargs.get("robust", True)))  # embreex's default is robust
        return real_scene(*args, **kwargs)

    monkeypatch.setattr(rtcore_scene, "EmbreeScene", scene)
    v, f = fx.box()
    front, back = twins._visibility(v, f, 4, 16)
    assert built == [True]
    assert front.sum() > 0 and back.sum() == 0  # a closed, outward box: front faces only
