"""Export a build to the layouts existing training code reads (AlignSDF / Grasping Field,
gSDF's LMDB packing). numpy + h5py (+ lmdb for ``gsdf-lmdb``); no torch.

AlignSDF layout (``export_alignsdf``), one file per kept sample, ``<id>`` the dataset id::

    TO/sdf_hand/<id>.npz   pos (Np,4) f4, neg (Nn,4) f4, pos_other (Np,1) f4, neg_other (Nn,1) f4,
                           lab_pos (Np,4) i4, lab_neg, lab_pos_other, lab_neg_other (.,4) i4
    TO/sdf_obj/<id>.npz    same keys, own mesh = the object
    TO/norm/<id>.npz       offset (3,) f4 = -centre (camera frame), scale (1,) f4 = 1 / radius
    TO/meta/<id>.pkl       coords_3d, obj_corners_3d, obj_rest_corners_3d, hand_pose,
                           affine_transform, side (+ cam_intr for DexYCB)
    TO/rgb/<id>.jpg        the embedded image, byte for byte
    TO/splits/...          split files (see :func:`export_alignsdf`)

Conventions (the reference's: the npz layout of AlignSDF's sampler and its loader, `utils/data.py`,
`utils/sdf_utils.py` of zerchen/AlignSDF): point coordinates are in the
per-sample normalised frame ``x_norm = (x_cam + offset) * scale`` with ``x_cam = p_wrist +
wrist_cam`` (metres) and ``centre = norm_centre + wrist_cam``, ``radius = norm_radius`` (the
joint normalisation the build sampled in, 1.03 buffer included), so the reference loader's
``xyz / scale - offset`` lands back on camera-frame metres; SDFs are ``sdf_m * scale``.
``pos`` / ``neg`` are the shard's positive / negative blocks of the file's own mesh (block
order, i.e. pre-shuffled). Labels are the face2label columns [coarse, fine, contact, seal] of
the nearest hand triangle, with contact = 0 (sdfprep has no contact-region table) and seal = 1
for the wrist-cap triangles (index >= 1538), as the reference's sealed rows.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import re
from pathlib import Path

import numpy as np

from ._files import Target, atomic_open, atomic_write, is_empty_dir, plain_name
from ._optional import require
from .errors import ConfigError, DatasetError
from .geometry.mesh import rotation_and_scale
from .store import ShardReader, resolve_source

log = logging.getLogger(__name__)

#: Blender camera frame <-> OpenCV camera frame (ObMan's ``cam_extr``, its own inverse).
OBMAN_CAM_EXTR = np.diag([1.0, -1.0, -1.0])
#: First triangle of the wrist cap in sdfprep's closed MANO mesh (the reference's seal rows).
SEAL_FIRST_TRIANGLE = 1538
FORMATS = ("alignsdf", "gsdf-lmdb", "gsdf")
#: Rows of one sample in gSDF/AlignSDF's SDF LMDB values (zero-padded).
LMDB_ROWS = 20000


def cam_extr(dataset: str) -> np.ndarray:
    """(3, 3) rotation the reference loader applies to ``coords_3d`` (ObMan: diag(1,-1,-1))."""
    return OBMAN_CAM_EXTR if dataset == "obman" else np.eye(3)


#: Sample ids become file names (``sdf_hand/<id>.npz``) and LMDB keys: ObMan and DexYCB ids
#: are 8 digits. Anything else in a manifest or shard (``../../x``, an absolute path) is
#: refused before a byte is written.
SAMPLE_ID_PATTERN = re.compile(r"[0-9]{8}")


def checked_sample_id(sid, where: str) -> str:
    """``sid`` if it is an 8-digit id, which is also a plain name
    (:func:`sdfprep._files.plain_name`, the check every name from a record passes), else a
    DatasetError naming ``where``."""
    if not isinstance(sid, str) or SAMPLE_ID_PATTERN.fullmatch(sid) is None:
        shown = repr(sid)[:80]
        raise DatasetError(f"{where}: sample id {shown} is not an 8-digit id; refusing to use "
                           "it as a file name")
    return plain_name(sid, f"{where}: sample id")


def checked_names(index, source) -> None:
    """The build's dataset and split names, which become export file names
    (``splits/<dataset>_<split>_<n>.json``), checked to be plain names before anything is
    written; a DatasetError naming the file they came from (the manifest, or a shard)."""
    src = Path(os.fspath(source))
    where = src / "manifest.json" if src.is_dir() else (
        index.shard_paths[0] if index.shard_paths else src)
    plain_name(index.dataset, f"{where}: field 'dataset'")
    plain_name(index.split, f"{where}: field 'split'")


def _check_target(to: Path, overwrite: bool) -> None:
    """Refuse a non-empty export directory unless ``overwrite`` (two exports would mix)."""
    try:
        empty = is_empty_dir(to)
    except NotADirectoryError:
        raise ConfigError(f"export target {to} exists and is not a directory") from None
    if not empty:
        if not overwrite:
            raise ConfigError(
                f"export target {to} is not empty: exporting into it would mix two exports; "
                "give a new or empty directory, or --overwrite (overwrite=True) to write "
                "into it anyway")
        log.warning("exporting into the non-empty %s (overwrite): files of the same names "
                    "are replaced, others stay", to)


# Export files are not fsynced one by one (100k samples, 5 files each): an export cut by a
# crash is rerun; each file is still whole or absent, under its final name or not at all.
def _atomic_write(path: Path, data: bytes) -> None:
    """``data`` to ``path`` (from :meth:`Target.path`: its folders checked) under a unique
    temporary name, renamed; a link at either name is never followed."""
    atomic_write(path, data, fsync=False)


def _save_npz(path: Path, **arrays) -> None:
    """``np.savez`` (uncompressed, as the reference's cnpy files) written as
    :func:`_atomic_write`."""
    with atomic_open(path, "wb", fsync=False) as fh:
        np.savez(fh, **arrays)


def box_of(lo, hi) -> np.ndarray:
    """(9, 3) float64: the centre of the axis-aligned box ``[lo, hi]`` ((3,) each) then its
    8 corners, x slowest, z fastest (the AlignSDF export's ``obj_*corners_3d`` rows)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    return np.vstack([(lo + hi) / 2.0, corners])


#: What a build made before ``samples/object_rest_box`` existed is told.
REBUILD_FOR_BOXES = (
    "built before sdfprep stored the object's box (samples/object_rest_box), so the "
    "exported object boxes would not be the mesh's: rebuild it (the same build command "
    "with --overwrite), or export with --shapenet-root (ObMan) / --dexycb-root (DexYCB) "
    "to read the object models")


def check_object_boxes(index, n: int, object_vertices=None, object_models=None) -> None:
    """Before anything is written: every shard of the first ``n`` samples of ``index`` stores
    the object boxes, or they can be computed (``object_vertices`` / ``object_models``);
    else a DatasetError naming the shard, with :data:`REBUILD_FOR_BOXES`."""
    if object_vertices is not None or object_models is not None:
        return
    reader = ShardReader(index.shard_paths)
    try:
        for k in sorted({int(index.shard[i]) for i in range(n)}):
            if "object_rest_box" not in reader.file(k)["samples"]:
                raise DatasetError(f"{index.shard_paths[k]}: {REBUILD_FOR_BOXES}")
    finally:
        reader.close()


class _Sample:
    """Everything one kept sample exports, computed from its shard rows (float64)."""

    def __init__(self, reader: ShardReader, k: int, row: int, dataset: str,
                 object_vertices=None, sample_id: str = "", object_models=None):
        m = reader.meta(k)
        pts, lab, tri, self.bounds = reader.sample_blocks(k, row, labels=True, triangles=True)
        self.points = pts.astype(np.float64)
        labels4 = np.zeros((len(pts), 4), np.int32)
        labels4[:, 0] = lab[:, 0]
        labels4[:, 1] = lab[:, 1]
        labels4[:, 3] = tri >= SEAL_FIRST_TRIANGLE
        self.labels4 = labels4
        self.wrist = m["wrist_cam"][row].astype(np.float64)
        centre = m["norm_centre"][row].astype(np.float64) + self.wrist
        radius = float(m["norm_radius"][row])
        self.offset = (-centre).astype(np.float32)
        self.scale = np.array([1.0 / radius], np.float32)
        # the normalised frame exactly as stored (float32 offset and scale)
        self.xyz_norm = ((self.points[:, :3] + self.wrist + self.offset.astype(np.float64))
                         * float(self.scale[0])).astype(np.float32)
        self.sdf_norm = (self.points[:, 3:] * float(self.scale[0])).astype(np.float32)
        E = cam_extr(dataset)
        self.joints_cam = m["joints_cam"][row].astype(np.float64)
        self.coords_3d = self.joints_cam @ E.T
        T = m["object_transform"][row].astype(np.float64)
        self.object_transform = T
        self.rotation = Ro = rotation_and_scale(T)[0]
        if object_vertices is not None:
            v_cam = np.asarray(object_vertices(sample_id, reader.meta_json(k, row)),
                               np.float64)
            rest = (v_cam - T[:3, 3]) @ Ro  # rotation undone, scale kept (Ro^T (x - t))
            self.rest_lo, self.rest_hi = rest.min(axis=0), rest.max(axis=0)
        elif "object_rest_box" in m:
            self.rest_lo, self.rest_hi = m["object_rest_box"][row].astype(np.float64)
        else:  # a build without stored boxes: the models (check_object_boxes allowed it)
            model_id = m["object_model_id"][row].decode()
            v_rest = np.asarray(object_models(model_id)[0], np.float64)
            v_cam = v_rest @ T[:3, :3].T + T[:3, 3]
            rest = (v_cam - T[:3, 3]) @ Ro
            self.rest_lo, self.rest_hi = rest.min(axis=0), rest.max(axis=0)
        rest_box = box_of(self.rest_lo, self.rest_hi)
        self.obj_rest_corners_3d = rest_box
        self.obj_corners_3d = (rest_box @ Ro.T + T[:3, 3]) @ E.T
        E4 = np.eye(4)
        E4[:3, :3] = E
        self.affine_transform = E4 @ T
        self.hand_pose = m["mano_pose"][row][3:48].astype(np.float64)
        self.side = m["hand_side"][row].decode()
        self.cam_intr = m["camera_intrinsics"][row].astype(np.float64)

    def block(self, j: int) -> slice:
        return slice(int(self.bounds[j]), int(self.bounds[j + 1]))

    def npz(self, mesh: str) -> dict:
        """The arrays of ``sdf_hand`` (mesh="hand") or ``sdf_obj`` (mesh="obj")."""
        own, other, b0 = (0, 1, 0) if mesh == "hand" else (1, 0, 2)
        out = {}
        for name, j in (("pos", b0), ("neg", b0 + 1)):
            s = self.block(j)
            out[name] = np.concatenate([self.xyz_norm[s], self.sdf_norm[s, own:own + 1]], axis=1)
            out[f"{name}_other"] = np.ascontiguousarray(self.sdf_norm[s, other:other + 1])
            hand_labels = self.labels4[s]
            zeros = np.zeros_like(hand_labels)
            out[f"lab_{name}"] = hand_labels if mesh == "hand" else zeros
            out[f"lab_{name}_other"] = zeros if mesh == "hand" else hand_labels
        return out

    def meta(self, dataset: str) -> dict:
        d = {"coords_3d": self.coords_3d.astype(np.float32),
             "obj_corners_3d": self.obj_corners_3d.astype(np.float32),
             "obj_rest_corners_3d": self.obj_rest_corners_3d.astype(np.float32),
             "hand_pose": self.hand_pose.astype(np.float32),
             "affine_transform": self.affine_transform.astype(np.float32),
             "side": self.side}
        if dataset != "obman":
            d["cam_intr"] = self.cam_intr.astype(np.float32)
        return d


def _write_splits(target: Target, dataset: str, split: str, ids: list,
                  rgb_prefix: str) -> dict:
    d = target.dir("splits")
    files = {
        # AlignSDF experiments/splits/<ds>_<n>k.json: {"<dataset>": {}, "<split>": [ids]}
        "alignsdf": d / f"{dataset}_{split}_{len(ids)}.json",
        # gSDF splits/*.json: a plain list of ids
        "gsdf": d / f"{split}_{len(ids)}.json",
        # AlignSDF input/<ds>.json (test lists): {"filenames": [".../rgb/<id>.jpg"]}
        "filenames": d / f"{dataset}_{split}_filenames.json",
    }
    _atomic_write(files["alignsdf"], json.dumps({dataset: {}, split: ids}).encode())
    _atomic_write(files["gsdf"], json.dumps(ids).encode())
    prefix = rgb_prefix.rstrip("/")
    _atomic_write(files["filenames"], json.dumps(
        {"filenames": [f"{prefix}/{i}.jpg" for i in ids]}).encode())
    return {k: str(v) for k, v in files.items()}


def export_alignsdf(out_dir, to_dir, *, images: bool = True, object_vertices=None,
                    rgb_prefix: str | None = None, limit: int | None = None,
                    progress=None, overwrite: bool = False, object_models=None) -> dict:
    """Write a build in AlignSDF's per-sample layout (``sdf_hand``, ``sdf_obj``, ``norm``,
    ``meta``, ``rgb``, split files).

    Parameters
    ----------
    out_dir : path
        A build output directory (or shard file(s); see :func:`resolve_source`).
    to_dir : path
        The reference's ``data/<dataset>/<split>`` folder: new or empty (ConfigError
        otherwise), unless ``overwrite``.
    images : bool
        Write ``rgb/<id>.jpg`` from the embedded JPEGs (a build with ``--no-images`` has none).
    object_vertices : callable, optional
        ``f(sample_id, meta_json_dict) -> (V, 3)`` posed object vertices in the camera frame
        (metres) to take the object boxes from. Default: the box the build stored
        (``samples/object_rest_box``: every vertex of the posed object mesh).
    rgb_prefix : str, optional
        Prefix of the paths in the ``filenames`` list; default ``data/<dataset>/<split>/rgb``.
    limit : int, optional
        Export only the first ``limit`` kept samples.
    progress : callable, optional
        Called as ``progress(done, total)`` after each sample.
    overwrite : bool
        Write into a non-empty ``to_dir``: files of the same names are replaced, other files
        stay (so two exports may mix).
    object_models : callable, optional
        ``f(object_model_id) -> (vertices (V, 3) model frame, faces (F, 3))``
        (:class:`sdfprep.export_models.ObjectModels`): the boxes of a build made before the
        boxes were stored, from the models posed with the stored transform.

    Returns
    -------
    dict
        ``samples`` (count), ``to_dir``, ``splits`` (file paths), ``dataset``, ``split``.

    Raises
    ------
    DatasetError
        Before anything is written: a sample id that is not 8 digits; a shard without
        stored object boxes, unless ``object_vertices`` or ``object_models`` is given.

    Notes
    -----
    ``meta/<id>.pkl``: ``coords_3d`` (21, 3) f4 joints in the frame the reference loader
    expects (ObMan: the raw Blender frame ``joints_cam @ cam_extr``, since the loader applies
    ``cam_extr`` to it; DexYCB: camera frame); ``obj_corners_3d`` (9, 3) centre + 8 corners of
    the object's oriented box, same frame; ``obj_rest_corners_3d`` (9, 3) the box in the object
    frame with scale but without rotation/translation; ``hand_pose`` (45,) the 15 joint
    rotations (absolute, mean included); ``affine_transform`` (4, 4) model -> coords_3d frame
    (ObMan: as in its meta); ``cam_intr`` (3, 3) (DexYCB only; AlignSDF hard-codes ObMan's).
    """
    index = resolve_source(out_dir)
    n = len(index) if limit is None else min(limit, len(index))
    checked_names(index, out_dir)
    for i in range(n):  # every id checked before anything is written
        checked_sample_id(index.sample_id[i], index.shard_paths[int(index.shard[i])])
    check_object_boxes(index, n, object_vertices, object_models)
    to = Path(to_dir)
    _check_target(to, overwrite)
    target = Target(to)
    for d in ("sdf_hand", "sdf_obj", "norm", "meta") + (("rgb",) if images else ()):
        target.dir(d)
    reader = ShardReader(index.shard_paths)
    ids = []
    try:
        for i in range(n):
            sid = index.sample_id[i]
            k, row = int(index.shard[i]), int(index.row[i])
            s = _Sample(reader, k, row, index.dataset, object_vertices, sid, object_models)
            _save_npz(target.path(f"sdf_hand/{sid}.npz"), **s.npz("hand"))
            _save_npz(target.path(f"sdf_obj/{sid}.npz"), **s.npz("obj"))
            _save_npz(target.path(f"norm/{sid}.npz"), offset=s.offset, scale=s.scale)
            _atomic_write(target.path(f"meta/{sid}.pkl"),
                          pickle.dumps(s.meta(index.dataset), protocol=3))
            if images:
                jpg = reader.payload(k, "images", row)
                if not jpg:
                    raise DatasetError(f"{index.shard_paths[k]}: sample {sid} has no embedded "
                                       "image (built with --no-images?); export with "
                                       "images=False")
                _atomic_write(target.path(f"rgb/{sid}.jpg"), jpg)
            ids.append(sid)
            if progress is not None:
                progress(i + 1, n)
    finally:
        reader.close()
    prefix = rgb_prefix or f"data/{index.dataset}/{index.split}/rgb"
    splits = _write_splits(target, index.dataset, index.split, ids, prefix)
    log.info("exported %d samples of %s %s to %s (AlignSDF layout)", len(ids), index.dataset,
             index.split, to)
    return {"samples": len(ids), "to_dir": str(to), "splits": splits,
            "dataset": index.dataset, "split": index.split}


def _lmdb_sdf(s: _Sample, mesh: str) -> tuple[np.ndarray, int, int]:
    a = s.npz(mesh)
    rows = []
    for name in ("pos", "neg"):
        xyz, own, other = a[name][:, :3], a[name][:, 3:4], a[f"{name}_other"]
        lab = (a[f"lab_{name}"] if mesh == "hand" else a[f"lab_{name}_other"])[:, :1]
        hand_sdf, obj_sdf = (own, other) if mesh == "hand" else (other, own)
        rows.append(np.concatenate([xyz, hand_sdf, obj_sdf, lab.astype(np.float32)], axis=1))
    v = np.concatenate(rows).astype(np.float32)
    if len(v) > LMDB_ROWS:
        raise DatasetError(f"{len(v)} rows exceed the LMDB value's {LMDB_ROWS}")
    out = np.zeros((LMDB_ROWS, 6), np.float32)
    out[:len(v)] = v
    return out, len(a["pos"]), len(a["neg"])


def export_gsdf_lmdb(out_dir, to_dir, *, limit: int | None = None, object_vertices=None,
                     map_size: int = 1 << 40, overwrite: bool = False,
                     object_models=None) -> dict:
    """Write gSDF/AlignSDF's LMDB packing (AlignSDF ``tools/create_lmdb.py``): ``sdf_hand.lmdb``,
    ``sdf_obj.lmdb`` (float32 (20000, 6) per id: rows pos then neg, zero-padded; hand:
    [x, y, z, sdf_hand, sdf_obj, coarse label], object: [x, y, z, sdf_hand, sdf_obj, hand
    coarse label]), ``norm.lmdb`` (float32 (4,) offset + scale), ``meta.lmdb`` (float32
    (61, 3)), ``rgb.lmdb`` (decoded BGR uint8 pixels, as ``cv2.imread``), each with a
    ``meta_info.json``. Needs the ``lmdb`` package. ``to_dir`` must be new or empty
    (ConfigError otherwise) unless ``overwrite``. The object boxes, ``object_vertices`` and
    ``object_models`` as in :func:`export_alignsdf`."""
    lmdb = require("lmdb")
    index = resolve_source(out_dir)
    n = len(index) if limit is None else min(limit, len(index))
    for i in range(n):  # ids become LMDB keys and split-file entries: checked first
        checked_sample_id(index.sample_id[i], index.shard_paths[int(index.shard[i])])
    check_object_boxes(index, n, object_vertices, object_models)
    to = Path(to_dir)
    _check_target(to, overwrite)
    target = Target(to)
    names = ("sdf_hand", "sdf_obj", "norm", "meta", "rgb")
    # checked, then opened right away: data.mdb / lock.mdb are never links
    dirs = {nm: target.lmdb_dir(f"{nm}.lmdb") for nm in names}
    envs = {nm: lmdb.open(str(d), map_size=map_size) for nm, d in dirs.items()}
    info = {nm: {"name": f"{nm}.lmdb", "keys": []} for nm in names}
    for nm in ("sdf_hand", "sdf_obj"):
        info[nm].update(pos_num=[], neg_num=[], dim=6)
    reader = ShardReader(index.shard_paths)
    try:
        from ._images import decode_image

        for i in range(n):
            sid = index.sample_id[i]
            k, row = int(index.shard[i]), int(index.row[i])
            s = _Sample(reader, k, row, index.dataset, object_vertices, sid, object_models)
            vals = {}
            for nm, mesh in (("sdf_hand", "hand"), ("sdf_obj", "obj")):
                v, npos, nneg = _lmdb_sdf(s, mesh)
                vals[nm] = v
                info[nm]["pos_num"].append(npos)
                info[nm]["neg_num"].append(nneg)
            vals["norm"] = np.concatenate([s.offset, s.scale]).astype(np.float32)
            m = s.meta(index.dataset)
            K = s.cam_intr if index.dataset != "obman" else np.array(
                [[480.0, 0, 128], [0, 480.0, 128], [0, 0, 1]])
            vals["meta"] = np.concatenate([
                m["coords_3d"], m["obj_corners_3d"], m["obj_rest_corners_3d"],
                m["hand_pose"].reshape(15, 3), m["affine_transform"][:3, :].reshape(4, 3),
                K]).astype(np.float32)
            jpg = reader.payload(k, "images", row)
            if jpg:
                im = decode_image(jpg, f"{index.shard_paths[k]}: sample {sid}",
                                  what="embedded image")
                vals["rgb"] = np.ascontiguousarray(np.asarray(im)[:, :, ::-1])
                info["rgb"]["shape"] = list(vals["rgb"].shape)
            for nm, v in vals.items():
                with envs[nm].begin(write=True) as txn:
                    txn.put(sid.encode("ascii"), v.tobytes())
                info[nm]["keys"].append(sid)
    finally:
        reader.close()
        for e in envs.values():
            e.close()
    for nm in names:
        _atomic_write(target.path(f"{nm}.lmdb/meta_info.json"), json.dumps(info[nm]).encode())
    return {"samples": n, "to_dir": str(to), "dataset": index.dataset, "split": index.split}


def export(out_dir, to_dir, format: str = "alignsdf", *, overwrite: bool = False,
           scale_from=None, **kwargs) -> dict:
    """Export a build: ``format`` = ``"alignsdf"`` (:func:`export_alignsdf`) or
    ``"gsdf-lmdb"`` (:func:`export_gsdf_lmdb`, needs ``lmdb``) or ``"gsdf"``
    (:func:`sdfprep.export_gsdf.export_gsdf`: gSDF's own dataset folder, annotation file
    included). A non-empty ``to_dir`` is refused (ConfigError) unless ``overwrite``.

    Also writes ``TO/sdfprep_scale_factor.json``: the dataset scale factor to train or
    evaluate this export with (the value for the reference's ``SdfScaleFactor``): this
    build's own, or with ``scale_from`` the one of that build (a test split takes its train
    split's).

    ``shapenet_root`` / ``dexycb_root`` (keywords): for ``alignsdf`` and ``gsdf-lmdb`` the
    object models (:class:`sdfprep.export_models.ObjectModels`) a build made before the
    object boxes were stored needs; ``gsdf`` takes them itself (its evaluation meshes).
    """
    from .store import scale_factor_of

    if format not in FORMATS:
        raise ConfigError(f"export format must be one of {FORMATS}, got {format!r}")
    if format != "gsdf":
        roots = {k: kwargs.pop(k) for k in ("shapenet_root", "dexycb_root") if k in kwargs}
        if any(v is not None for v in roots.values()) and kwargs.get("object_models") is None:
            from .export_models import ObjectModels

            kwargs["object_models"] = ObjectModels(**roots)
    source = scale_from if scale_from is not None else out_dir
    factor = scale_factor_of(source) if Path(source).is_dir() else None
    if format == "alignsdf":
        result = export_alignsdf(out_dir, to_dir, overwrite=overwrite, **kwargs)
    elif format == "gsdf":
        from .export_gsdf import export_gsdf

        result = export_gsdf(out_dir, to_dir, overwrite=overwrite, **kwargs)
    else:
        result = export_gsdf_lmdb(out_dir, to_dir, overwrite=overwrite, **kwargs)
    if factor is not None:
        _atomic_write(Target(to_dir).path("sdfprep_scale_factor.json"), json.dumps(
            {"scale_factor": factor, "from_build": str(source),
             "note": "the dataset scale factor (the reference's SdfScaleFactor) of the build "
                     "named in from_build"}, indent=1).encode())
        result["scale_factor"] = factor
    return result
