"""sdfprep.train.reconstruct: marching cubes of analytic SDFs in network units, meshes back
in the camera frame at the right place and size, file naming and atomic writers."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("skimage")

from sdfprep.errors import ConfigError, DatasetError, MeshError  # noqa: E402
from sdfprep.geometry.mesh import signed_volume  # noqa: E402
from sdfprep.io_mesh import load_mesh_file  # noqa: E402
from sdfprep.train.reconstruct import (  # noqa: E402
    Mesh,
    find_mesh_file,
    grid_axis,
    mesh_filename,
    prediction_filename,
    read_prediction,
    reconstruct_meshes,
    write_prediction,
    write_reconstruction,
)

from . import geometry_fixtures as fx  # noqa: E402

S = 7.018621123357809           # AlignSDF's ObMan scale factor
WRIST = np.array([0.031, -0.047, 0.612])   # camera frame, metres


def _sphere_fit(v: np.ndarray):
    """Least-squares sphere |v - c|^2 = rho^2 (linear in c and rho^2 - |c|^2)."""
    a = np.c_[2 * v, np.ones(len(v))]
    sol = np.linalg.lstsq(a, (v * v).sum(1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def _analytic(hand_sdf_m, obj_sdf_m, calls=None):
    """An sdf_fn in network units from wrist-frame metric SDFs (as the model helper)."""
    def fn(x):
        if calls is not None:
            calls.append(x)
        p = x.astype(np.float64) * (2.0 / S)            # network units -> wrist metres
        return hand_sdf_m(p) * (S / 2.0), obj_sdf_m(p) * (S / 2.0)
    return fn


def test_sphere_comes_back_in_the_camera_frame_at_its_place_and_radius():
    """A sphere of radius 4 cm at a known wrist offset: every vertex lies on it to within
    the marching-cubes error of a convex SDF (inside by at most h^2 / (2 r), h the grid
    spacing in metres), the fitted centre is wrist_cam + offset to 0.05 mm and the
    enclosed volume is positive (faces outwards) and the sphere's to the faceting error."""
    c, r = np.array([0.030, 0.012, -0.021]), 0.04
    c_obj, r_obj = np.array([-0.05, 0.0, 0.01]), 0.03
    fn = _analytic(lambda p: np.linalg.norm(p - c, axis=1) - r,
                   lambda p: np.linalg.norm(p - c_obj, axis=1) - r_obj)
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=64)
    h = 2.0 / 63 * 2.0 / S
    assert rec.voxel_m == pytest.approx(h, rel=1e-12)
    for mesh, centre, radius in ((rec.hand, c, r), (rec.obj, c_obj, r_obj)):
        assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
        d = np.linalg.norm(mesh.vertices - (WRIST + centre), axis=1)
        assert d.max() <= radius + 1e-6
        assert d.min() >= radius - h * h / (2 * radius)
        fc, fr = _sphere_fit(mesh.vertices)
        np.testing.assert_allclose(fc, WRIST + centre, atol=5e-5)
        assert fr == pytest.approx(radius, abs=h * h / (2 * radius))
        vol = signed_volume(mesh.vertices, mesh.faces)
        # > 0: faces outwards; inscribed in the sphere, enclosing the one h/2 smaller
        assert 4 / 3 * np.pi * (radius - h / 2) ** 3 < vol < 4 / 3 * np.pi * radius ** 3
    assert rec.open_boundary == {"hand": False, "obj": False}


def test_box_extents_are_exact_per_axis():
    """An axis-aligned box with three different half-extents: its SDF is linear across each
    face (where the grid points next to it are nearer to it than to the other faces: every
    half-extent exceeds the grid spacing), so marching cubes puts the extreme vertices
    exactly on the faces: the vertex bounding box is wrist + centre -/+ half-extents to 1 um
    in x, y and z separately (catches a swapped axis, a wrong 2/S and a missing wrist)."""
    centre, ext = np.array([0.0213, -0.0117, 0.0089]), np.array([0.1, 0.06, 0.034])
    centre2, ext2 = centre + 0.01, np.array([0.08, 0.05, 0.04])
    fn = _analytic(lambda p: fx.box_sdf(p, ext, centre), lambda p: fx.box_sdf(p, ext2, centre2))
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=64)
    assert rec.voxel_m < ext2.min() / 2 and rec.voxel_m < ext.min() / 2
    for mesh, c, e in ((rec.hand, centre, ext), (rec.obj, centre2, ext2)):
        np.testing.assert_allclose(mesh.vertices.min(0), WRIST + c - e / 2, atol=1e-6)
        np.testing.assert_allclose(mesh.vertices.max(0), WRIST + c + e / 2, atol=1e-6)


def test_sdf_fn_gets_float32_network_units_in_chunks():
    """The query points are (N, 3) float32 network units spanning [-bound, bound]^3 with
    both ends included, in chunks of at most ``chunk`` points, each grid point once."""
    calls = []
    fn = _analytic(lambda p: np.linalg.norm(p, axis=1) - 0.05,
                   lambda p: np.linalg.norm(p, axis=1) - 0.03, calls)
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=9, bound=0.5,
                             chunk=100)
    assert len(calls) == int(np.ceil(9 ** 3 / 100))
    assert all(c.dtype == np.float32 and c.ndim == 2 and c.shape[1] == 3 and len(c) <= 100
               for c in calls)
    pts = np.concatenate(calls)
    assert len(np.unique(pts, axis=0)) == 9 ** 3
    np.testing.assert_allclose(np.unique(pts[:, 0]), grid_axis(9, 0.5), atol=1e-7)
    assert rec.bound == 0.5 and rec.resolution == 9


def test_no_zero_crossing_gives_none():
    """An SDF positive everywhere (nothing predicted) or negative everywhere (no surface)
    gives None; the other mesh is still reconstructed."""
    fn = _analytic(lambda p: np.linalg.norm(p, axis=1) - 0.05,
                   lambda p: np.full(len(p), 0.3))
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=16)
    assert rec.hand is not None and rec.obj is None
    fn = _analytic(lambda p: np.full(len(p), -0.1), lambda p: np.linalg.norm(p, axis=1) - 0.05)
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=16)
    assert rec.hand is None and rec.obj is not None


def test_open_boundary_is_reported():
    """A surface larger than the grid is cut open: flagged (and logged)."""
    fn = _analytic(lambda p: np.linalg.norm(p, axis=1) - 0.5,
                   lambda p: np.linalg.norm(p, axis=1) - 0.05)
    rec = reconstruct_meshes(fn, scale_factor=S, wrist_cam=WRIST, resolution=16)
    assert rec.open_boundary == {"hand": True, "obj": False}


def test_bad_sdf_outputs_and_parameters_are_errors():
    nan = _analytic(lambda p: np.full(len(p), np.nan), lambda p: np.ones(len(p)))
    with pytest.raises(MeshError, match="non-finite hand"):
        reconstruct_meshes(nan, scale_factor=S, wrist_cam=WRIST, resolution=8)
    with pytest.raises(ConfigError, match="expected"):
        reconstruct_meshes(lambda x: (np.zeros(3), np.zeros(len(x))), scale_factor=S,
                           wrist_cam=WRIST, resolution=8)
    with pytest.raises(ConfigError, match="must return"):
        reconstruct_meshes(lambda x: np.zeros(len(x)), scale_factor=S, wrist_cam=WRIST,
                           resolution=8)
    ok = _analytic(lambda p: np.ones(len(p)), lambda p: np.ones(len(p)))
    for kw in ({"resolution": 2}, {"bound": 0.0}, {"chunk": 0}, {"scale_factor": -1.0},
               {"wrist_cam": [0.0, 0.0]}):
        args = {"scale_factor": S, "wrist_cam": WRIST, "resolution": 8, **kw}
        with pytest.raises(ConfigError):
            reconstruct_meshes(ok, **args)


def test_file_names_are_defined_once_and_checked():
    assert mesh_filename("00000012", "hand") == "00000012_hand.ply"
    assert mesh_filename("00000012", "obj", "obj") == "00000012_obj.obj"
    assert prediction_filename("00000012") == "00000012_pred.json"
    with pytest.raises(DatasetError):
        mesh_filename("../../etc", "hand")
    with pytest.raises(ConfigError):
        mesh_filename("00000012", "object")
    with pytest.raises(ConfigError):
        mesh_filename("00000012", "hand", "stl")


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_written_meshes_read_back_and_missing_meshes_leave_no_file(tmp_path, fmt):
    """Both formats round-trip the camera-frame vertices (trimesh writes float32 PLY: 0.1 um
    at 1 m; OBJ to its printed precision) and faces; a None mesh removes a stale file of
    either format; two formats of one mesh are refused as ambiguous."""
    v, f = fx.sphere(2, 0.05, WRIST)
    from sdfprep.train.reconstruct import Reconstruction

    rec = Reconstruction(Mesh(v, f), Mesh(v * 1.01, f), 32, 1.0, 0.001, {})
    paths = write_reconstruction(tmp_path, "00000007", rec, fmt=fmt, fsync=False)
    assert paths["hand"].name == f"00000007_hand.{fmt}"
    assert find_mesh_file(tmp_path, "00000007", "obj") == paths["obj"]
    rv, rf = load_mesh_file(paths["hand"])
    np.testing.assert_allclose(rv, v, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(rf, f)
    assert not list(tmp_path.glob("*.tmp-*"))
    write_reconstruction(tmp_path, "00000007", Reconstruction(Mesh(v, f), None, 32, 1.0,
                                                              0.001, {}), fmt=fmt, fsync=False)
    assert find_mesh_file(tmp_path, "00000007", "obj") is None
    other = "obj" if fmt == "ply" else "ply"
    (tmp_path / f"00000007_hand.{other}").write_bytes(paths["hand"].read_bytes())
    with pytest.raises(DatasetError, match="keep one"):
        find_mesh_file(tmp_path, "00000007", "hand")


def test_prediction_file_round_trip_and_validation(tmp_path):
    j = fx.rng(1).normal(size=(21, 3)) * 0.05 + WRIST
    t = np.array([0.01, -0.02, 0.03])
    p = write_prediction(tmp_path, "00000003", joints_cam=j, object_translation_wrist=t,
                         fsync=False)
    assert p.name == "00000003_pred.json"
    back = read_prediction(tmp_path, "00000003")
    np.testing.assert_array_equal(back["joints_cam"], j)
    np.testing.assert_array_equal(back["object_translation_wrist"], t)
    assert read_prediction(tmp_path, "00000004") == {}
    write_prediction(tmp_path, "00000005", object_translation_wrist=t, fsync=False)
    assert set(read_prediction(tmp_path, "00000005")) == {"object_translation_wrist"}
    with pytest.raises(ConfigError):
        write_prediction(tmp_path, "00000006", joints_cam=j[:20])
    (tmp_path / "00000008_pred.json").write_text(json.dumps({"joints_cam": [[0, 0]]}))
    with pytest.raises(DatasetError, match="00000008_pred.json"):
        read_prediction(tmp_path, "00000008")
