"""A mesh whose single-sided form has no sign face (issue 17, `contact.contains_point`).

`single_sided` leaves out the free faces (both windings stored) of an open patch whose
decision stays 0: no visibility vote, no fixed face, not closed. The vote of a patch is the
sum over its faces of (front - back) pixel counts, each taken relative to the patch's first
face. On an orientable patch that relative orientation is the geometric one, but on a
Moebius strip (the orientation double cover is connected) every face counts with its
*stored* winding, the winding of its set's first copy. So a strip stored twice, first copies
chosen so that the signed pixel counts sum to 0, is seen by the rays and still has every face
left out: zero sign faces, for a mesh `as_mesh_arrays` accepts. The reference for
containment is the soup's own exact winding number (libigl), 0 everywhere: each copy cancels
the other.
"""

from __future__ import annotations

import igl
import numpy as np
import pytest

from sdfprep.errors import MeshError
from sdfprep.geometry.contact import contact_distances, contains_point
from sdfprep.geometry.signed import MeshSDF
from sdfprep.geometry.twins import _visibility, single_sided
from sdfprep.tolerances import TWIN_VIEW_RESOLUTION, TWIN_VIEWS, WINDING_INSIDE_THRESHOLD

from . import geometry_fixtures as fx


def moebius_strip(n: int, w: float):
    """A Moebius strip of 2n triangles around the unit circle, half-width w."""
    u = 2.0 * np.pi * np.arange(n) / n

    def at(v):
        r = 1.0 + v * np.cos(u / 2)
        return np.stack([r * np.cos(u), r * np.sin(u), v * np.sin(u / 2)], axis=1)

    vertices = np.concatenate([at(w), at(-w)])  # top 0..n-1, bottom n..2n-1
    faces = []
    for i in range(n):
        t1, b1 = (i + 1, n + i + 1) if i < n - 1 else (n, 0)  # the half twist
        faces += [(n + i, i, t1), (n + i, t1, b1)]
    return vertices, np.array(faces, np.int64)


def zero_sum_signs(d):
    """Signs s (+-1) with sum(s * d) == 0, or None (subset sums, exact integers)."""
    paths = [{0: None}]
    for x in d:
        nxt = {}
        for total in paths[-1]:
            for s in (1, -1):
                nxt.setdefault(total + s * int(x), (total, s))
        paths.append(nxt)
    if 0 not in paths[-1]:
        return None
    out, total = [], 0
    for step in reversed(paths[1:]):
        total, s = step[total]
        out.append(s)
    return np.array(out[::-1])


@pytest.fixture(scope="module")
def strip():
    """(vertices, doubled faces, n): the first copies chosen so that the votes cancel (an odd
    sum of pixel counts cannot cancel: the next strip is tried)."""
    # each strip's total is odd with probability ~1/2 on a given machine (the pixel counts
    # depend on the ray caster): 24 candidates, so all fail with probability ~6e-8
    candidates = [(n, w) for w in (0.35, 0.3, 0.25, 0.2) for n in (10, 12, 14, 16, 18, 20)]
    for n, w in candidates:
        v, f = moebius_strip(n, w)
        front, back = _visibility(v, f, TWIN_VIEWS, TWIN_VIEW_RESOLUTION)
        assert (front + back > 0).all()  # every face is seen: this is not a hidden wall
        s = zero_sum_signs(front - back)
        if s is not None:
            first = np.where(s[:, None] > 0, f, f[:, ::-1])
            return v, np.concatenate([first, first[:, ::-1]]), n
    pytest.fail("no strip whose visibility votes cancel")


def test_a_doubled_moebius_strip_can_leave_no_sign_face(strip):
    v, f, n = strip
    single = single_sided(v, f)
    assert single.sign_faces.shape == (0, 3)
    r = single.report
    assert (r.opposite_sets, r.dropped_faces, r.patches) == (2 * n, 2 * n, 1)
    assert len(single.distance_faces) == 2 * n  # distances keep one copy of each set


def test_contains_point_without_sign_faces_is_false_inside_the_box(strip):
    v, f, _ = strip
    lo, hi = v.min(axis=0), v.max(axis=0)
    # inside the bounding box: the centre of the ring, points near and on the strip
    points = np.array([[0.0, 0.0, 0.0], 0.5 * (lo + hi), [1.0, 0.0, 0.0], [0.0, 1.0, 0.1],
                       [-1.0, 0.05, 0.0], [0.7, -0.7, -0.1]])
    assert ((points >= lo) & (points <= hi)).all()
    ref = igl.winding_number(v, f, points)  # the soup as stored: 0, the copies cancel
    assert np.abs(ref).max() < 1e-9 < WINDING_INSIDE_THRESHOLD
    single = single_sided(v, f)
    for p in points:
        assert contains_point(v, f, p) is False
        assert contains_point(v, f, p, single) is False


def test_contact_with_a_strip_that_encloses_nothing(strip):
    """A small box at the ring's centre, inside the strip's box but not touching it."""
    v, f, _ = strip
    hv, hf = fx.box((0.1, 0.1, 0.1))
    d = contact_distances(hv, hf, v, f)
    assert not d.surfaces_intersect and not d.hand_in_object and not d.object_in_hand
    assert d.mesh_distance > 0.5
    d2 = contact_distances(hv, hf, v, f, object_single=single_sided(v, f))
    assert d2 == d


def test_mesh_sdf_refuses_a_reduction_without_sign_faces(strip):
    v, f, _ = strip
    with pytest.raises(MeshError, match="no face"):
        MeshSDF(v, f, name="strip")
