"""Meshes from a model's two SDFs: marching cubes in the network frame, written in the camera frame.

The library part of ``sdfprep reconstruct`` (the command that loads a trained run is wired
elsewhere; it hands :func:`reconstruct_meshes` a callable). Frames and units, as in
``docs/train.md`` (``S`` = the build's dataset scale factor)::

    x_net   = p_wrist * S / 2         network units: what the model is queried with
    p_wrist = x_net * 2 / S           metres, wrist frame (origin MANO joint 0, camera axes)
    p_cam   = p_wrist + wrist_cam     metres, camera frame (OpenCV axes), the build's wrist

:func:`reconstruct_meshes` samples both SDFs on a regular grid of ``resolution``^3 points
spanning ``[-bound, bound]^3`` network units (DeepSDF's grid: ``bound`` = 1, spacing
``2 bound / (resolution - 1)``), extracts each zero level set with scikit-image's marching
cubes (Lewiner), and maps the vertices to camera-frame metres with the build's own stored
``wrist_cam`` and scale factor. Faces are oriented outwards (SDF negative inside).

Files (one naming rule, :func:`mesh_filename` / :func:`prediction_filename`, shared with
:mod:`sdfprep.train.evaluate`): ``<sample_id>_hand.ply``, ``<sample_id>_obj.ply`` (or
``.obj``) and, when the model predicts them, ``<sample_id>_pred.json`` with the predicted
joints and object translation (what ``sdfprep evaluate`` scores as Hje and Ote). Every file
is written atomically (temporary name, fsync, rename).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._files import atomic_write, atomic_write_json
from .._records import read_json
from ..errors import ConfigError, DatasetError, MeshError, MissingDependencyError
from ..export import checked_sample_id

log = logging.getLogger(__name__)

#: The two meshes of a sample, as they appear in file names.
PARTS = ("hand", "obj")
#: Mesh file formats :func:`write_mesh` writes and :func:`find_mesh_file` looks for, in
#: order of preference.
MESH_FORMATS = ("ply", "obj")
#: Default query points per call of ``sdf_fn`` (float32 (N, 3): 3 MiB per chunk).
DEFAULT_CHUNK = 262_144
#: Largest ``<id>_pred.json`` read back (bytes): sdfprep writes about 2 kB.
PREDICTION_MAX_BYTES = 1 << 20


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : (V, 3) float64
        Metres, camera frame (OpenCV axes) for everything reconstruct writes.
    faces : (F, 3) int64
        Oriented outwards (counter-clockwise seen from outside).
    """

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class Reconstruction:
    """The meshes of one sample and the grid they were extracted on.

    Attributes
    ----------
    hand, obj : Mesh or None
        Camera-frame meshes in metres; None where that SDF has no zero crossing on the grid
        (entirely positive or entirely negative).
    resolution : int
        Grid points per axis.
    bound : float
        Half-width of the grid cube, network units.
    voxel_m : float
        Grid spacing in metres (``2 bound / (resolution - 1) * 2 / S``): the scale of the
        marching-cubes discretisation error.
    open_boundary : dict
        ``{"hand": bool, "obj": bool}``: True where the SDF is negative somewhere on the
        grid's boundary, so the surface is cut open by the grid (raise ``bound``).
    """

    hand: Mesh | None
    obj: Mesh | None
    resolution: int
    bound: float
    voxel_m: float
    open_boundary: dict


# --------------------------------------------------------------------------- naming
def mesh_filename(sample_id: str, part: str, fmt: str = "ply") -> str:
    """The file name of a sample's reconstructed (or ground-truth) mesh.

    Parameters
    ----------
    sample_id : str
        8-digit dataset sample id (ObMan frame stem, DexYCB toolkit index).
    part : {"hand", "obj"}
    fmt : {"ply", "obj"}

    Returns
    -------
    str
        ``"<sample_id>_<part>.<fmt>"``, e.g. ``"00000012_hand.ply"`` (AlignSDF's names).

    Raises
    ------
    ConfigError
        Unknown part or format.
    DatasetError
        A sample id that is not a plain 8-digit id (it becomes a file name).
    """
    if part not in PARTS:
        raise ConfigError(f"mesh part must be one of {PARTS}, got {part!r}")
    if fmt not in MESH_FORMATS:
        raise ConfigError(f"mesh format must be one of {MESH_FORMATS}, got {fmt!r}")
    return f"{checked_sample_id(sample_id, 'mesh file name')}_{part}.{fmt}"


def prediction_filename(sample_id: str) -> str:
    """``"<sample_id>_pred.json"``: a sample's predicted joints and object translation."""
    return f"{checked_sample_id(sample_id, 'prediction file name')}_pred.json"


def find_mesh_file(directory, sample_id: str, part: str) -> Path | None:
    """The mesh file of ``(sample_id, part)`` in ``directory``, or None if there is none.

    Looks for every format of :data:`MESH_FORMATS` under :func:`mesh_filename`'s name.

    Raises
    ------
    DatasetError
        More than one format present (``00000012_hand.ply`` and ``00000012_hand.obj``):
        which one is meant is ambiguous.
    """
    found = [Path(directory) / mesh_filename(sample_id, part, fmt) for fmt in MESH_FORMATS]
    found = [p for p in found if p.is_file()]
    if len(found) > 1:
        raise DatasetError(f"{directory}: both {found[0].name} and {found[1].name} exist; "
                           "keep one")
    return found[0] if found else None


# --------------------------------------------------------------------------- marching cubes
def grid_axis(resolution: int, bound: float = 1.0) -> np.ndarray:
    """The grid coordinates along one axis, network units.

    Returns
    -------
    (resolution,) float64
        ``-bound + i * 2 bound / (resolution - 1)``, i = 0..resolution-1 (both ends included).
    """
    return -bound + np.arange(resolution, dtype=np.float64) * (2.0 * bound / (resolution - 1))


def _check_grid(resolution, bound, chunk) -> tuple[int, float, int]:
    if isinstance(resolution, bool) or int(resolution) != resolution or resolution < 3:
        raise ConfigError(f"resolution must be an integer >= 3, got {resolution!r}")
    if not (isinstance(bound, (int, float)) and math.isfinite(bound) and bound > 0):
        raise ConfigError(f"bound must be a positive number (network units), got {bound!r}")
    if isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1:
        raise ConfigError(f"chunk must be a positive integer, got {chunk!r}")
    return int(resolution), float(bound), int(chunk)


def evaluate_sdf_grid(sdf_fn: Callable, resolution: int = 128, bound: float = 1.0,
                      chunk: int = DEFAULT_CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """Both SDFs on the ``resolution``^3 grid of :func:`grid_axis`, in chunks.

    Parameters
    ----------
    sdf_fn : callable
        ``sdf_fn(points)`` with ``points`` (N, 3) float32 network units (wrist frame x S/2,
        x, y, z) returns ``(hand_sdf, obj_sdf)``, each (N,) array-like in network units,
        negative inside.
    resolution, bound, chunk : see :func:`reconstruct_meshes`.

    Returns
    -------
    hand, obj : (resolution, resolution, resolution) float64
        ``hand[i, j, k]`` is the hand SDF at ``(x_i, y_j, z_k)``.

    Raises
    ------
    ConfigError
        Invalid grid parameters, or ``sdf_fn`` returning the wrong shapes.
    MeshError
        ``sdf_fn`` returned NaN or infinite values.
    """
    resolution, bound, chunk = _check_grid(resolution, bound, chunk)
    ax = grid_axis(resolution, bound)
    n = resolution ** 3
    hand = np.empty(n, np.float64)
    obj = np.empty(n, np.float64)
    for start in range(0, n, chunk):
        idx = np.arange(start, min(start + chunk, n), dtype=np.int64)
        i, rest = np.divmod(idx, resolution * resolution)
        j, k = np.divmod(rest, resolution)
        pts = np.stack([ax[i], ax[j], ax[k]], axis=1).astype(np.float32)
        out = sdf_fn(pts)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise ConfigError("sdf_fn(points) must return (hand_sdf, obj_sdf), got "
                              f"{type(out).__name__}")
        for name, values, dest in (("hand", out[0], hand), ("obj", out[1], obj)):
            v = np.asarray(values, dtype=np.float64).reshape(-1)
            if v.shape != (len(idx),):
                raise ConfigError(f"sdf_fn returned {name}_sdf with {v.size} values for "
                                  f"{len(idx)} points (expected ({len(idx)},))")
            if not np.isfinite(v).all():
                raise MeshError(f"sdf_fn returned {int((~np.isfinite(v)).sum())} non-finite "
                                f"{name} SDF values")
            dest[start:start + len(idx)] = v
    shape = (resolution,) * 3
    return hand.reshape(shape), obj.reshape(shape)


def marching_cubes_net(volume: np.ndarray, bound: float = 1.0
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """The zero level set of an SDF grid (scikit-image marching cubes), network units.

    Parameters
    ----------
    volume : (R, R, R) float
        SDF values on :func:`grid_axis` ``(R, bound)`` along each axis, ``volume[i, j, k]``
        at ``(x_i, y_j, z_k)``, negative inside.
    bound : float
        Half-width of the grid cube, network units.

    Returns
    -------
    (vertices (V, 3) float64 network units, faces (F, 3) int64 oriented outwards), or None
    when ``volume`` has no zero crossing (no point < 0 or no point > 0).
    """
    try:
        from skimage import measure
    except ImportError as exc:
        raise MissingDependencyError(
            f"marching cubes needs scikit-image ({exc}); install it: pip install "
            "scikit-image (or sdfprep's 'train' extra)") from exc
    vol = np.asarray(volume, dtype=np.float64)
    if vol.ndim != 3 or min(vol.shape) < 2 or len(set(vol.shape)) != 1:
        raise ConfigError(f"volume must be a cubic (R, R, R) grid, got shape {vol.shape}")
    if not (vol.min() < 0.0 < vol.max()):
        return None
    r = vol.shape[0]
    h = 2.0 * bound / (r - 1)
    # scikit-image's default gradient direction orients faces along -grad for a field whose
    # inside is below the level: outwards for an SDF that is negative inside (tested).
    verts, faces, _normals, _values = measure.marching_cubes(
        vol, level=0.0, spacing=(h, h, h), allow_degenerate=False)
    if len(faces) == 0:
        return None
    return (np.asarray(verts, np.float64) - bound,
            np.ascontiguousarray(faces, dtype=np.int64))


def net_to_camera(points_net, *, scale_factor: float, wrist_cam) -> np.ndarray:
    """Network units (wrist frame x S/2) -> camera-frame metres.

    Parameters
    ----------
    points_net : (N, 3) array_like
        Network units.
    scale_factor : float
        ``S``, the dataset scale factor the model was trained with.
    wrist_cam : (3,) array_like
        The wrist (MANO joint 0) in the camera frame, metres (the build's ``wrist_cam``).

    Returns
    -------
    (N, 3) float64
        ``points_net * 2 / S + wrist_cam``, metres, camera frame.
    """
    s = _check_scale(scale_factor)
    w = _check_wrist(wrist_cam)
    return np.asarray(points_net, np.float64) * (2.0 / s) + w


def _check_scale(scale_factor) -> float:
    try:
        s = float(scale_factor)
    except (TypeError, ValueError):
        raise ConfigError(f"scale_factor must be a number, got {scale_factor!r}") from None
    if not (math.isfinite(s) and s > 0):
        raise ConfigError(f"scale_factor must be finite and > 0, got {scale_factor!r}")
    return s


def _check_wrist(wrist_cam) -> np.ndarray:
    w = np.asarray(wrist_cam, dtype=np.float64)
    if w.shape != (3,) or not np.isfinite(w).all():
        raise ConfigError(f"wrist_cam must be a finite (3,) vector (metres), got {w!r}")
    return w


def reconstruct_meshes(sdf_fn: Callable, *, scale_factor: float, wrist_cam,
                       resolution: int = 128, bound: float = 1.0,
                       chunk: int = DEFAULT_CHUNK) -> Reconstruction:
    """Hand and object meshes of one sample from its two SDFs, in camera-frame metres.

    Parameters
    ----------
    sdf_fn : callable
        ``sdf_fn(points) -> (hand_sdf, obj_sdf)``: ``points`` (N, 3) float32 query points in
        network units (``xyz_net = p_wrist_metres * S / 2``, the Dataset's convention,
        without augmentation); the results (N,) array-likes (numpy, or anything
        ``np.asarray`` takes) in the same units, negative inside. Called once per chunk.
    scale_factor : float
        ``S`` the model was trained with (the train build's ``scale_factors.json``).
    wrist_cam : (3,) array_like
        The sample's wrist (MANO joint 0) in the camera frame, metres (the build's
        ``samples/wrist_cam``).
    resolution : int
        Grid points per axis (>= 3); the spacing is ``2 bound / (resolution - 1)`` network
        units = ``4 bound / (S (resolution - 1))`` metres (4.5 mm at 128 and S = 7.02;
        2.7 mm with ``bound`` = 0.6, which still holds every inside point of the build).
    bound : float
        The grid spans ``[-bound, bound]^3`` network units (1.0: DeepSDF's cube; the build's
        inside points all lie within 0.5).
    chunk : int
        Query points per ``sdf_fn`` call (bounds memory).

    Returns
    -------
    Reconstruction
        ``hand`` and ``obj`` :class:`Mesh` (vertices (V, 3) float64 metres, camera frame;
        faces (F, 3) int64, outward) or None without a zero crossing.

    Raises
    ------
    ConfigError
        Invalid parameters or ``sdf_fn`` outputs of the wrong shape.
    MeshError
        ``sdf_fn`` returned NaN or infinite values.
    """
    s = _check_scale(scale_factor)
    w = _check_wrist(wrist_cam)
    resolution, bound, chunk = _check_grid(resolution, bound, chunk)
    grids = evaluate_sdf_grid(sdf_fn, resolution, bound, chunk)
    meshes, open_boundary = {}, {}
    for part, vol in zip(PARTS, grids, strict=True):
        border = np.concatenate([vol[[0, -1]].ravel(), vol[:, [0, -1]].ravel(),
                                 vol[:, :, [0, -1]].ravel()])
        open_boundary[part] = bool((border < 0).any())
        mc = marching_cubes_net(vol, bound)
        if mc is None:
            log.info("%s SDF has no zero crossing on the %d^3 grid: no mesh", part, resolution)
            meshes[part] = None
            continue
        if open_boundary[part]:
            log.warning("%s SDF is negative on the grid boundary (bound %.3g network units): "
                        "the mesh is cut open there", part, bound)
        verts, faces = mc
        meshes[part] = Mesh(net_to_camera(verts, scale_factor=s, wrist_cam=w), faces)
    voxel_m = 2.0 * bound / (resolution - 1) * 2.0 / s
    return Reconstruction(meshes["hand"], meshes["obj"], resolution, bound, voxel_m,
                          open_boundary)


# --------------------------------------------------------------------------- files
def mesh_bytes(mesh: Mesh, fmt: str = "ply") -> bytes:
    """A mesh encoded as binary PLY or as OBJ (trimesh's exporters, vertices as given).

    Raises
    ------
    ConfigError
        Unknown format.
    """
    import trimesh

    if fmt not in MESH_FORMATS:
        raise ConfigError(f"mesh format must be one of {MESH_FORMATS}, got {fmt!r}")
    tm = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False)
    data = tm.export(file_type=fmt)
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)


def write_mesh(path, mesh: Mesh, fmt: str | None = None, fsync: bool = True) -> Path:
    """Write one mesh atomically (temporary file in the same directory, fsync, rename).

    Parameters
    ----------
    path : str or os.PathLike
        The file; its suffix gives the format unless ``fmt`` is given.
    mesh : Mesh
    fmt : {"ply", "obj"}, optional
    """
    path = Path(os.fspath(path))
    fmt = fmt or path.suffix.lstrip(".").lower()
    return atomic_write(path, mesh_bytes(mesh, fmt), fsync=fsync)


def write_reconstruction(out_dir, sample_id: str, reconstruction: Reconstruction,
                         fmt: str = "ply", fsync: bool = True) -> dict:
    """Write a sample's meshes as ``<out_dir>/<sample_id>_{hand,obj}.<fmt>``.

    A mesh that is None (no zero crossing) is not written, and a stale file of that name
    from an earlier run (either format) is removed, so the directory never shows a mesh the
    model did not produce.

    Returns
    -------
    dict
        ``{"hand": Path or None, "obj": Path or None}``.
    """
    out = Path(os.fspath(out_dir))
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for part in PARTS:
        mesh = getattr(reconstruction, part)
        for other in MESH_FORMATS:
            if mesh is None or other != fmt:
                (out / mesh_filename(sample_id, part, other)).unlink(missing_ok=True)
        if mesh is None:
            written[part] = None
            continue
        written[part] = write_mesh(out / mesh_filename(sample_id, part, fmt), mesh, fmt,
                                   fsync=fsync)
    return written


def write_prediction(out_dir, sample_id: str, *, joints_cam=None,
                     object_translation_wrist=None, fsync: bool = True) -> Path:
    """Write ``<out_dir>/<sample_id>_pred.json``: what the model predicts besides the SDFs.

    Parameters
    ----------
    joints_cam : (21, 3) array_like, optional
        Predicted hand joints, metres, camera axes (the datasets' joint order, 0 = wrist).
        Hje uses only their positions relative to joint 0, so any origin works; reconstruct
        passes wrist-frame predictions plus the build's ``wrist_cam``.
    object_translation_wrist : (3,) array_like, optional
        Predicted object centroid minus the wrist, metres, camera axes (the Dataset's
        ``object_translation_wrist`` target).

    Raises
    ------
    ConfigError
        Wrong shapes or non-finite values.
    """
    payload = {"sample_id": checked_sample_id(sample_id, "prediction file"),
               "units": "m", "axes": "camera (OpenCV)"}
    if joints_cam is not None:
        payload["joints_cam"] = _checked_array(joints_cam, (21, 3), "joints_cam").tolist()
    if object_translation_wrist is not None:
        payload["object_translation_wrist"] = _checked_array(
            object_translation_wrist, (3,), "object_translation_wrist").tolist()
    out = Path(os.fspath(out_dir))
    out.mkdir(parents=True, exist_ok=True)
    return atomic_write_json(out / prediction_filename(sample_id), payload, fsync=fsync,
                             indent=1)


def _checked_array(value, shape: tuple, name: str, where: str = "") -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise (DatasetError if where else ConfigError)(
            f"{where}{name} is not numeric ({exc})") from exc
    if a.shape != shape or not np.isfinite(a).all():
        raise (DatasetError if where else ConfigError)(
            f"{where}{name} must be a finite {shape} array, got shape {a.shape}")
    return a


def read_prediction(directory, sample_id: str) -> dict:
    """Read ``<directory>/<sample_id>_pred.json`` (see :func:`write_prediction`).

    Returns
    -------
    dict
        ``joints_cam`` (21, 3) float64 and/or ``object_translation_wrist`` (3,) float64,
        metres; empty when the file does not exist.

    Raises
    ------
    DatasetError
        An unreadable file, or a value of the wrong shape or not finite (naming the file).
    """
    path = Path(directory) / prediction_filename(sample_id)
    if not path.exists() and not path.is_symlink():
        return {}
    # bounded: at most PREDICTION_MAX_BYTES, nested at most 4 deep (the joints' list of
    # lists), UTF-8, no duplicate keys, no NaN (sdfprep writes only finite values)
    d = read_json(path, "prediction file", limit=PREDICTION_MAX_BYTES, max_depth=4,
                  constants=False)
    if not isinstance(d, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    out = {}
    for name, shape in (("joints_cam", (21, 3)), ("object_translation_wrist", (3,))):
        if d.get(name) is not None:
            out[name] = _checked_array(d[name], shape, name, where=f"{path}: ")
    return out


def reconstruct_run(run_dir, build_dir, out_dir, *, resolution: int = 128, bound: float = 1.0,
                    fmt: str = "ply", limit: int | None = None, sample_ids=None,
                    device: str = "cpu", checkpoint: str = "latest", progress=None) -> dict:
    """Meshes (and predicted joints / object translation) of a trained run on a build.

    For every kept sample of ``build_dir`` (a test split): the run's model
    (:func:`sdfprep.train.load_run`) encodes the sample's embedded image without
    augmentation, both SDFs are evaluated on the grid and meshed
    (:func:`reconstruct_meshes`), with the run's scale factor (its train build's) and the
    build's stored ``wrist_cam`` mapping them back to camera-frame metres. Written per sample:
    ``<id>_hand.<fmt>``, ``<id>_obj.<fmt>`` (what has a zero crossing) and ``<id>_pred.json``
    (``joints_cam``: predicted joints, wrist frame plus the stored wrist;
    ``object_translation_wrist``), which ``sdfprep evaluate`` reads.

    Parameters
    ----------
    run_dir, build_dir, out_dir : path
    resolution, bound : grid of :func:`reconstruct_meshes`
    fmt : {"ply", "obj"}
    limit : int, optional
        Only the first ``limit`` kept samples.
    sample_ids : sequence of str, optional
        Only these samples (in the build's order).
    device, checkpoint : see :func:`sdfprep.train.load_run`

    Returns
    -------
    dict
        ``samples`` (written), ``hand_meshes``, ``object_meshes`` (counts), ``out_dir``,
        ``scale_factor``.
    """
    from .dataset import HandObjectSDFDataset
    from .trainer import load_run

    model, cfg = load_run(run_dir, device=device, checkpoint=checkpoint)
    ds = HandObjectSDFDataset(build_dir, scale_factor=model.scale_factor, augment=False,
                              image=True)
    order = list(range(len(ds)))
    if sample_ids is not None:
        wanted = set(sample_ids)
        order = [i for i in order if ds.sample_ids[i] in wanted]
    if limit is not None:
        order = order[:limit]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hands = objs = 0
    for done, i in enumerate(order, 1):
        item = ds[i]
        sid = item["sample_id"]
        field = model.sdf_field(item)

        def sdf_fn(points, field=field):
            hand, obj = field(points)
            return hand, (obj if obj is not None else np.ones_like(hand))

        wrist = item["wrist_cam"].numpy().astype(np.float64)
        rec = reconstruct_meshes(sdf_fn, scale_factor=model.scale_factor, wrist_cam=wrist,
                                 resolution=resolution, bound=bound)
        write_reconstruction(out, sid, rec, fmt)
        hands += rec.hand is not None
        objs += rec.obj is not None
        t = field.object_translation_wrist
        write_prediction(out, sid, joints_cam=field.joints_wrist[0].astype(np.float64) + wrist,
                         object_translation_wrist=None if t is None else t[0])
        if progress is not None:
            progress(done, len(order))
    log.info("reconstructed %d samples of %s into %s (%d hand, %d object meshes)",
             len(order), build_dir, out, hands, objs)
    return {"samples": len(order), "hand_meshes": hands, "object_meshes": objs,
            "out_dir": str(out), "scale_factor": model.scale_factor}
