"""Mutation-killing tests of sdfprep/geometry/mesh.py (issue 17).

Expected values are worked out by hand (areas, cross products, volumes, edge counts) or by a
brute force written here, never by the code under test. Each test names the mutants it kills.
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct

import numpy as np
import pytest

from sdfprep.errors import MeshError
from sdfprep.geometry.mesh import (
    MeshTopology,
    as_mesh_arrays,
    face_cross,
    mesh_hash,
    mesh_topology,
    signed_volume,
    triangle_areas,
    weld_exact,
)

from .geometry_fixtures import concatenate as join
from .geometry_fixtures import sphere

# unit cube [0, 1]^3, outward (counter-clockwise seen from outside), 8 vertices, 12 faces
CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
CUBE_F = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7],
                   [0, 1, 5], [0, 5, 4], [2, 3, 7], [2, 7, 6],
                   [1, 2, 6], [1, 6, 5], [0, 4, 7], [0, 7, 3]])
TRI_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TRI_F = np.array([[0, 1, 2]])


def box(lo, hi):
    """Axis-aligned outward box with corners lo, hi (same face layout as the cube)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + CUBE_V * (hi - lo), CUBE_F.copy()


# ---------------------------------------------------------------- as_mesh_arrays


def test_as_mesh_arrays_returns_contiguous_float64_and_int64():
    """kills dtype=None / dropped conversions of vertices and faces."""
    v32 = np.asfortranarray(CUBE_V.astype(np.float32))
    for fdt in (np.uint32, np.int16, np.int32):
        v, f = as_mesh_arrays(v32, CUBE_F.astype(fdt))
        assert v.dtype == np.float64 and f.dtype == np.int64
        assert v.flags.c_contiguous and f.flags.c_contiguous
        np.testing.assert_array_equal(v, CUBE_V)
        np.testing.assert_array_equal(f, CUBE_F)


def test_as_mesh_arrays_accepts_a_single_triangle_and_extreme_indices():
    """kills `len(f) == 1` as empty, `lo < 1`, `lo <= 0`, `hi > len - 1`-style off-by-ones."""
    v, f = as_mesh_arrays(TRI_V, TRI_F)
    assert f.tolist() == [[0, 1, 2]]
    # three vertices: indices 0 and 2 = len(v) - 1 are both in range
    as_mesh_arrays(TRI_V, [[2, 1, 0]])


@pytest.mark.parametrize("verts", [
    np.zeros(9),                 # 1-D (ndim check, and `and` reads shape[1] of a 1-D array)
    np.zeros((3, 2)),            # wrong width
    np.zeros((3, 4)),
    np.zeros((3, 3, 1)),         # ndim 3 with shape[1] == 3: only the ndim check sees it
])
def test_as_mesh_arrays_rejects_vertex_shapes(verts):
    """kills `ndim == 2`, `or` -> `and`, `shape[1] != 4`, `shape[2]`."""
    with pytest.raises(MeshError, match="shape"):
        as_mesh_arrays(verts, TRI_F)


@pytest.mark.parametrize("faces", [np.array([0, 1, 2]), np.array([[0, 1, 2, 0]]),
                                   np.array([[0, 1]]), np.zeros((1, 3, 1), int)])
def test_as_mesh_arrays_rejects_face_shapes(faces):
    """kills the same mutants of the faces' shape check."""
    with pytest.raises(MeshError, match="shape"):
        as_mesh_arrays(TRI_V, faces)


def test_as_mesh_arrays_rejects_empty_meshes():
    """kills `or` -> `and` and `== 1` in the emptiness check (the message says 'empty')."""
    with pytest.raises(MeshError, match="empty"):
        as_mesh_arrays(np.zeros((0, 3)), TRI_F)
    with pytest.raises(MeshError, match="empty"):
        as_mesh_arrays(TRI_V, np.zeros((0, 3), np.int64))


def test_as_mesh_arrays_rejects_float_faces():
    """kills the dropped `not` of the integer check."""
    with pytest.raises(MeshError, match="integers"):
        as_mesh_arrays(TRI_V, np.array([[0.0, 1.0, 2.0]]))


def test_as_mesh_arrays_counts_nonfinite_vertices():
    """kills a dropped `~`, `all(axis=1)` changes (2 bad vertices, 3 bad coordinates)."""
    v = np.vstack([TRI_V, [[np.nan, 0, 0], [0, np.inf, -np.inf]]])
    with pytest.raises(MeshError, match="2 vertices are NaN"):
        as_mesh_arrays(v, TRI_F)
    with pytest.raises(MeshError, match="NaN"):
        as_mesh_arrays(np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), TRI_F)


@pytest.mark.parametrize("faces, text", [([[0, 1, -1]], r"\[-1, 1\] but there are 3"),
                                         ([[0, 1, 3]], r"\[0, 3\] but there are 3")])
def test_as_mesh_arrays_rejects_out_of_range_indices(faces, text):
    """kills `lo < 0` -> `lo < -1`/`<= ..`, `hi >= len` -> `hi > len`, swapped lo/hi."""
    with pytest.raises(MeshError, match=text):
        as_mesh_arrays(TRI_V, faces)


def test_as_mesh_arrays_rejects_degenerate_meshes():
    """kills `or` -> `and` (collinear, diag > 0), `>` -> `>=`, a dropped `not`."""
    collinear = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    with pytest.raises(MeshError, match="degenerate"):
        as_mesh_arrays(collinear, TRI_F)
    with pytest.raises(MeshError, match="degenerate"):
        as_mesh_arrays(np.ones((3, 3)), TRI_F)        # a point: diag == 0


def test_as_mesh_arrays_degenerate_threshold_is_relative_to_diag_squared():
    """kills `* diag` -> `/ diag` and `DEGENERATE_AREA_REL * diag` -> `/ diag` changes.

    diag ~ 1000, threshold 1e-14 * 1e6 = 1e-8: a triangle of area 1e-10 is degenerate, one of
    area 1e-6 is not.
    """
    tiny = np.array([[0, 0, 0], [1000, 0, 0], [0, 2e-13, 0]], float)   # area 1e-10
    with pytest.raises(MeshError, match="degenerate"):
        as_mesh_arrays(tiny, TRI_F)
    ok = np.array([[0, 0, 0], [1000, 0, 0], [0, 2e-9, 0]], float)      # area 1e-6
    as_mesh_arrays(ok, TRI_F)
    # one good triangle among degenerate ones is enough (`.any()`)
    v = np.vstack([TRI_V, [[2, 0, 0], [3, 0, 0], [4, 0, 0]]])
    as_mesh_arrays(v, [[3, 4, 5], [0, 1, 2], [3, 5, 4]])


def test_as_mesh_arrays_accepts_a_mesh_whose_diagonal_is_one():
    """kills `diag == 0.0` -> `diag == 1.0`."""
    v = np.array([[0, 0, 0], [0.6, 0, 0], [0, 0.8, 0]])
    assert float(np.linalg.norm(v.max(0) - v.min(0))) == 1.0
    as_mesh_arrays(v, TRI_F)


# ---------------------------------------------------------------- areas, cross, volume


def test_face_cross_and_area_of_a_skew_triangle():
    """(b - a) x (c - a) with a = (1,2,3), b - a = (1,0,1), c - a = (0,2,0): (-2, 0, 2).

    kills index changes (faces[:, 1] for a, ...), `-` -> `+`, and 0.5 -> 1.5 in the area.
    """
    v = np.array([[9, 9, 9], [1, 2, 3], [2, 2, 4], [1, 4, 3]], float)
    f = np.array([[1, 2, 3], [1, 3, 2]])
    np.testing.assert_array_equal(face_cross(v, f), [[-2, 0, 2], [2, 0, -2]])
    np.testing.assert_allclose(triangle_areas(v, f), [np.sqrt(2)] * 2, rtol=1e-15)
    np.testing.assert_array_equal(triangle_areas(TRI_V, TRI_F), [0.5])


def test_signed_volume_of_cube_both_orientations():
    """kills `/ 6.0` changes, index changes of a, b, d, a dropped einsum term."""
    assert signed_volume(CUBE_V, CUBE_F) == pytest.approx(1.0, abs=1e-15)
    assert signed_volume(CUBE_V, CUBE_F[:, ::-1]) == pytest.approx(-1.0, abs=1e-15)
    v, f = box((2, 3, 5), (4, 4, 8))        # 2 x 1 x 3, away from the origin
    assert signed_volume(v, f) == pytest.approx(6.0, rel=1e-14)


def test_signed_volume_of_an_open_triangle_is_the_cone_over_the_bbox_centre():
    """Triangle (1,0,0),(0,1,0),(0,0,1), apex at the bbox centre (0.5,0.5,0.5): -1/12.

    kills the centre's mutants (0.5 -> 1.5, `+` -> `-`, `vertices - c` -> `+ c`), which a
    closed mesh does not see (its volume does not depend on the apex).
    """
    v = np.eye(3)
    assert signed_volume(v, TRI_F) == pytest.approx(-1.0 / 12.0, rel=1e-14)
    # apex at (1, 1, 0.5) for a shifted copy: same -1/12 (the centre moves with it)
    assert signed_volume(v + [0.5, 0.5, 0], TRI_F) == pytest.approx(-1.0 / 12.0, rel=1e-14)


# ---------------------------------------------------------------- MeshTopology


def _topo(**kw):
    base = dict(n_vertices=8, n_faces=12, boundary_edges=0, nonmanifold_edges=0,
                misoriented_edges=0, components=1, volume=1.0)
    base.update(kw)
    return MeshTopology(**base)


def test_mesh_topology_properties():
    """kills `== 0` -> `== 1`/`!= 0` and `and` -> `or` in is_closed, `> 0` -> `>= 0`/`> 1`
    and `and` -> `or` in is_outward, the default coplanar_part_faces and frozen=True."""
    assert _topo().is_closed and _topo().is_outward
    assert _topo().coplanar_part_faces == 0
    for field in ("boundary_edges", "nonmanifold_edges", "misoriented_edges"):
        t = _topo(**{field: 1})
        assert not t.is_closed and not t.is_outward
        assert not _topo(**{field: 2}).is_closed
    assert _topo(volume=0.5).is_outward          # 0 < 0.5 < 1
    assert not _topo(volume=0.0).is_outward
    assert not _topo(volume=-1.0).is_outward
    assert _topo(volume=-1.0).is_closed
    with pytest.raises(dataclasses.FrozenInstanceError):
        _topo().volume = 2.0


# ---------------------------------------------------------------- weld_exact


def test_weld_exact_merges_identical_positions_and_drops_collapsed_faces():
    """kills axis / return_inverse changes, `!=` -> `==`, `&` -> `|`, index changes."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 0], [0, 0, 1]], float)
    # vertex 3 == 1, vertex 4 == 0; faces: ok, collapses (0,1|...), ...
    f = np.array([[0, 1, 2],      # kept
                  [4, 0, 5],      # f0 == f1 after weld
                  [5, 3, 1],      # f1 == f2
                  [1, 2, 3],      # f0 == f2
                  [3, 2, 5]])     # kept: (1, 2, 5)
    uv, uf = weld_exact(v, f)
    # np.unique sorts rows: (0,0,0), (0,0,1), (0,1,0), (1,0,0)
    np.testing.assert_array_equal(uv, [[0, 0, 0], [0, 0, 1], [0, 1, 0], [1, 0, 0]])
    assert uf.dtype == np.int64
    assert uf.tolist() == [[0, 3, 2], [3, 2, 1]]


def test_weld_exact_treats_signed_zeros_as_one_position():
    """np.unique compares values: -0.0 and 0.0 merge (the same point, not bit-identical)."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [-0.0, 0, 0]])
    uv, uf = weld_exact(v, np.array([[0, 1, 2], [3, 2, 1]]))
    assert len(uv) == 3
    assert uf[0, 0] == uf[1, 0]


# ---------------------------------------------------------------- mesh_topology


def test_topology_of_the_closed_cube():
    """kills half-edge index changes, `counts == 1` changes, `two` changes, `&` -> `|`,
    `coplanar ... else 1`, n_vertices / n_faces / volume fields."""
    t = mesh_topology(CUBE_V, CUBE_F)
    assert (t.n_vertices, t.n_faces, t.boundary_edges, t.nonmanifold_edges,
            t.misoriented_edges, t.components, t.coplanar_part_faces) == (8, 12, 0, 0, 0, 1, 0)
    assert t.volume == pytest.approx(1.0, abs=1e-15)
    assert t.is_outward
    r = mesh_topology(CUBE_V, CUBE_F[:, ::-1])
    assert r.is_closed and not r.is_outward and r.volume == pytest.approx(-1.0, abs=1e-15)


def test_topology_of_one_triangle():
    """3 boundary edges (kills `True` -> `False` of the first group start, `== 1` -> `== 2`),
    one component (kills `len(faces) == 1` in _components)."""
    t = mesh_topology(TRI_V, TRI_F)
    assert (t.n_vertices, t.n_faces, t.boundary_edges, t.nonmanifold_edges,
            t.misoriented_edges, t.components) == (3, 1, 3, 0, 0, 1)


def test_topology_counts_misoriented_edges():
    """one cube face flipped: its 3 edges are traversed twice in the same direction
    (kills `fwd_count != 1` -> `== 1` / `!= 2`, `two` mutants)."""
    f = CUBE_F.copy()
    f[0] = f[0, ::-1]
    t = mesh_topology(CUBE_V, f)
    assert (t.boundary_edges, t.nonmanifold_edges, t.misoriented_edges) == (0, 0, 3)
    assert not t.is_closed


def test_topology_counts_nonmanifold_and_boundary_edges():
    """3 and 4 triangles on edge (0, 1): kills `counts > 2` -> `>= 2` / `> 3`."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    t3 = mesh_topology(v, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))
    assert (t3.boundary_edges, t3.nonmanifold_edges, t3.misoriented_edges) == (6, 1, 0)
    t4 = mesh_topology(v, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5]]))
    assert (t4.boundary_edges, t4.nonmanifold_edges, t4.misoriented_edges) == (8, 1, 0)
    assert t4.components == 1


def test_topology_welds_seams_unless_told_welded():
    """a cube whose top face has its own copies of 4 vertices (a texture seam): closed after
    the weld, 8 boundary edges with welded=True (kills `if not welded`, a dropped weld)."""
    v = np.vstack([CUBE_V, CUBE_V[4:8]])
    f = CUBE_F.copy()
    f[2:4] += 4                                      # faces 2, 3 use vertices 8..11
    t = mesh_topology(v, f)
    assert t.is_closed and t.n_vertices == 8
    w = mesh_topology(v, f, welded=True)
    assert (w.n_vertices, w.boundary_edges, w.components) == (12, 8, 2)


def test_topology_widens_small_face_dtypes():
    """uint8 faces of a 42-vertex sphere, welded=True: lo * n + hi would wrap in uint8
    (kills `np.asarray(faces, None)`)."""
    v, f = sphere(subdivisions=1)
    assert len(v) == 42
    t = mesh_topology(v, f.astype(np.uint8), welded=True)
    assert t.is_closed and t.n_faces == 80


@pytest.mark.parametrize("welded", [False, True])
def test_topology_computes_in_float64(welded):
    """float32 vertices give the volume of their float64 values to the bit
    (kills `np.asarray(vertices, None)`)."""
    v, f = sphere(subdivisions=2)
    v32 = (v * 0.123).astype(np.float32)
    t = mesh_topology(v32, f, welded=welded)
    assert t.volume == signed_volume(v32.astype(np.float64), np.asarray(f, np.int64))


# ---------------------------------------------------------------- components / coplanar


def _brute_coplanar(v, f, comp, tol=1e-9):
    """faces sharing a plane (normal up to sign, offset) with a face of another component."""
    planes = []
    for tri in f:
        a, b, c = v[tri]
        n = np.cross(b - a, c - a)
        n = n / np.linalg.norm(n)
        planes.append((n, float(n @ a)))
    count = 0
    for i, (ni, di) in enumerate(planes):
        for j, (nj, dj) in enumerate(planes):
            if comp[i] == comp[j]:
                continue
            s = 1.0 if ni @ nj > 0 else -1.0
            if np.abs(ni - s * nj).max() < tol and abs(di - s * dj) < tol:
                count += 1
                break
    return count


def test_two_boxes_side_by_side_share_four_planes():
    """boxes at x in [0,1] and [2,3], same y, z: top, bottom, front, back coplanar (16 faces);
    kills `components > 1` -> `> 2`, grouping and flag mutants."""
    v, f = join(box((0, 0, 0), (1, 1, 1)), box((2, 0, 0), (3, 1, 1)))
    comp = np.repeat([0, 1], 12)
    assert _brute_coplanar(v, f, comp) == 16
    t = mesh_topology(v, f)
    assert t.components == 2 and t.coplanar_part_faces == 16
    assert t.is_closed and t.volume == pytest.approx(2.0, rel=1e-14)


def test_stacked_boxes_touch_with_opposite_normals():
    """B's bottom (normal -z) lies in A's top plane (normal +z): 4 faces (kills the canonical
    sign's mutants)."""
    v, f = join(box((0, 0, 0), (1, 1, 1)), box((0.25, 0.25, 1), (0.75, 0.75, 2)))
    assert _brute_coplanar(v, f, np.repeat([0, 1], 12)) == 4
    assert mesh_topology(v, f).coplanar_part_faces == 4


def test_separate_boxes_without_shared_planes():
    """kills threshold mutants of the canonical sign (`1e-12` -> ~1 zeroes axis normals) and
    a mixed-group test that flags every group."""
    v, f = join(box((0, 0, 0), (1, 1, 1)), box((2.5, 1.5, 1.25), (3, 2, 2)))
    assert _brute_coplanar(v, f, np.repeat([0, 1], 12)) == 0
    t = mesh_topology(v, f)
    assert t.components == 2 and t.coplanar_part_faces == 0


def test_three_components_and_skew_planes():
    """a rotated copy adds skew normals (first coordinate non-zero); 3 components."""
    a, fa = box((0, 0, 0), (1, 1, 1))
    rot = np.array([[0.6, -0.8, 0], [0.8, 0.6, 0], [0, 0, 1]])
    b = a @ rot.T + [5, 0, 0]
    c = a @ rot.T + [5, 0, 3]                         # same skew side planes as b
    v, f = join((a, fa), (b, fa), (c, fa))
    comp = np.repeat([0, 1, 2], 12)
    expected = _brute_coplanar(v, f, comp)
    assert expected > 0
    t = mesh_topology(v, f)
    assert t.components == 3 and t.coplanar_part_faces == expected


def test_coplanar_offsets_are_relative_to_the_mesh_size():
    """size ~ 1000: planes z = 1 and z = 1.0002 differ by 2e-7 of the size (0.2 bin: the same
    plane); z = 1 and z = 1.01 do not. kills `/ size` -> `* size` and `or` -> `and`."""
    a = box((0, 0, 0), (1, 1, 1))
    b = box((990, 500, 0), (991, 501, 1.0002))
    v, f = join(a, b)
    t = mesh_topology(v, f)
    assert t.components == 2 and t.coplanar_part_faces == 8    # the tops and the bottoms
    b2 = box((990, 500, 0.5), (991, 501, 1.01))
    v2, f2 = join(a, b2)
    assert mesh_topology(v2, f2).coplanar_part_faces == 0


# ---------------------------------------------------------------- mesh_hash


def _expected_hash(v, f):
    v = np.asarray(v, float)
    f = np.asarray(f)
    b = struct.pack("<2q", *v.shape) + struct.pack(f"<{v.size}d", *v.ravel().tolist())
    b += struct.pack("<2q", *f.shape) + struct.pack(f"<{f.size}q", *f.ravel().tolist())
    return hashlib.sha256(b).hexdigest()


def test_mesh_hash_is_sha256_of_shapes_and_float64_int64_values():
    """kills dtype=None of either conversion, reordered or dropped updates, `.tobytes` of the
    wrong array."""
    h = mesh_hash(CUBE_V, CUBE_F)
    assert h == _expected_hash(CUBE_V, CUBE_F) and len(h) == 64
    v32 = (CUBE_V * 0.3).astype(np.float32)
    assert mesh_hash(v32, CUBE_F.astype(np.int32)) == _expected_hash(v32.astype(float), CUBE_F)
    assert mesh_hash(np.asfortranarray(CUBE_V), CUBE_F) == h
    assert mesh_hash(CUBE_V.tolist(), CUBE_F.tolist()) == h


def test_mesh_hash_changes_with_any_value_order_or_shape():
    h = mesh_hash(CUBE_V, CUBE_F)
    v = CUBE_V.copy()
    v[3, 1] = np.nextafter(1.0, 2.0)
    assert mesh_hash(v, CUBE_F) != h
    assert mesh_hash(CUBE_V, CUBE_F[:, [1, 2, 0]]) != h
    assert mesh_hash(CUBE_V[::-1], CUBE_F) != h
    # same bytes, other shapes
    assert mesh_hash(CUBE_V.reshape(-1), CUBE_F) != h     # (24,) vs (8, 3), same bytes
    assert mesh_hash(CUBE_V, CUBE_F.reshape(6, 6)) != h


# ---------------------------------------------------------------- second round (survivors)


def test_as_mesh_arrays_default_name_in_messages():
    """the default name is "mesh" (kills "XXmeshXX" / "MESH")."""
    with pytest.raises(MeshError, match="^mesh: "):
        as_mesh_arrays(np.zeros(9), TRI_F)
    with pytest.raises(MeshError, match="^hand: "):
        as_mesh_arrays(np.zeros(9), TRI_F, name="hand")


def test_as_mesh_arrays_diagonal_is_the_bbox_extent_far_from_the_origin():
    """a 1 x 2e-3 triangle at x = 1e6 (area 1e-3, diag ~ 1, threshold ~ 1e-14) is valid;
    kills `max + min`, `max(axis=None)`, `min(axis=None)` (diag ~ 1e6, threshold ~ 1e-2)."""
    v = np.array([[1e6, 0, 0], [1e6 + 1, 0, 0], [1e6, 2e-3, 0]])
    as_mesh_arrays(v, TRI_F)
    sym = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0.0]])     # max + min == 0
    as_mesh_arrays(sym, TRI_F)


def test_as_mesh_arrays_area_equal_to_the_threshold_is_degenerate():
    """diag == 1.0 and area == 1e-14 == DEGENERATE_AREA_REL * diag**2 exactly: strict `>`
    (kills `>=`)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2e-14, 0]])
    assert float(np.linalg.norm(v.max(0) - v.min(0))) == 1.0
    assert 0.5 * 2e-14 == 1e-14
    with pytest.raises(MeshError, match="degenerate"):
        as_mesh_arrays(v, TRI_F)


def test_components_of_no_faces():
    """kills `return 1, ...` and the label array's shape / dtype mutants (mesh_topology
    never gets here with no faces: see test_topology_of_faces_that_all_collapse)."""
    from sdfprep.geometry.mesh import _components

    n, labels = _components(3, np.zeros((0, 3), np.int64))
    assert n == 0 and labels.shape == (0,) and labels.dtype == np.int64


def test_zero_area_faces_are_not_planes():
    """two zero-area (collinear, distinct-vertex) faces in separate components next to a box:
    no plane, never flagged (kills `ok = norm >= 0`, whose NaN normals group together)."""
    box_v, box_f = box((0, 0, 0), (1, 1, 1))
    s1 = (np.array([[5, 0, 0], [6, 0, 0], [7, 0, 0]], float), TRI_F)
    s2 = (np.array([[5, 3, 3], [6, 4, 4], [7, 5, 5]], float), TRI_F)
    v, f = join((box_v, box_f), s1, s2)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = mesh_topology(v, f)
    assert t.components == 3 and t.coplanar_part_faces == 0


def _three_towers(z_a, z_b, x0=1000.0):
    """boxes A, B (tops z_a, z_b) and a tall C (top 10) in a row at x ~ x0, all on z = 0
    between y = 0 and 1: planes y = 0, y = 1, z = 0 give 18 coplanar faces; the tops of A
    and B 4 more when they count as one plane. size = |(11, 1, 10)| = sqrt(222)."""
    return join(box((x0, 0, 0), (x0 + 1, 1, z_a)), box((x0 + 2, 0, 0), (x0 + 3, 1, z_b)),
                box((x0 + 10, 0, 0), (x0 + 11, 1, 10)))


def _tops(fa, fb, k):
    """heights whose offset / size lands at k + fa and k + fb bins of 1e-6."""
    size = np.sqrt(222.0)
    return (k + fa) * size / 1e6, (k + fb) * size / 1e6


@pytest.mark.parametrize("fa, fb, k, expected", [
    (0.4, 0.6, 100000, 22),   # same bin on the first grid only (kills `flagged =` for `|=`)
    (0.3, 0.9, 150000, 22),   # same first-grid bin, 0.6 apart (kills `d * 1000001.0`)
    (0.2, 1.25, 100000, 18),  # 1.05 bins apart: other planes (kills size mutants)
])
def test_coplanar_bins_of_the_plane_offset(fa, fb, k, expected):
    za, zb = _tops(fa, fb, k)
    v, f = _three_towers(za, zb)
    assert float(np.linalg.norm(v.max(0) - v.min(0))) == pytest.approx(np.sqrt(222.0))
    t = mesh_topology(v, f)
    assert t.components == 3 and t.coplanar_part_faces == expected


def test_topology_of_faces_that_all_collapse():
    """Every face collapses in the weld: a topology with no faces, no components, volume 0
    (before session 6's guard np.add.reduceat raised IndexError on the empty edge list)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0.0]])
    t = mesh_topology(v, np.array([[0, 1, 2]]))
    assert (t.n_vertices, t.n_faces, t.components, t.volume) == (2, 0, 0, 0.0)
    assert (t.boundary_edges, t.nonmanifold_edges, t.misoriented_edges,
            t.coplanar_part_faces) == (0, 0, 0, 0)


def test_topology_of_components_with_zero_area_faces_only():
    """Two components whose faces are all segments (zero area, no repeated vertex): no plane,
    so no coplanar face (before session 6's guard, `group.max()` of an empty array raised)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5], [6, 5, 5], [7, 5, 5.0]])
    t = mesh_topology(v, np.array([[0, 1, 2], [3, 4, 5]]))
    assert (t.n_faces, t.components, t.coplanar_part_faces, t.volume) == (2, 2, 0, 0.0)


def _tilted(s, c, y0):
    """triangle (0,y0,0), (c,y0,-s), (0,y0+1,0): cross product (s, 0, c), offset 0."""
    v = np.array([[0, y0, 0], [c, y0, -s], [0, y0 + 1, 0]], float)
    return v, TRI_F


def test_coplanar_bins_of_the_normal():
    """normal x-components at 150002.3 and 150002.9 bins of 1e-6 (z-components in one bin):
    one first-grid bin, so flagged (kills `n * 1000001.0`, which moves them 0.15 bin apart
    across a boundary on both grids)."""
    k = 150002
    sa, sb = (k + 0.3) / 1e6, (k + 0.9) / 1e6
    ca, cb = np.sqrt(1 - sa * sa), np.sqrt(1 - sb * sb)
    assert np.floor(ca * 1e6) == np.floor(cb * 1e6)
    v, f = join(_tilted(sa, ca, 0.0), _tilted(sb, cb, 5.0))
    t = mesh_topology(v, f)
    assert t.components == 2 and t.coplanar_part_faces == 2


def test_canonical_sign_threshold_is_strict():
    """normals (1e-12, 0, -1) and (1e-12 - ulp, 0, -1): both have no coordinate > 1e-12
    before z, so both are flipped alike and flagged (kills `>= 1e-12`, which keeps the first
    and flips the second)."""
    def tri(t, y0):
        # (p1 - p0) x (p2 - p0) = (0, 1, 0) x (1, 0, t) = (t, 0, -1), of norm 1.0 exactly
        return np.array([[0, y0, 0], [0, y0 + 1, 0], [1, y0, t]], float), TRI_F
    t1, t2 = 1e-12, np.nextafter(1e-12, 0.0)
    np.testing.assert_array_equal(face_cross(*tri(t1, 0.0)), [[t1, 0, -1]])
    v, f = join(tri(t1, 0.0), tri(t2, 5.0))
    t = mesh_topology(v, f)
    assert t.components == 2 and t.coplanar_part_faces == 2
