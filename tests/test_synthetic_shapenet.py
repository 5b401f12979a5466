"""The synthetic ShapeNet models are messy like the real ShapeNetCore.v2 files.

Checked with independent numpy code on the OBJ as the reader parses it (``parse_obj``): twins
are found by sorting each face's position triple after an exact (bit-identical) merge of the
positions, their windings by the cyclic order of the merged indices. Nothing of
``sdfprep.geometry`` is used.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sdfprep.datasets.shapenet import parse_obj
from sdfprep.synthetic.obman import (
    MODEL_NAMES,
    doubled,
    messy_open_model,
    model_names_closed,
    reference_mesh,
    shapenet_obj_text,
    write_shapenet_models,
)

DOUBLED = {"outward_first", "outward_last", "mixed"}


# ============================================================================ helpers
def merge(v, f):
    """Exact position merge: (unique positions, faces on them)."""
    uniq, inv = np.unique(v, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1)[f]


def keys_and_signs(f, n):
    """Per face: an int64 key of its sorted index triple and its winding (+1 / -1)."""
    rot = np.argmin(f, axis=1)
    idx = (rot[:, None] + np.arange(3)) % 3
    c = np.take_along_axis(f, idx, axis=1)  # rotated so the smallest index comes first
    sign = np.where(c[:, 1] < c[:, 2], 1, -1)
    s = np.sort(f, axis=1).astype(np.int64)
    return (s[:, 0] * n + s[:, 1]) * n + s[:, 2], sign


def edge_counts(f, n):
    """(boundary, non-manifold, misoriented) undirected edges of faces on n vertices."""
    a, b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    forward = np.bincount(inv.reshape(-1), weights=(a < b).astype(float))
    return (int((counts == 1).sum()), int((counts > 2).sum()),
            int(((counts == 2) & (forward != 1)).sum()))


def components(f, n):
    rows, cols = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels[f[:, 0]]


def solid_angle_winding(v, f, points):
    """Exact winding numbers by the full solid-angle sum (van Oosterom & Strackee).

    Deliberately not libigl's hierarchical ``winding_number``: libigl 2.6.3 returned 1.0,
    0.912, 0.905 or 0.590 on identical calls for the bottle's axis centroid, a point 1e-18
    off the planes of its tree's boxes (seen in CI; reproduced by repeating the call)."""
    out = []
    for p in np.asarray(points, np.float64):
        a, b, c = (v[f[:, k]] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
               + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
        out.append(np.arctan2(det, den).sum() / (2.0 * np.pi))
    return np.array(out)


def volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


class Analysis:
    """A model's parsed file and reference, in one exactly merged index space."""

    def __init__(self, v, f, rv, rf):
        self.v, self.f = v, f
        allv = np.concatenate([v, rv])
        self.pos, inv = np.unique(allv, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        self.n = len(self.pos)
        self.fm, self.rm = inv[:len(v)][f], inv[len(v):][rf]
        self.key, self.sign = keys_and_signs(self.fm, self.n)
        self.rkey, self.rsign = keys_and_signs(self.rm, self.n)
        _, self.group, self.count = np.unique(self.key, return_inverse=True, return_counts=True)
        self.group = self.group.reshape(-1)
        ref = dict(zip(self.rkey.tolist(), self.rsign.tolist(), strict=True))
        # winding of the reference face with the same position triple (0: none, a fin)
        self.ref_sign = np.array([ref.get(k, 0) for k in self.key.tolist()])

    def pairs(self):
        """(outward face, twin face) index pairs: position triples stored twice."""
        two = np.flatnonzero(self.count == 2)
        faces = np.argsort(self.group, kind="stable")
        starts = np.r_[0, np.cumsum(self.count)[:-1]]
        i, j = faces[starts[two]], faces[starts[two] + 1]
        outward_i = self.sign[i] == self.ref_sign[i]
        return np.where(outward_i, i, j), np.where(outward_i, j, i)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("shapenet")
    info = write_shapenet_models(root)
    out = {}
    for name, m in info.items():
        folder = root / m.class_id / m.model_id / "models"
        v, f = parse_obj(str(folder / "model_normalized.obj"))
        out[name] = (m, folder, v, f, Analysis(v, f, *reference_mesh(name)))
    return out


# ============================================================================ all models
def test_model_names_and_order():
    assert MODEL_NAMES == ("can", "mug", "bowl", "bottle", "remote", "jar", "knife", "camera")
    assert model_names_closed() == ("can", "mug", "bottle", "remote", "jar")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_obj_text_shapenet_like(models, name):
    m, folder, v, f, _ = models[name]
    text = (folder / "model_normalized.obj").read_text()
    assert text == shapenet_obj_text(name)
    lines = text.splitlines()
    assert sum(ln.startswith("mtllib ") for ln in lines) == 1
    for key in ("o", "g", "usemtl", "v", "vt", "vn", "f"):
        assert any(ln.startswith(key + " ") for ln in lines), key
    faces = [ln.split()[1:] for ln in lines if ln.startswith("f ")]
    assert all(len(tok.split("/")) == 3 for fl in faces[:50] for tok in fl)
    if name in ("can", "remote", "camera", "knife"):
        assert any(len(fl) == 4 for fl in faces)  # quads
    assert (len(v), len(f)) == (m.n_vertices, m.n_faces)
    assert np.linalg.norm(v.max(0) - v.min(0)) == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(0.5 * (v.max(0) + v.min(0)), 0.0, atol=1e-5)
    assert "-0.000000" not in text


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_twins_windings_and_order(models, name):
    m, _, v, f, a = models[name]
    assert set(a.count.tolist()) <= {1, 2}  # no triangle stored more than twice
    outward, twin = a.pairs()
    assert len(outward) == m.twin_faces
    assert (a.sign[outward] == -a.sign[twin]).all()  # twins have the opposite winding
    assert (a.ref_sign[outward] != 0).all()
    if m.doubling in DOUBLED:
        assert 2 * m.twin_faces == m.n_faces  # every triangle doubled
    elif m.doubling == "none":
        assert m.twin_faces == 0
    else:
        assert m.doubling == "partial"
        fraction = m.twin_faces / (m.n_faces - m.twin_faces)
        assert 0.3 < fraction < 0.7, fraction
    first = outward < twin
    if m.doubling == "outward_first":
        assert first.all()
    elif m.doubling == "outward_last":
        assert not first.any()
    elif m.doubling in ("mixed", "partial"):
        assert 0.3 < first.mean() < 0.7
    # single-sided faces: as in the reference except the flipped ones (and fins)
    single = a.count[a.group] == 1
    assert int((single & (a.sign == -a.ref_sign)).sum()) == m.flipped_faces
    # every stored face is a reference face (the camera adds fins, removes holes)
    stored, ref = set(a.key.tolist()), set(a.rkey.tolist())
    if name == "camera":
        assert 0 < len(stored - ref) <= 16 and 0 < len(ref - stored) <= 24
    else:
        assert stored == ref


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_reference_in_parsed_coordinates(models, name):
    m, _, v, f, a = models[name]
    rv, rf = reference_mesh(name)
    assert rv.dtype == np.float64 and rf.dtype == np.int64 and rf.shape[1] == 3
    assert len(np.unique(rv, axis=0)) == len(rv)  # positions merged
    assert np.unique(rf).tolist() == list(range(len(rv)))  # all referenced
    # bit-identical to positions the reader returns
    file_rows = {r.tobytes() for r in v}
    assert all(r.tobytes() in file_rows for r in rv)
    assert len(a.rkey) == len(set(a.rkey.tolist()))  # single-sided: no triangle twice
    labels = components(rf, len(rv))
    assert len(np.unique(labels)) == m.parts


@pytest.mark.parametrize("name", model_names_closed() + ("camera",))
def test_reference_closed_outward_winding_one(models, name):
    m = models[name][0]
    rv, rf = reference_mesh(name)
    assert edge_counts(rf, len(rv)) == (0, 0, 0)  # every edge: 2 faces, opposite directions
    assert m.reference_closed
    labels = components(rf, len(rv))
    volumes = [volume(rv, rf[labels == c]) for c in range(labels.max() + 1)]
    assert min(volumes) > 0  # every part outward
    big = int(np.argmax(volumes))
    inside = rv[np.unique(rf[labels == big])].mean(axis=0)  # centre of the main part
    far = np.array([3.0, 3.0, 3.0])
    w = solid_angle_winding(rv, rf, np.array([inside, far]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-6)


def test_open_references(models):
    for name in ("bowl", "knife"):
        m = models[name][0]
        rv, rf = reference_mesh(name)
        assert not m.closed and not m.reference_closed and m.expected_rejected
        assert edge_counts(rf, len(rv))[0] > 0
    assert models["camera"][0].reference_closed and not models["camera"][0].closed


# ============================================================================ per model
def test_can_twin_follows_on_same_indices(models):
    _, folder, v, f, _ = models["can"]
    faces = [ln.split()[1:] for ln in (folder / "model_normalized.obj").read_text().splitlines()
             if ln.startswith("f ")]
    assert len(faces) % 2 == 0
    for out, twin in zip(faces[0::2], faces[1::2], strict=True):
        assert twin == [out[0]] + out[:0:-1]  # same tokens, reversed winding
    assert len(np.unique(v, axis=0)) == len(v)  # no duplicated positions


def test_mug_twins_on_duplicate_positions(models):
    m, _, v, f, a = models["mug"]
    assert len(np.unique(v, axis=0)) == len(v) // 2  # every position written twice
    outward, twin = a.pairs()
    assert len(outward) == len(f) // 2 and (twin < outward).all()  # inward copy first
    # the twin's v indices are other lines than the outward copy's, at the same positions
    for i, j in zip(outward[:100], twin[:100], strict=True):
        assert not set(f[i]) & set(f[j])
        assert {v[k].tobytes() for k in f[i]} == {v[k].tobytes() for k in f[j]}
    assert m.parts == 2


def test_bottle_per_face_vertices_mixed_order(models):
    m, _, v, f, a = models["bottle"]
    assert m.n_vertices > 32767 and m.doubling == "mixed"
    assert np.array_equal(f, np.arange(3 * len(f)).reshape(-1, 3))  # own 3 v lines per face
    outward, twin = a.pairs()
    assert 2 * len(outward) == len(f)
    assert not m.expected_rejected


def test_remote_flipped_faces(models):
    m, _, v, f, a = models["remote"]
    assert m.flipped_faces == 2 and m.twin_faces == 0 and m.has_cache
    uniq, fm = merge(v, f)
    assert edge_counts(fm, len(uniq)) == (0, 0, 4)  # misoriented around the flipped cap
    bad = a.sign == -a.ref_sign
    fixed = fm.copy()
    fixed[bad] = fixed[bad][:, ::-1]
    assert edge_counts(fixed, len(uniq)) == (0, 0, 0) and volume(uniq, fixed) > 0


def test_jar_partial_overlapping_parts(models):
    m, _, v, f, a = models["jar"]
    uniq, fm = merge(v, f)
    assert len(np.unique(components(fm, len(uniq)))) == m.parts == 4
    assert 0 < m.twin_faces < m.n_faces // 2
    assert len(uniq) < len(v)  # the body's twins on duplicate positions
    rv, rf = reference_mesh("jar")
    labels = components(rf, len(rv))
    boxes = [(rv[np.unique(rf[labels == c])].min(0), rv[np.unique(rf[labels == c])].max(0))
             for c in range(4)]
    overlapping = sum(bool((lo1 < hi2).all() and (lo2 < hi1).all())
                      for k, (lo1, hi1) in enumerate(boxes) for lo2, hi2 in boxes[k + 1:])
    assert overlapping >= 3  # lid-body, knob-lid, band-body


def test_knife_sheet_stored_twice(models):
    m, _, v, f, a = models["knife"]
    assert m.expected_rejected and m.parts == 2
    rv, rf = reference_mesh("knife")
    labels = components(rf, len(rv))
    open_parts = [c for c in np.unique(labels) if edge_counts(rf[labels == c], len(rv))[0] > 0]
    assert len(open_parts) == 1  # the blade; the handle is closed
    sheet = set(a.rkey[labels == open_parts[0]].tolist())
    in_sheet = np.array([k in sheet for k in a.key.tolist()])
    assert (a.count[a.group[in_sheet]] == 2).all()  # every sheet triangle twice ...
    outward, twin = a.pairs()
    both = in_sheet[outward]
    assert both.sum() == len(sheet) and (a.sign[outward[both]] == -a.sign[twin[both]]).all()
    assert in_sheet.mean() > 0.5  # ... and the sheet dominates the model


def test_camera_messy_open(models):
    m, _, v, f, a = models["camera"]
    assert 28000 <= m.n_faces <= 31000 and m.doubling == "partial"
    assert m.twin_faces > 0 and m.flipped_faces > 0 and not m.closed
    uniq, fm = merge(v, f)
    assert len(uniq) < len(v)  # positions duplicated per token
    assert len(np.unique(components(fm, len(uniq)))) >= 150
    # reduce twins to one copy: holes and fins remain
    _, first = np.unique(a.key, return_index=True)
    boundary, nonmanifold, _ = edge_counts(fm[first], len(uniq))
    assert boundary > 0 and nonmanifold > 0
    # most parts overlap another part: count part boxes that intersect some other box
    labels = components(fm, len(uniq))
    order = np.argsort(labels, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(labels[order]) != 0])
    pts = uniq[fm[order]]  # (F, 3, 3)
    lo = np.minimum.reduceat(pts.min(axis=1), starts)
    hi = np.maximum.reduceat(pts.max(axis=1), starts)
    inter = (lo[:, None] < hi[None]).all(-1) & (lo[None] < hi[:, None]).all(-1)
    np.fill_diagonal(inter, False)
    assert inter.any(axis=1).mean() > 0.8


# ============================================================================ cache, API
@pytest.mark.parametrize("name", ["can", "remote"])
def test_pkl_cache_merged_positions_twins_kept(models, name):
    m, folder, v, f, _ = models[name]
    with open(folder / "model_normalized.pkl", "rb") as fh:
        d = pickle.load(fh)  # written by the test's own generator: trusted
    assert d["vertices"].dtype == np.float32 and d["faces"].dtype == np.int64
    assert len(np.unique(d["vertices"], axis=0)) == len(d["vertices"])
    assert len(d["faces"]) == len(f) == m.n_faces  # twin faces kept
    np.testing.assert_array_equal(d["vertices"][d["faces"]], v[f].astype(np.float32))
    assert sum(models[n][0].has_cache for n in MODEL_NAMES) == 2


def test_deterministic(models, tmp_path):
    again = write_shapenet_models(tmp_path)
    for name, (m, folder, _v, _f, _) in models.items():
        assert again[name] == m
        other = tmp_path / m.class_id / m.model_id / "models"
        for file in sorted(folder.iterdir()):
            assert (other / file.name).read_bytes() == file.read_bytes(), (name, file.name)


def test_messy_open_model(models):
    _, _, v, f, _ = models["camera"]
    mv, mf = messy_open_model(0)
    assert mv.dtype == np.float64 and mf.dtype == np.int64
    assert np.array_equal(mv, v) and np.array_equal(mf, f)  # = the camera as parsed
    sv, sf = messy_open_model(0, single_sided=True)
    rv, rf = reference_mesh("camera")
    assert np.array_equal(sv, rv) and np.array_equal(sf, rf)
    ov, of = messy_open_model(1)
    assert 28000 <= len(of) <= 31000 and not np.array_equal(ov[:100], mv[:100])
    ov2, of2 = messy_open_model(1)
    assert np.array_equal(ov, ov2) and np.array_equal(of, of2)


def test_doubled_utility():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    dv, df = doubled(v, f, "first")
    assert np.array_equal(dv, v) and df.dtype == np.int64 and df.shape == (8, 3)
    assert np.array_equal(df[0::2], f) and np.array_equal(df[1::2], f[:, [0, 2, 1]])
    _, df = doubled(v, f, "last")
    assert np.array_equal(df[1::2], f) and np.array_equal(df[0::2], f[:, [0, 2, 1]])
    big = np.arange(3000).reshape(-1, 3)
    _, df = doubled(np.zeros((3000, 3)), big, "mixed", seed=1)
    given_first = (df[0::2] == big).all(axis=1)
    assert ((df[1::2] == big).all(axis=1) == ~given_first).all()
    assert 0.4 < given_first.mean() < 0.6
    _, df2 = doubled(np.zeros((3000, 3)), big, "mixed", seed=1)
    assert np.array_equal(df, df2)
    dv, df = doubled(v, f, "first", duplicate_vertices=True)
    assert np.array_equal(dv, np.concatenate([v, v])) and (df[1::2] >= 4).all()
    with pytest.raises(ValueError):
        doubled(v, f, "random")
