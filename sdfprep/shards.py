"""Sharded HDF5 storage of SDF samples: the writer used by builds and a minimal reader.

The schema is documented in ``docs/format.md``; a shard is readable with h5py alone.
In short, per shard file:

* root attributes: ``format="sdfprep-shard"``, ``format_version``, ``sdfprep_version``,
  ``dataset``, ``split``, ``shard_index``, ``config_json``, ``config_hash``, ``units``,
  ``frame``, ``sign_convention``, column names, ``n_samples``, ``content_sha256``;
* ``points`` (P, 5) float32 (or float16): x, y, z (wrist frame, metres), sdf_hand, sdf_obj
  (metres, negative inside), by default rounded to 1e-6 m (HDF5 scale-offset filter);
  ``hand_triangle`` (P,) int16: nearest hand triangle; ``point_labels`` (P, 3) uint8: coarse
  part, fine part (of that triangle), noise level;
* ``point_offsets`` (n, 5) int64: row where each sample's blocks hand_pos, hand_neg,
  obj_pos, obj_neg start, and where the sample ends. Rows inside a block are pre-shuffled,
  so any contiguous window of a block is a uniform random draw from it;
* ``samples/<field>`` (n, ...): per-sample metadata (ids, joints, MANO, object pose, camera,
  normalisation, filters' measurements, timings);
* ``images`` (bytes) + ``images_offsets`` (n + 1) and ``meta_json`` + ``meta_json_offsets``:
  variable-size payloads as flat byte arrays with offsets (no vlen types).

Files are written to a temporary name, flushed, fsynced and renamed: a shard file that exists
under its final name is complete (builds stage each shard under a unique
``<name>.tmp-<pid>-<random>``, so two workers never write the same file).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from . import __version__
from ._optional import require
from .errors import DatasetError
from .tolerances import SIGN_CONVENTION

SHARD_FORMAT = "sdfprep-shard"
FRAME = ("wrist: origin at MANO joint 0 (the wrist), axes of the camera "
         "(OpenCV: x right, y down, z forward)")
POINT_COLUMNS = ("x", "y", "z", "sdf_hand", "sdf_obj")
LABEL_COLUMNS = ("part_coarse", "part_fine", "noise_level")
BLOCKS = ("hand_pos", "hand_neg", "obj_pos", "obj_neg")

#: Per-sample fields: name -> (shape after the sample axis, dtype).
SAMPLE_FIELDS = {
    "joints_cam": ((21, 3), "f4"),
    "joints_wrist": ((21, 3), "f4"),
    "wrist_cam": ((3,), "f8"),
    "mano_pose": ((48,), "f4"),
    "mano_betas": ((10,), "f4"),
    "mano_fit_error": ((), "f4"),
    "object_centroid_cam": ((3,), "f8"),
    "object_translation_wrist": ((3,), "f4"),
    "object_rotation": ((3, 3), "f4"),
    "object_scale": ((), "f4"),
    "object_transform": ((4, 4), "f8"),
    "camera_intrinsics": ((3, 3), "f4"),
    "norm_centre": ((3,), "f8"),
    "norm_radius": ((), "f8"),
    "inside_radius": ((), "f8"),
    "mesh_radius": ((), "f8"),
    "double_sided_object": ((3,), "f4"),
    "double_sided_hand": ((3,), "f4"),
    "contact": ((5,), "f8"),
    "exact_winding_points": ((), "i4"),
    "seconds": ((), "f4"),
    "seed": ((), "u8"),
    "sample_id": ((), "S32"),
    "object_model_id": ((), "S96"),
    "image_path": ((), "S160"),
    "hand_side": ((), "S8"),
    "sign_method": ((2,), "S16"),
}

POINT_CHUNK_ROWS = 256


def file_sha256(path: str | os.PathLike, block: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(block)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


class ShardWriter:
    """Append samples to one shard file; :meth:`close` makes it final (atomic rename).

    Parameters
    ----------
    path : path
        Final file name (``shard-00000.h5``); data go to ``path + ".tmp"`` until closed.
    attrs : dict
        Root attributes to add (dataset, split, shard_index, config_json, config_hash).
    precision : {"1um", "float32", "float16"}
        Storage of points and SDFs: float32 rounded to 1 um (scale-offset filter, default),
        lossless float32, or float16.
    compression : {"gzip", "lzf", "none"}, compression_level : int
    """

    def __init__(self, path, attrs: dict, precision: str = "1um", compression: str = "gzip",
                 compression_level: int = 4):
        h5py = require("h5py")
        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self.tmp.unlink(missing_ok=True)
        self.file = h5py.File(self.tmp, "w", libver="latest")
        self.n = 0
        self.rows = 0
        self._hash = hashlib.sha256()
        self._images = 0
        self._json = 0
        comp = {} if compression == "none" else (
            {"compression": "gzip", "compression_opts": compression_level, "shuffle": True}
            if compression == "gzip" else {"compression": "lzf", "shuffle": True})
        f = self.file
        f.attrs.update({
            "format": SHARD_FORMAT, "format_version": 1, "sdfprep_version": __version__,
            "units": "metres", "frame": FRAME, "sign_convention": SIGN_CONVENTION,
            "point_columns": ",".join(POINT_COLUMNS), "label_columns": ",".join(LABEL_COLUMNS),
            "blocks": ",".join(BLOCKS), "point_precision": precision,
        })
        f.attrs.update(attrs)
        pdt = "f2" if precision == "float16" else "f4"
        # At 1 um the scale-offset filter already packs each chunk to its minimal bit width;
        # gzip on top saves nothing (measured) and halves read speed, so it is left out.
        point_filters = {"scaleoffset": 6} if precision == "1um" else comp
        f.create_dataset("points", (0, 5), pdt, maxshape=(None, 5),
                         chunks=(POINT_CHUNK_ROWS, 5), **point_filters)
        f.create_dataset("hand_triangle", (0,), "i2", maxshape=(None,),
                         chunks=(POINT_CHUNK_ROWS,), **comp)
        f.create_dataset("point_labels", (0, 3), "u1", maxshape=(None, 3),
                         chunks=(POINT_CHUNK_ROWS, 3), **comp)
        f.create_dataset("point_offsets", (0, 5), "i8", maxshape=(None, 5), chunks=(256, 5))
        g = f.create_group("samples")
        for name, (shape, dt) in SAMPLE_FIELDS.items():
            g.create_dataset(name, (0,) + shape, dt, maxshape=(None,) + shape,
                             chunks=(64,) + shape)
        for name in ("images", "meta_json"):
            f.create_dataset(name, (0,), "u1", maxshape=(None,), chunks=(1 << 16,))
            f.create_dataset(f"{name}_offsets", (1,), "i8", maxshape=(None,), chunks=(256,),
                             data=np.zeros(1, np.int64))

    def _append(self, name: str, value: np.ndarray):
        ds = self.file[name]
        n = ds.shape[0]
        ds.resize(n + len(value), axis=0)
        ds[n:] = value
        return n

    def add(self, outcome) -> int:
        """Append one kept :class:`~sdfprep.build.process.SampleOutcome`; returns its row."""
        a, m = outcome.arrays, outcome.meta
        points = np.asarray(a["points"], self.file["points"].dtype)
        tri = np.asarray(a["hand_triangle"], np.int16)
        labels = np.asarray(a["point_labels"], np.uint8)
        sizes = np.asarray(m["block_sizes"], np.int64)
        starts = self.rows + np.concatenate([[0], np.cumsum(sizes)])
        self._append("points", points)
        self._append("hand_triangle", tri)
        self._append("point_labels", labels)
        self._append("point_offsets", starts[None, :])
        for arr in (points, tri, labels, starts):
            self._hash.update(np.ascontiguousarray(arr).tobytes())
        self.rows += len(points)
        values = dict(m)
        values["sample_id"] = outcome.sample_id
        values["seconds"] = outcome.seconds
        for name, (shape, dt) in SAMPLE_FIELDS.items():
            v = values[name]
            if dt.startswith("S"):
                v = np.asarray(v, dtype=dt)
            self._append(f"samples/{name}", np.asarray(v).astype(dt).reshape((1,) + shape))
        image = a.get("image") or b""
        self._payload("images", image)
        extra = json.dumps(_jsonable(m.get("extra", {})), sort_keys=True).encode()
        self._payload("meta_json", extra)
        self.n += 1
        return self.n - 1

    def _payload(self, name: str, blob: bytes):
        ds = self.file[name]
        off = self.file[f"{name}_offsets"]
        start = ds.shape[0]
        if blob:
            self._append(name, np.frombuffer(blob, np.uint8))
        off.resize(off.shape[0] + 1, axis=0)
        off[-1] = start + len(blob)
        self._hash.update(blob)

    def close(self) -> str:
        """Finish the file: attributes, flush, fsync, rename. Returns the file's sha256."""
        self.file.attrs["n_samples"] = self.n
        self.file.attrs["n_points"] = self.rows
        self.file.attrs["content_sha256"] = self._hash.hexdigest()
        self.file.flush()
        self.file.close()
        with open(self.tmp, "rb") as fh:
            os.fsync(fh.fileno())
        digest = file_sha256(self.tmp)
        os.replace(self.tmp, self.path)
        _fsync_dir(self.path.parent)
        return digest

    def abort(self):
        try:
            self.file.close()
        finally:
            self.tmp.unlink(missing_ok=True)


def _fsync_dir(path: Path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, bytes):
        return obj.decode("latin1")
    return obj


def open_shard(path, mode: str = "r", locking: bool | None = None):
    """Open a shard with h5py and check it is an sdfprep shard of a known format version."""
    h5py = require("h5py")
    kw = {} if locking is None else {"locking": locking}
    try:
        f = h5py.File(path, mode, **kw)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot open shard ({exc})") from exc
    if f.attrs.get("format") != SHARD_FORMAT:
        f.close()
        raise DatasetError(f"{path}: not an sdfprep shard")
    if int(f.attrs.get("format_version", -1)) != 1:
        v = f.attrs.get("format_version")
        f.close()
        raise DatasetError(f"{path}: shard format version {v} is not supported (expected 1)")
    return f


def read_sample_points(f, row: int) -> dict:
    """All points of sample ``row`` of an open shard, split into its four blocks.

    Returns
    -------
    dict
        block name -> dict(points (n, 5) float32 [x, y, z, sdf_hand, sdf_obj] in the wrist
        frame, metres; hand_triangle (n,) int16; labels (n, 3) uint8 [coarse, fine, noise]).
    """
    off = f["point_offsets"][row]
    out = {}
    for k, name in enumerate(BLOCKS):
        s, e = int(off[k]), int(off[k + 1])
        out[name] = {"points": f["points"][s:e].astype(np.float32),
                     "hand_triangle": f["hand_triangle"][s:e],
                     "labels": f["point_labels"][s:e]}
    return out


def read_payload(f, name: str, row: int) -> bytes:
    """The ``images`` or ``meta_json`` payload of sample ``row``."""
    off = f[f"{name}_offsets"]
    s, e = int(off[row]), int(off[row + 1])
    return f[name][s:e].tobytes()
