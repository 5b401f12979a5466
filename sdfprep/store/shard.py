"""The shard file: HDF5 layout, the writer used by builds, opening and decoding for readers.

The schema is documented in ``docs/format.md``; a shard is readable with h5py alone.
In short, per shard file:

* root attributes: ``format="sdfprep-shard"``, ``format_version``, ``sdfprep_version``,
  ``dataset``, ``split``, ``shard_index``, ``config_json``, ``config_hash``, ``units``,
  ``frame``, ``sign_convention``, column names, ``n_samples``, ``content_sha256``;
* ``points`` (P, 5): x, y, z (wrist frame), sdf_hand, sdf_obj (negative inside), stored
  value x ``point_quantum`` = metres. By default int32 micrometres (``point_quantum`` 1e-6,
  HDF5's lossless integer scale-offset filter packs each chunk to its bit width); with
  ``--precision float32|float16`` floats in metres (``point_quantum`` 1.0).
  ``hand_triangle`` (P,) int16: nearest hand triangle; ``point_labels`` (P, 3) uint8: coarse
  part, fine part (of that triangle), noise level. Use :func:`decode_points`;
* ``block_rows`` (n, 4, 2) int64: rows ``[start, stop)`` of each sample's blocks hand_pos,
  hand_neg, obj_pos, obj_neg. Every block starts on a chunk boundary (``POINT_CHUNK_ROWS``
  rows; filler rows between blocks belong to no block), so a training draw of one chunk-sized
  window reads one chunk. Rows inside a block are pre-shuffled: any contiguous window of a
  block is a uniform random draw from it;
* ``samples/<field>`` (n, ...): per-sample metadata (ids, joints, MANO, object pose, camera,
  normalisation, filters' measurements, timings);
* ``images`` (bytes) + ``images_offsets`` (n + 1) and ``meta_json`` + ``meta_json_offsets``:
  variable-size payloads as flat byte arrays with offsets (no vlen types).
* every dataset carries HDF5's Fletcher-32 checksum per chunk (root attribute
  ``checksums``): a damaged chunk fails its read (:func:`read_rows` names file, dataset, rows).

Files are written to a temporary name, flushed, fsynced and renamed: a shard file that exists
under its final name is complete (builds stage each shard under a unique
``<name>.tmp-<pid>-<random>``, so two workers never write the same file).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import secrets
import stat
from pathlib import Path

import numpy as np

from .. import __version__
from .._optional import require
from ..errors import DatasetError
from ..tolerances import SIGN_CONVENTION
from .sample import SAMPLE_FIELDS, StoredSample

SHARD_FORMAT = "sdfprep-shard"
FRAME = ("wrist: origin at MANO joint 0 (the wrist), axes of the camera "
         "(OpenCV: x right, y down, z forward)")
POINT_COLUMNS = ("x", "y", "z", "sdf_hand", "sdf_obj")
LABEL_COLUMNS = ("part_coarse", "part_fine", "noise_level")
BLOCKS = ("hand_pos", "hand_neg", "obj_pos", "obj_neg")

#: Shard format version (root attribute ``format_version``); readers accept only this one.
SHARD_FORMAT_VERSION = 2
#: Rows per HDF5 chunk of the point arrays, and the alignment of every block. Equal to the
#: reference's 500-point draw, so a default training window is exactly one chunk: one chunk
#: lookup and 2,500 decoded values per window instead of ~3 and ~3,700 for unaligned
#: 256-row chunks (2.6-3.1x faster sample reads, bench/bench_read.py, docs/performance.md).
POINT_CHUNK_ROWS = 500
#: Metres per stored unit of the default (1 um) point encoding.
MICROMETRE = 1e-6


def regular_file(path, what: str = "shard") -> None:
    """Refuse anything but a regular file (a FIFO would block every reader forever, a
    device would never end) before it is opened; DatasetError naming ``path``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DatasetError(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot stat the {what} file ({exc})") from exc
    if not stat.S_ISREG(st.st_mode):
        raise DatasetError(f"{path}: not a regular file (a FIFO, device or directory where a "
                           f"{what} file should be); refusing to read it")


def file_sha256(path: str | os.PathLike, block: int = 1 << 22) -> str:
    """sha256 of a regular file (anything else is a DatasetError, see :func:`regular_file`)."""
    regular_file(path, "file")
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
        Final file name (``shard-00000.h5``); data go to a unique temporary name beside it
        (``<name>.tmp-<pid>-<random>``, created by HDF5 in exclusive mode, so a link or file
        planted at that name is never opened) until closed.
    attrs : dict
        Root attributes to add (dataset, split, shard_index, config_json, config_hash).
    precision : {"1um", "float32", "float16"}
        Storage of points and SDFs: int32 micrometres (lossless integer scale-offset filter;
        the default), float32 metres (lossless), or float16 metres.
    compression : {"gzip", "lzf", "none"}, compression_level : int
    """

    def __init__(self, path, attrs: dict, precision: str = "1um", compression: str = "gzip",
                 compression_level: int = 4):
        h5py = require("h5py")
        self.path = Path(path)
        self.tmp = self.path.with_name(
            f"{self.path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
        # "x": HDF5 creates the file with O_CREAT | O_EXCL, which never follows a link
        self.file = h5py.File(self.tmp, "x", libver="latest")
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
            "format": SHARD_FORMAT, "format_version": SHARD_FORMAT_VERSION,
            "sdfprep_version": __version__,
            "units": "metres", "frame": FRAME, "sign_convention": SIGN_CONVENTION,
            "point_columns": ",".join(POINT_COLUMNS), "label_columns": ",".join(LABEL_COLUMNS),
            "blocks": ",".join(BLOCKS), "point_precision": precision,
            "point_quantum": MICROMETRE if precision == "1um" else 1.0,
            "point_chunk_rows": POINT_CHUNK_ROWS, "checksums": "fletcher32",
        })
        f.attrs.update(attrs)
        self.quantum = MICROMETRE if precision == "1um" else 1.0
        pdt = {"1um": "i4", "float16": "f2"}.get(precision, "f4")
        # Micrometres as int32 under the integer scale-offset filter: each chunk packed to its
        # minimal bit width, lossless, and ~20 % faster to read than the float variant of
        # the filter. gzip on top saves nothing (measured) and halves read speed.
        point_filters = {"scaleoffset": 0} if precision == "1um" else comp
        # Every dataset carries HDF5's Fletcher-32 checksum per chunk: a flipped byte in a
        # copied shard makes the read of that chunk fail (a DatasetError naming the file,
        # dataset and rows) instead of returning changed values. Cost: bench/bench_read.py.
        ck = {"fletcher32": True}
        if precision == "1um":
            _create_checked_integer_points(f, pdt)
        else:
            f.create_dataset("points", (0, 5), pdt, maxshape=(None, 5),
                             chunks=(POINT_CHUNK_ROWS, 5), **point_filters, **ck)
        f.create_dataset("hand_triangle", (0,), "i2", maxshape=(None,),
                         chunks=(POINT_CHUNK_ROWS,), **comp, **ck)
        f.create_dataset("point_labels", (0, 3), "u1", maxshape=(None, 3),
                         chunks=(POINT_CHUNK_ROWS, 3), **comp, **ck)
        f.create_dataset("block_rows", (0, 4, 2), "i8", maxshape=(None, 4, 2),
                         chunks=(256, 4, 2), **ck)
        g = f.create_group("samples")
        for name, (shape, dt) in SAMPLE_FIELDS.items():
            g.create_dataset(name, (0,) + shape, dt, maxshape=(None,) + shape,
                             chunks=(64,) + shape, **ck)
        for name in ("images", "meta_json"):
            f.create_dataset(name, (0,), "u1", maxshape=(None,), chunks=(1 << 16,), **ck)
            f.create_dataset(f"{name}_offsets", (1,), "i8", maxshape=(None,), chunks=(256,),
                             data=np.zeros(1, np.int64), **ck)

    def _append(self, name: str, value: np.ndarray):
        ds = self.file[name]
        n = ds.shape[0]
        ds.resize(n + len(value), axis=0)
        ds[n:] = value
        return n

    def add(self, sample: StoredSample) -> int:
        """Append one kept sample; returns its row.

        Raises
        ------
        ValueError
            Before anything is written: non-finite points, or block sizes that do not add
            up to the points.
        """
        points = encode_points(sample.points, self.file["points"].dtype, self.quantum)
        tri = np.asarray(sample.hand_triangle, np.int16)
        labels = np.asarray(sample.point_labels, np.uint8)
        sizes = np.asarray(sample.block_sizes, np.int64)
        if sizes.shape != (4,) or sizes.sum() != len(points):
            raise ValueError(f"block sizes {sizes.tolist()} do not add up to {len(points)} rows")
        keep_positive_sign(points, sizes)
        # Every block starts on a chunk boundary: filler rows (zero points, triangle -1,
        # labels 0) pad each block to a multiple of POINT_CHUNK_ROWS.
        padded = -(-sizes // POINT_CHUNK_ROWS) * POINT_CHUNK_ROWS
        starts = self.rows + np.concatenate([[0], np.cumsum(padded)[:-1]])
        block_rows = np.stack([starts, starts + sizes], axis=1)
        total = int(padded.sum())
        dst = np.concatenate([[0], np.cumsum(padded)[:-1]])
        src = np.concatenate([[0], np.cumsum(sizes)])
        p_out = np.zeros((total, 5), points.dtype)
        t_out = np.full(total, -1, np.int16)
        l_out = np.zeros((total, 3), np.uint8)
        for j in range(4):
            d, a0, a1 = int(dst[j]), int(src[j]), int(src[j + 1])
            p_out[d:d + a1 - a0] = points[a0:a1]
            t_out[d:d + a1 - a0] = tri[a0:a1]
            l_out[d:d + a1 - a0] = labels[a0:a1]
        self._append("points", p_out)
        self._append("hand_triangle", t_out)
        self._append("point_labels", l_out)
        self._append("block_rows", block_rows[None])
        for arr in (points, tri, labels, block_rows):
            self._hash.update(np.ascontiguousarray(arr).tobytes())
        self.rows += total
        for name, value in sample.field_values().items():
            self._append(f"samples/{name}", value)
        self._payload("images", sample.image or b"")
        extra = json.dumps(_jsonable(sample.extra or {}), sort_keys=True).encode()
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


def _create_checked_integer_points(f, dtype) -> None:
    """``points`` (0, 5) growable int32 under the lossless integer scale-offset filter
    (minimum bits per chunk) followed by Fletcher-32.

    h5py's high-level ``create_dataset`` refuses ``fletcher32`` beside any scale-offset filter
    ("potentially lossy"), although HDF5 applies the checksum after the (here lossless,
    ``scale 0`` integer) encoding and verifies it on every read; the property list is built
    with HDF5's own calls instead. Readers need nothing special: HDF5 undoes both filters.
    """
    h5py = require("h5py")
    from h5py import h5d, h5p, h5s, h5t, h5z

    dcpl = h5p.create(h5p.DATASET_CREATE)
    dcpl.set_chunk((POINT_CHUNK_ROWS, 5))
    dcpl.set_scaleoffset(h5z.SO_INT, 0)  # 0: the filter picks the minimal bits, lossless
    dcpl.set_fletcher32()
    space = h5s.create_simple((0, 5), (h5s.UNLIMITED, 5))
    tid = h5t.py_create(np.dtype(dtype))
    h5py.Dataset(h5d.create(f.id, b"points", tid, space, dcpl=dcpl))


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
    regular_file(path)
    try:
        f = h5py.File(path, mode, **kw)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot open shard ({exc})") from exc
    try:
        check_shard_attrs(f, path)
        check_declared_sizes(f, path)
    except BaseException:
        f.close()
        raise
    return f


#: Largest ratio of a filtered (compressed) dataset's declared bytes to the bytes the file
#: stores for it. sdfprep's shards compress by at most ~4x (point labels under deflate; the
#: points ~1.7x under scale-offset); deflate itself reaches ~1000x on zeros, and a dataset
#: whose chunks were never written stores nothing at all. Reading a shard that passes
#: allocates at most this multiple of its size.
DECLARED_RATIO_MAX = 64
#: Bytes of one HDF5 chunk (HDF5 inflates whole chunks into a buffer of this size; sdfprep
#: writes 10 kB point chunks and 64 kB payload chunks).
CHUNK_MAX_BYTES = 16 << 20
#: Bytes of one embedded image (``images``): a JPEG crop is ~20 kB, a full 640 x 480 DexYCB
#: frame ~100 kB.
IMAGE_MAX_BYTES = 16 << 20
#: The shard's datasets outside ``samples/`` that readers read (``samples/`` is read whole).
_READ_DATASETS = ("points", "hand_triangle", "point_labels", "block_rows", "images",
                  "images_offsets", "meta_json", "meta_json_offsets")


def check_declared_sizes(f, path) -> None:
    """Check every dataset a reader reads against the bytes the file holds for it, before
    anything is read (metadata only).

    h5py allocates a read's result from the dataset's declared shape and fills unwritten
    chunks with the fill value, so a 3.7 MB file can declare an 8 GB dataset. Each of
    :data:`_READ_DATASETS` and every ``samples/`` member must be stored in this file
    (chunked, contiguous or compact: no external or virtual storage, which would read other
    files), have chunks of at most :data:`CHUNK_MAX_BYTES`, and declare no more bytes than
    it stores: at most as many when unfiltered (every byte written), at most
    :data:`DECLARED_RATIO_MAX` times as many when compressed. The bytes stored by them all
    are at most the file's size.

    Raises
    ------
    DatasetError
        Naming ``path`` and the first dataset that is refused.
    """
    require("h5py")
    from h5py import h5d, h5g, h5z

    plain_filters = {h5z.FILTER_SHUFFLE, h5z.FILTER_FLETCHER32}
    try:
        size = os.stat(path).st_size
    except OSError as exc:
        raise DatasetError(f"{path}: cannot stat the shard ({exc})") from None
    names = [n for n in _READ_DATASETS if n in f]
    group = f.get("samples")
    if group is not None and hasattr(group, "keys"):
        names += [f"samples/{n}" for n in group]
    stored_total = 0
    for name in names:
        # HDF5's own calls: h5py's Dataset objects cost several times more per dataset, and
        # every reader opens every shard
        try:
            if h5g.get_objinfo(f.id, name.encode()).type != h5g.DATASET:
                continue  # the schema check names what is missing or of the wrong kind
            dsid = h5d.open(f.id, name.encode())
            declared = dsid.get_space().get_simple_extent_npoints() * dsid.dtype.itemsize
            dcpl = dsid.get_create_plist()
            layout = dcpl.get_layout()
            external = dcpl.get_external_count()
            filters = {dcpl.get_filter(i)[0] for i in range(dcpl.get_nfilters())}
            stored = dsid.get_storage_size()
            chunk = (math.prod(dcpl.get_chunk()) * dsid.dtype.itemsize
                     if layout == h5d.CHUNKED else 0)
        except (OSError, TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise DatasetError(f"{path}: dataset {name} cannot be inspected ({exc})") from None
        if external or layout not in (h5d.CHUNKED, h5d.CONTIGUOUS, h5d.COMPACT):
            raise DatasetError(f"{path}: dataset {name} is stored outside the shard (external "
                               "or virtual storage); sdfprep never writes one")
        if chunk > CHUNK_MAX_BYTES:
            raise DatasetError(f"{path}: dataset {name} has chunks of {chunk} bytes (at most "
                               f"{CHUNK_MAX_BYTES}); not an sdfprep shard")
        ratio = DECLARED_RATIO_MAX if filters - plain_filters else 1
        if declared > ratio * stored:
            raise DatasetError(
                f"{path}: dataset {name} declares {dsid.dtype} {dsid.shape} ({declared} bytes) "
                f"but the file stores {stored} bytes of it"
                + (f" (at most 1:{ratio} compression)" if ratio > 1 else "")
                + "; a damaged or forged shard (unwritten or inflated data)")
        stored_total += stored
    if stored_total > size:
        raise DatasetError(f"{path}: its datasets claim {stored_total} stored bytes in a file "
                           f"of {size}; a damaged or forged shard")


def _read_attrs(f, path) -> dict:
    """The root attributes of ``f`` in one pass; DatasetError naming the file and the first
    attribute h5py cannot convert (a type sdfprep never writes)."""
    try:
        return dict(f.attrs)
    except (OSError, TypeError, ValueError, KeyError):
        for name in list(f.attrs):
            try:
                f.attrs[name]
            except (OSError, TypeError, ValueError, KeyError) as exc:
                raise DatasetError(f"{path}: shard attribute {name!r} cannot be read "
                                   f"({exc})") from None
        raise DatasetError(f"{path}: the shard attributes cannot be read") from None


def _attr(attrs: dict, name: str, kind, path, *, required: bool = True):
    """Root attribute ``name`` (from :func:`_read_attrs`) as a Python ``int``, ``float``
    (finite) or ``str``; None when absent and not ``required``. DatasetError naming the file
    and the attribute for any other type or shape."""
    if name not in attrs:
        if required:
            raise DatasetError(f"{path}: shard attribute {name!r} is missing")
        return None
    v = attrs[name]
    if kind is str:
        if isinstance(v, bytes):
            try:
                v = v.decode("utf-8")
            except UnicodeDecodeError:
                raise DatasetError(f"{path}: shard attribute {name!r} is not UTF-8 text"
                                   ) from None
        if isinstance(v, str):
            return str(v)
    elif isinstance(v, (np.bool_, bool)):
        pass
    elif kind is int and isinstance(v, (int, np.integer)):
        return int(v)
    elif (kind is float and isinstance(v, (int, float, np.integer, np.floating))
          and np.isfinite(v)):
        return float(v)
    raise DatasetError(f"{path}: shard attribute {name!r} must be "
                       f"{ {int: 'an integer', float: 'a finite number', str: 'text'}[kind]}, "
                       f"not {_show_attr(v)}")


def _show_attr(v) -> str:
    if isinstance(v, np.ndarray):
        return f"an array {v.dtype} {v.shape}"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


#: dtype kind of each stored field's dtype string (``"f4"`` -> ``"f"``), computed once.
_KINDS = {dt: np.dtype(dt).kind for _, dt in SAMPLE_FIELDS.values()}


def check_shard_attrs(f, path) -> None:
    """Check the root attributes and the dataset layout of an open shard ``f`` against the
    schema, before any reader believes them (metadata only: no dataset is read).

    Attributes: ``format`` and ``format_version`` (this sdfprep's), ``n_samples`` and
    ``n_points`` integers >= 0, ``point_quantum`` a finite number > 0, ``dataset``,
    ``split`` and the column names text, ``shard_index`` an integer >= 0. Datasets:
    ``points`` (n_points, 5) integers or floats, ``hand_triangle`` (n_points,),
    ``point_labels`` (n_points, 3), ``block_rows`` (n_samples, 4, 2) integers, every
    ``samples/<field>`` present of (n_samples, *shape) and the dtype kind of
    :data:`SAMPLE_FIELDS`, ``images`` / ``meta_json`` 1-D bytes with offsets (n_samples + 1,)
    integers.

    Raises
    ------
    DatasetError
        Naming ``path`` and the first attribute or dataset that is wrong.
    """
    attrs = _read_attrs(f, path)
    if _attr(attrs, "format", str, path, required=False) != SHARD_FORMAT:
        raise DatasetError(f"{path}: not an sdfprep shard")
    v = _attr(attrs, "format_version", int, path, required=False)
    if v != SHARD_FORMAT_VERSION:
        raise DatasetError(f"{path}: shard format version {v} is not supported by sdfprep "
                           f"{__version__} (expected {SHARD_FORMAT_VERSION}); rebuild it "
                           "(same command with --overwrite)")
    n = _attr(attrs, "n_samples", int, path)
    quantum = _attr(attrs, "point_quantum", float, path)
    for name in ("dataset", "split"):
        _attr(attrs, name, str, path)
    for name in ("point_columns", "label_columns", "blocks", "point_precision", "units",
                 "config_hash", "content_sha256"):
        _attr(attrs, name, str, path, required=False)
    index = _attr(attrs, "shard_index", int, path, required=False)
    points = _attr(attrs, "n_points", int, path, required=False)
    if n < 0 or (index is not None and index < 0) or (points is not None and points < 0):
        raise DatasetError(f"{path}: negative count in the shard attributes (n_samples {n}, "
                           f"n_points {points}, shard_index {index})")
    if quantum <= 0:
        raise DatasetError(f"{path}: shard attribute 'point_quantum' is {quantum}, not > 0")

    require("h5py")
    from h5py import h5d, h5g

    def dataset(name: str, shape: tuple, kinds: str, parent=f, prefix: str = "",
                required: bool = True):
        # HDF5's own calls, as in check_declared_sizes: h5py's Dataset objects cost several
        # times more per dataset, and every reader opens every shard
        key = name.encode()
        try:
            present = key in parent.id
            ok = present and h5g.get_objinfo(parent.id, key).type == h5g.DATASET
            if ok:
                dsid = h5d.open(parent.id, key)
                dims, dtype = dsid.shape, dsid.dtype
        except (OSError, TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise DatasetError(f"{path}: dataset {prefix}{name} cannot be opened ({exc})"
                               ) from None
        if not present and not required:
            return None
        if not ok:
            raise DatasetError(f"{path}: dataset {prefix}{name} is missing")
        if (len(dims) != len(shape) or dtype.kind not in kinds
                or any(w is not None and d != w for d, w in zip(dims, shape, strict=True))):
            want = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
            raise DatasetError(f"{path}: dataset {prefix}{name} is {dtype} {dims}, the schema "
                               f"says {want} of kind {kinds!r}")
        return dims

    p = dataset("points", (points, 5), "iuf")[0]
    dataset("hand_triangle", (p,), "iu")
    dataset("point_labels", (p, 3), "iu")
    dataset("block_rows", (n, 4, 2), "iu")
    for name in ("images", "meta_json"):
        dataset(name, (None,), "u")
        dataset(f"{name}_offsets", (n + 1,), "iu")
    group = f.get("samples")
    if group is None or not hasattr(group, "keys"):
        raise DatasetError(f"{path}: group samples is missing")
    for name, (shape, dt) in SAMPLE_FIELDS.items():
        dataset(name, (n, *shape), _KINDS[dt], parent=group, prefix="samples/",
                required=False)


def encode_points(points_m, dtype, quantum: float) -> np.ndarray:
    """Points in metres (n, 5) as stored: int32 multiples of ``quantum`` or floats."""
    p = np.asarray(points_m)
    if not np.isfinite(p).all():
        raise ValueError("non-finite point or SDF value: refusing to store it")
    if np.dtype(dtype).kind == "i":
        return np.rint(np.asarray(p, np.float64) / quantum).astype(dtype)
    return p.astype(dtype)


def keep_positive_sign(stored: np.ndarray, sizes) -> None:
    """In place: own-mesh SDF values of the positive blocks (hand_pos column 3, obj_pos
    column 4) that the storage rounded to zero become the smallest positive stored value.

    A point is in a positive block because its exact SDF is > 0; at 1 um storage a value
    below 0.5 um would otherwise read back as 0, i.e. on or inside the surface (~4 points
    per sample). The stored value is then at most one quantum from the exact one, within the
    storage bound. Negative blocks need nothing: a value <= 0 never rounds above 0.
    """
    bounds = np.concatenate([[0], np.cumsum(np.asarray(sizes, np.int64))])
    if stored.dtype.kind == "i":
        tiny = 1
    else:
        tiny = np.finfo(stored.dtype).smallest_subnormal
    for block, col in ((0, 3), (2, 4)):
        rows = stored[bounds[block]:bounds[block + 1], col]
        rows[rows <= 0] = tiny


def decode_points(stored: np.ndarray, quantum: float) -> np.ndarray:
    """Stored point rows (n, 5) -> float32 metres (x, y, z wrist frame; sdf_hand, sdf_obj).

    Integer storage is scaled in float32 (within one float32 ulp of ``stored * quantum``);
    float storage is returned as float32.
    """
    if stored.dtype.kind == "i":
        out = stored.astype(np.float32)
        out *= np.float32(quantum)
        return out
    return stored.astype(np.float32, copy=False)


def validate_block_rows(block_rows, n_points: int, where: str) -> np.ndarray:
    """``block_rows`` (n, 4, 2) as int64 after checking it describes a valid layout.

    Every block is ``[start, stop)`` with ``0 <= start <= stop <= n_points``, starts on a
    chunk boundary, and the four blocks of a sample follow each other without overlap.
    A forged or damaged table (a negative start, start > stop, a stop past the end) would
    otherwise read other samples' rows, or the filler, as this sample's points.

    Raises
    ------
    DatasetError
        Naming ``where`` (the shard file) and the first bad row.
    """
    b = np.asarray(block_rows)
    if b.ndim != 3 or b.shape[1:] != (4, 2) or b.dtype.kind not in "iu":
        raise DatasetError(f"{where}: block_rows must be (n, 4, 2) integers, got {b.dtype} "
                           f"{b.shape}")
    b = b.astype(np.int64)
    start, stop = b[..., 0], b[..., 1]
    bad = ((start < 0) | (stop < start) | (stop > n_points)
           | (start % POINT_CHUNK_ROWS != 0)).any(axis=1)
    bad |= (stop[:, :-1] > start[:, 1:]).any(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DatasetError(f"{where}: block_rows of sample row {row} is not a valid layout "
                           f"({b[row].tolist()} for {n_points} point rows); the shard is "
                           "damaged or forged")
    return b


def read_rows(ds, start: int | None, stop: int | None, where) -> np.ndarray:
    """``ds[start:stop]`` (None, None: everything), or a DatasetError naming the file
    ``where``, the dataset and the rows when HDF5 cannot deliver them: a Fletcher-32
    checksum mismatch or a chunk that no longer decompresses (a damaged copy)."""
    try:
        return ds[start:stop]
    except (OSError, ValueError, KeyError) as exc:
        rows = "all rows" if start is None and stop is None else f"rows [{start}, {stop})"
        raise DatasetError(f"{where}: {ds.name} {rows} cannot be read ({exc}); the shard is "
                           "damaged: restore it, or rebuild it (rerun the build)") from exc


def read_sample_points(f, row: int) -> dict:
    """All points of sample ``row`` of an open shard, split into its four blocks.

    Returns
    -------
    dict
        block name -> dict(points (n, 5) float32 [x, y, z, sdf_hand, sdf_obj] in the wrist
        frame, metres; hand_triangle (n,) int16; labels (n, 3) uint8 [coarse, fine, noise]).
    """
    n = len(f["block_rows"])
    if not 0 <= row < n:
        raise DatasetError(f"{f.filename}: sample row {row} does not exist (the shard holds "
                           f"{n}); the manifest does not match the shard")
    ranges = validate_block_rows(read_rows(f["block_rows"], row, row + 1, f.filename),
                                 len(f["points"]), f.filename)[0]
    q = float(f.attrs["point_quantum"])
    out = {}
    for k, name in enumerate(BLOCKS):
        s, e = int(ranges[k, 0]), int(ranges[k, 1])
        out[name] = {"points": decode_points(read_rows(f["points"], s, e, f.filename), q),
                     "hand_triangle": read_rows(f["hand_triangle"], s, e, f.filename),
                     "labels": read_rows(f["point_labels"], s, e, f.filename)}
    return out


