"""The reference wrist cap (AlignSDF / gSDF ``closed_fmano.npy``), the old single fan, the
reference's face-label file and per-point labels (issue 13, item 5).

The expected cap is written here from the public ``closed_fmano.npy`` rows 1538-1551
(zerchen/gSDF@05101b5 ``common/mano/assets/closed_fmano.npy``, the same file as
zerchen/AlignSDF ``mano/closed_fmano.npy``), not from sdfprep's code. Real MANO data and the
reference's label file never enter the repository: meshes and label tables are built here.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from sdfprep.errors import ConfigError, MeshError
from sdfprep.mano import (
    close_wrist,
    find_boundary_loops,
    hand_part_labels,
    load_face_labels,
    mano_forward,
    point_part_labels,
)

from .mano_fixtures import MIRROR, random_pose

#: closed_fmano.npy rows 1538-1551 (0-based vertex ids).
REFERENCE_CAP = [(92, 38, 122), (234, 92, 122), (239, 234, 122), (279, 239, 122),
                 (215, 279, 122), (215, 122, 118), (215, 118, 117), (215, 117, 119),
                 (215, 119, 120), (215, 120, 108), (215, 108, 79), (215, 79, 78),
                 (215, 78, 121), (214, 215, 121)]
#: The real right model's wrist loop in the direction of its boundary half-edges.
REAL_LOOP = [78, 79, 108, 120, 119, 117, 118, 122, 38, 92, 234, 239, 279, 215, 214, 121]


def canon(t) -> tuple:
    """An oriented triangle up to cyclic rotation (smallest id first)."""
    t = [int(x) for x in t]
    k = t.index(min(t))
    return tuple(t[k:] + t[:k])


def cone(loop, flip=False):
    """An open cone whose only boundary is ``loop`` (in its half-edge direction), outward;
    ``flip`` mirrors it (x -> -x, reversed faces), as the left MANO model is."""
    top = 0
    n = max(loop) + 1
    v = np.zeros((n, 3))
    ang = 2 * np.pi * np.arange(len(loop)) / len(loop)
    v[loop] = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    v[top] = (0.0, 0.0, 1.0)
    f = np.array([(loop[k], loop[(k + 1) % len(loop)], top) for k in range(len(loop))])
    if flip:
        v, f = v * MIRROR, f[:, ::-1].copy()
    return v, f


def assert_closed_outward(v, f):
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0


# ----------------------------------------------------------------------------- the cap
@pytest.mark.parametrize("flip", [False, True], ids=["right", "left"])
def test_reference_cap_on_the_real_loop_is_closed_fmano(flip):
    """Kills: one-apex fan as default, apexes swapped, fans over the wrong arcs, reversed
    orientation, rows out of the reference's order."""
    v, f = cone(REAL_LOOP, flip)
    closed = close_wrist(f)
    np.testing.assert_array_equal(closed[:len(f)], f)
    cap = closed[len(f):]
    expected = [t[::-1] if flip else t for t in REFERENCE_CAP]  # the mirror: rows reversed
    assert len(cap) == 14
    assert {canon(t) for t in cap} == {canon(t) for t in expected}  # same oriented triangles
    assert [canon(t) for t in cap] == [canon(t) for t in expected]  # in the reference's rows
    assert_closed_outward(v, closed)


@pytest.mark.parametrize("side", ["right", "left"])
def test_stand_in_has_the_real_loop_and_gets_the_reference_cap(models, side):
    model = models[side]
    (loop,) = find_boundary_loops(model.faces)
    want = REAL_LOOP if side == "right" else REAL_LOOP[::-1]
    k = loop.tolist().index(want[0])
    assert np.roll(loop, -k).tolist() == want  # same ids, same direction as the real model
    cap = close_wrist(model.faces)[1538:]
    expected = REFERENCE_CAP if side == "right" else [t[::-1] for t in REFERENCE_CAP]
    assert [canon(t) for t in cap] == [canon(t) for t in expected]
    closed = close_wrist(model.faces)
    rng = np.random.default_rng(5)
    out = mano_forward(model, random_pose(rng, 3, 15, scale=0.5), rng.normal(size=(3, 10)),
                       pose_format="pca", flat_hand_mean=False)
    assert_closed_outward(model.v_template, closed)
    for verts in out.vertices:
        assert_closed_outward(verts, closed)


def test_single_fan_option_still_works(right_model):
    """The old cap stays available: one fan from the loop's smallest id (38), or from the
    best-shaped apex with vertices; both closed and outward, both unlike the reference."""
    f = right_model.faces
    old = close_wrist(f, cap="single_fan")
    assert old.shape == (1552, 3)
    cap = old[1538:]
    assert all(38 in t for t in cap.tolist())  # one apex: the smallest loop id
    ref = {canon(t) for t in REFERENCE_CAP}
    assert {canon(t) for t in cap} != ref
    assert_closed_outward(right_model.v_template, old)
    shaped = close_wrist(f, right_model.v_template, cap="single_fan")
    apexes = set.intersection(*(set(t) for t in shaped[1538:].tolist()))
    assert len(apexes) == 1
    assert_closed_outward(right_model.v_template, shaped)
    # vertices do not change the reference cap
    np.testing.assert_array_equal(close_wrist(f, right_model.v_template), close_wrist(f))


def test_reference_cap_falls_back_to_the_single_fan_without_its_apexes(right_model, caplog):
    # a small mesh whose loop lacks 122: quietly the single fan
    loop = [500 if x == 122 else x for x in REAL_LOOP]
    v, f = cone(loop)
    np.testing.assert_array_equal(close_wrist(f), close_wrist(f, cap="single_fan"))
    assert_closed_outward(v, close_wrist(f))
    # a MANO-sized mesh whose loop lacks 215 (ids 215 and 0 swapped): a warning
    faces = right_model.faces.copy()
    a, b = faces == 215, faces == 0
    faces[a], faces[b] = 0, 215
    with caplog.at_level(logging.WARNING, logger="sdfprep.mano.topology"):
        closed = close_wrist(faces)
    assert "lacks vertex 122 or 215" in caplog.text
    np.testing.assert_array_equal(closed, close_wrist(faces, cap="single_fan"))


def test_unknown_cap_is_a_config_error(right_model):
    with pytest.raises(ConfigError, match="reference, single_fan"):
        close_wrist(right_model.faces, cap="centre")


# ----------------------------------------------------------------------------- label file
def reference_like_table(model) -> np.ndarray:
    """A table laid out like face2label_sealed.npy: int8 (1554, 4), rows 1538-1553 the seal
    (0, 0, 0, 1); columns 0-1 from the derived labels, column 2 a made-up contact region."""
    derived = hand_part_labels(model)[:1538]
    table = np.zeros((1554, 4), np.int8)
    table[:1538, :2] = derived
    table[:1538, 2] = np.arange(1538) % 7
    table[1538:, 3] = 1
    return table


def test_load_face_labels_reads_the_reference_layout(tmp_path, right_model):
    table = reference_like_table(right_model)
    p = tmp_path / "face2label_sealed.npy"
    np.save(p, table)
    lab = load_face_labels(p, 1552)
    assert lab.shape == (1552, 2) and lab.dtype == np.int8
    np.testing.assert_array_equal(lab, table[:1552, :2])
    np.testing.assert_array_equal(lab[1538:], 0)  # cap faces: palm
    # an exact-size two-column table (what hand_part_labels gives) and Fortran order
    np.save(p, np.asfortranarray(hand_part_labels(right_model).astype(np.int16)))
    np.testing.assert_array_equal(load_face_labels(p, 1552), hand_part_labels(right_model))


def _bad(tmp_path, name, array=None, raw=None):
    p = tmp_path / name
    if raw is not None:
        p.write_bytes(raw)
    else:
        np.save(p, array, allow_pickle=True)
    return p


@pytest.mark.parametrize("case", [
    "missing", "not_npy", "pickled", "float", "one_dim", "truncated", "too_few_rows",
    "extra_rows_not_seal", "out_of_range", "coarse_fine_disagree", "too_large", "directory",
])
def test_load_face_labels_refuses_bad_files(tmp_path, right_model, case, monkeypatch):
    """Each refusal names the file; a pickled array is refused from its header, unread."""
    import sdfprep.mano.labels as labels_mod

    table = reference_like_table(right_model)
    if case == "missing":
        p, match = tmp_path / "nope.npy", "not found"
    elif case == "not_npy":
        p, match = _bad(tmp_path, "a.npy", raw=b"hello world" * 10), "not a .npy"
    elif case == "pickled":
        arr = np.empty((1554, 4), dtype=object)
        arr[:] = 0
        p, match = _bad(tmp_path, "a.npy", arr), "plain integer"
        for name in ("pickle.load", "pickle.loads"):
            monkeypatch.setattr(name, lambda *a, **k: pytest.fail("unpickled"))
    elif case == "float":
        p, match = _bad(tmp_path, "a.npy", table.astype(np.float32)), "plain integer"
    elif case == "one_dim":
        p, match = _bad(tmp_path, "a.npy", table[:, 0].copy()), "shape"
    elif case == "truncated":
        good = _bad(tmp_path, "g.npy", table)
        p, match = _bad(tmp_path, "a.npy", raw=good.read_bytes()[:-10]), "truncated"
    elif case == "too_few_rows":
        p, match = _bad(tmp_path, "a.npy", table[:1540]), "1540 rows"
    elif case == "extra_rows_not_seal":
        t = table.copy()
        t[1553, 0], t[1553, 1] = 1, 1
        p, match = _bad(tmp_path, "a.npy", t), "wrist seal"
    elif case == "out_of_range":
        t = table.copy()
        t[7, 1] = 16
        p, match = _bad(tmp_path, "a.npy", t), "row 7 has labels .* fine 0-15"
    elif case == "coarse_fine_disagree":
        t = table.copy()
        k = int(np.flatnonzero(table[:, 1] == 4)[0])  # index finger, distal
        t[k, 0] = 3  # in range, but "middle"
        p, match = _bad(tmp_path, "a.npy", t), f"row {k} has coarse 3 but fine 4"
    elif case == "too_large":
        monkeypatch.setattr(labels_mod, "FACE_LABELS_MAX_BYTES", 1000)
        p, match = _bad(tmp_path, "a.npy", table), "larger than 1000"
        monkeypatch.setattr("builtins.open", lambda *a, **k: pytest.fail("opened before the "
                                                                        "size check"))
    else:
        p = tmp_path / "d.npy"
        p.mkdir()
        match = "not a regular file"
    with pytest.raises(ConfigError, match=match) as e:
        load_face_labels(p, 1552)
    assert str(p) in str(e.value)


def test_load_face_labels_checks_n_faces(tmp_path, right_model):
    p = tmp_path / "f.npy"
    np.save(p, reference_like_table(right_model))
    with pytest.raises(ConfigError, match="positive int"):
        load_face_labels(p, 0)
    assert load_face_labels(p, 1554).shape == (1554, 2)  # the sealed 16-triangle hand


# ----------------------------------------------------------------------------- per point
def test_point_part_labels_source_triangle_for_hand_surface_points():
    face_labels = np.array([[0, 0], [1, 1], [2, 4], [3, 7]], np.int8)
    nearest = np.array([0, 1, 2, 3, 0, 1])
    source = np.array([3, 2, -1, 1, 2, -1])
    from_hand = np.array([True, True, True, False, False, False])
    got = point_part_labels(face_labels, nearest, source, from_hand)
    # hand surface points: the triangle drawn from; hand uniform and object points: nearest
    np.testing.assert_array_equal(got, face_labels[[3, 2, 2, 3, 0, 1]])
    assert got.dtype == np.int8
    with pytest.raises(MeshError, match="outside the 4"):
        point_part_labels(face_labels, nearest + 1, source, from_hand)
    with pytest.raises(MeshError, match="three"):
        point_part_labels(face_labels, nearest[:5], source, from_hand)


def test_point_part_labels_with_the_sampler(right_model):
    """The sampler's source_triangle / hand_triangle index the closed hand's faces, so the
    labels of hand surface points are those of the face they lie near."""
    from sdfprep.geometry.sampling import SOURCE_HAND, SamplingConfig, sample_sdf

    faces = close_wrist(right_model.faces)
    hv = right_model.v_template
    ov = np.array([[0.0, 0.0, 0.0], [0.02, 0, 0], [0, 0.02, 0], [0, 0, 0.02]]) + hv.mean(0)
    of = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    cfg = SamplingConfig(surface_points=300, uniform_points=50)
    s = sample_sdf(hv, faces, ov, of, seed=3, config=cfg)
    labels = hand_part_labels(right_model)
    got = point_part_labels(labels, s.hand_triangle, s.source_triangle,
                            s.source_mesh == SOURCE_HAND)
    own = (s.source_mesh == SOURCE_HAND) & (s.source_triangle >= 0)
    np.testing.assert_array_equal(got[own], labels[s.source_triangle[own]])
    np.testing.assert_array_equal(got[~own], labels[s.hand_triangle[~own]])
    # perturbed points are not always nearest to the triangle they came from
    assert np.any(s.source_triangle[own] != s.hand_triangle[own])
