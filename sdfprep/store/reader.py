"""Process-safe, lazy access to the samples of an sdfprep build (numpy and h5py only).

Used by :class:`sdfprep.train.HandObjectSDFDataset`, :mod:`sdfprep.export` and
:mod:`sdfprep.stats`. No torch.

* :func:`resolve_source` turns an output directory (its ``manifest.json``) or a list of shard
  files into an index of samples (shard, row, id) in manifest order, plus the dataset name
  and the build's scale factor (``scale_factors.json``) when it can be found.
* :class:`ShardReader` opens shard files **lazily, once per process** (handles are keyed by
  ``os.getpid()`` and dropped by ``__getstate__``), so an instance can be pickled to
  DataLoader workers under ``fork`` and ``spawn``. On first open it loads each shard's small
  per-sample arrays (``samples/*``, ``block_rows``, payload offsets) into memory, so a
  sample read costs only its point slices.
* :func:`cyclic_window` reads a contiguous window of a block starting at any offset, wrapping
  around the block end: at most two slices, never fancy indexing.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._records import parse_json
from ..errors import ConfigError, DatasetError
from .layout import BuildLayout
from .records import Manifest, ScaleSummary
from .shard import (
    IMAGE_MAX_BYTES,
    decode_points,
    open_shard,
    read_rows,
    validate_block_rows,
)

log = logging.getLogger(__name__)

#: Largest ``meta_json`` of one sample read back (bytes): sdfprep writes a few hundred.
META_JSON_MAX_BYTES = 1 << 20

@dataclass(frozen=True)
class SampleIndex:
    """Where the samples of a source live.

    Attributes
    ----------
    shard_paths : tuple of str
        Shard files, by shard position ``k`` used in ``shard``.
    shard : (N,) int64
        Position in ``shard_paths`` of each sample.
    row : (N,) int64
        Row of each sample in its shard.
    sample_id : tuple of str
        Dataset sample ids (ObMan frame stem, DexYCB toolkit index), in index order.
    dataset : str
        ``"obman"``, ``"dexycb"`` (from the manifest or the shards' ``dataset`` attribute).
    split : str
    scale_factor : float or None
        The build's dataset scale factor (``scale_factors.json``), None when not found.
    """

    shard_paths: tuple
    shard: np.ndarray
    row: np.ndarray
    sample_id: tuple
    dataset: str
    split: str
    scale_factor: float | None

    def __len__(self) -> int:
        return len(self.row)


def scale_factor_of(build) -> float:
    """The dataset scale factor of the build in ``build`` (its ``scale_factors.json``): the
    factor to normalise another split with (a test split takes its train split's).

    Raises
    ------
    DatasetError
        No or an unreadable ``scale_factors.json``, or a build that kept nothing.
    """
    path = BuildLayout(build).scale_factors
    if not path.exists():
        raise DatasetError(f"{build}: no scale_factors.json (not an sdfprep build?)")
    sf = ScaleSummary.load(path).scale_factor
    if sf is None:
        raise DatasetError(f"{path}: the build kept no sample, so it has no scale factor")
    return float(sf)


def _read_scale_factor(out_dir: Path) -> float | None:
    path = BuildLayout(out_dir).scale_factors
    if not path.exists():
        return None
    return ScaleSummary.load(path).scale_factor


def resolve_source(source) -> SampleIndex:
    """Index the kept samples of an output directory or of a list of shard files.

    Parameters
    ----------
    source : path or sequence of paths
        A build output directory (``manifest.json`` inside: kept samples in manifest order),
        one shard file, or a list of shard files (all rows of each file, files in the given
        order). For shard files the scale factor is looked up in ``<file>/../../
        scale_factors.json`` (the build layout), else left None.

    Raises
    ------
    DatasetError
        Missing manifest or shard, unreadable files, a manifest pointing to missing rows.
    """
    if isinstance(source, (str, os.PathLike)) and Path(source).is_dir():
        out = Path(source)
        layout = BuildLayout(out)
        m = Manifest.load(out)
        files = {idx: str(layout.resolve(f)) for idx, f in m.shard_files().items()}
        order = sorted(files)
        pos = {idx: k for k, idx in enumerate(order)}
        shard, row, ids = [], [], []
        for sid, sh, r in m.kept():
            if sh not in pos:
                raise DatasetError(f"{out}/manifest.json: sample {sid} is kept in shard {sh}, "
                                   "which the manifest does not list")
            shard.append(pos[sh])
            row.append(int(r))
            ids.append(str(sid))
        for idx in order:
            if not Path(files[idx]).exists():
                raise DatasetError(f"{files[idx]}: shard listed in the manifest is missing")
        return SampleIndex(tuple(files[i] for i in order), np.asarray(shard, np.int64),
                           np.asarray(row, np.int64), tuple(ids), m.dataset, m.split,
                           _read_scale_factor(out))
    paths = [source] if isinstance(source, (str, os.PathLike)) else list(source)
    if not paths:
        raise ConfigError("no shard files given")
    shard, row, ids = [], [], []
    datasets, splits = set(), set()
    for k, p in enumerate(paths):
        if not Path(p).exists():
            raise DatasetError(f"{p}: no such shard file")
        with open_shard(p) as f:
            n = int(f.attrs["n_samples"])
            sids = [x.decode() for x in f["samples/sample_id"][:n]]
            datasets.add(str(f.attrs["dataset"]))
            splits.add(str(f.attrs["split"]))
        shard += [k] * n
        row += list(range(n))
        ids += sids
    if len(datasets) != 1:
        raise DatasetError(f"shards mix datasets {sorted(datasets)}")
    scales = {_read_scale_factor(Path(p).resolve().parent.parent) for p in paths}
    scale = scales.pop() if len(scales) == 1 else None
    return SampleIndex(tuple(str(p) for p in paths), np.asarray(shard, np.int64),
                       np.asarray(row, np.int64), tuple(ids), datasets.pop(),
                       ",".join(sorted(splits)), scale)


class ShardReader:
    """Lazy, per-process h5py access to a set of shard files. Picklable (handles are not).

    Parameters
    ----------
    paths : sequence of str
        Shard files.
    locking : bool or None
        Passed to ``h5py.File(locking=...)``; None keeps HDF5's default. ``False`` avoids
        ``unable to lock file`` errors on NFS/Lustre for read-only training reads.
    """

    def __init__(self, paths, locking: bool | None = None):
        self.paths = tuple(str(p) for p in paths)
        self.locking = locking
        self._pid = None
        self._files: dict = {}
        self._meta: dict = {}
        self._ds: dict = {}

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_files"], d["_meta"], d["_ds"], d["_pid"] = {}, {}, {}, None
        return d

    def _check_pid(self):
        pid = os.getpid()
        if self._pid != pid:  # a forked child must never use its parent's handles
            self._files, self._meta, self._ds, self._pid = {}, {}, {}, pid

    def file(self, k: int):
        """The open h5py file of shard ``k`` (opened on first use in this process)."""
        self._check_pid()
        f = self._files.get(k)
        if f is None:
            f = self._files[k] = open_shard(self.paths[k], locking=self.locking)
        return f

    def meta(self, k: int) -> dict:
        """Shard ``k``'s per-sample arrays, in memory: ``samples/<name>`` -> (n, ...) array,
        plus ``block_rows`` (n, 4, 2) int64, ``images_offsets`` / ``meta_json_offsets``
        (n + 1,) int64 and ``attrs`` (dict of root attributes)."""
        self._check_pid()
        m = self._meta.get(k)
        if m is None:
            f = self.file(k)
            where = self.paths[k]
            m = {name: read_rows(f["samples"][name], None, None, where)
                 for name in f["samples"]}
            for name in ("block_rows", "images_offsets", "meta_json_offsets"):
                m[name] = (read_rows(f[name], None, None, where).astype(np.int64)
                           if name in f else None)
            m["block_rows"] = validate_block_rows(m["block_rows"], len(f["points"]),
                                                  self.paths[k])
            m["attrs"] = dict(f.attrs)
            self._meta[k] = m
        return m

    def rows(self, k: int, start: int, stop: int, labels: bool = False,
             triangles: bool = False):
        """Rows ``[start, stop)`` of shard ``k``: points (n, 5) float32 metres (decoded) and
        optionally labels (n, 3) uint8 and hand triangles (n,) int16 (one slice each)."""
        ds = self._datasets(k)
        try:
            out = [decode_points(ds[0][start:stop], ds[3])]
            if labels:
                out.append(ds[1][start:stop])
            if triangles:
                out.append(ds[2][start:stop])
        except (OSError, ValueError) as exc:  # a checksum mismatch, a damaged chunk
            names = "/points" + (", /point_labels" if labels else "") + (
                ", /hand_triangle" if triangles else "")
            raise DatasetError(f"{self.paths[k]}: {names} rows [{start}, {stop}) cannot be read "
                               f"({exc}); the shard is damaged: restore it, or rebuild it "
                               "(rerun the build)") from exc
        return out

    def _datasets(self, k: int):
        """(points, point_labels, hand_triangle, point_quantum) of shard ``k``: h5py datasets
        looked up once (a group lookup costs about as much as a small read)."""
        self._check_pid()
        ds = self._ds.get(k)
        if ds is None:
            f = self.file(k)
            ds = self._ds[k] = (f["points"], f["point_labels"], f["hand_triangle"],
                                float(f.attrs["point_quantum"]))
        return ds

    def check_row(self, k: int, row: int) -> int:
        """``row`` if shard ``k`` holds a sample at that row (``0 <= row < n_samples``, the
        length of its checked ``block_rows``), before any of its per-sample arrays is indexed
        with it: a manifest edited to point past a shard is a DatasetError naming the shard
        and the row, not an IndexError."""
        n = len(self.meta(k)["block_rows"])
        if not 0 <= row < n:
            raise DatasetError(f"{self.paths[k]}: sample row {row} does not exist (the shard "
                               f"holds {n}); the manifest does not match the shard")
        return row

    def sample_blocks(self, k: int, row: int, labels: bool = False, triangles: bool = False):
        """The four blocks of sample ``row`` of shard ``k``, concatenated (filler rows
        between blocks skipped): points (N, 5) float32 metres [, labels (N, 3) uint8]
        [, hand triangles (N,) int16], and ``bounds`` (5,) int64, the row where each block
        starts in the result and where it ends."""
        ranges = self.meta(k)["block_rows"][self.check_row(k, row)]
        parts = [self.rows(k, int(s), int(e), labels, triangles) for s, e in ranges]
        out = [np.concatenate([p[i] for p in parts]) for i in range(len(parts[0]))]
        bounds = np.concatenate([[0], np.cumsum(ranges[:, 1] - ranges[:, 0])]).astype(np.int64)
        return (*out, bounds)

    def payload(self, k: int, name: str, row: int) -> bytes:
        """The ``images`` or ``meta_json`` bytes of sample ``row`` of shard ``k``.

        Its offsets are checked before anything is read: the row exists, ``0 <= start <=
        end <= len(<name>)`` and the payload is at most :data:`IMAGE_MAX_BYTES` (a forged
        table could otherwise span the whole dataset, or bytes never written); DatasetError
        naming the file and the row.
        """
        off = self.meta(k)[f"{name}_offsets"]
        if off is None:
            return b""
        where = f"{self.paths[k]}: {name} of sample row {row}"
        if not 0 <= row < len(off) - 1:
            raise DatasetError(f"{where}: no such row (the shard holds {len(off) - 1})")
        s, e = int(off[row]), int(off[row + 1])
        if e == s:
            return b""
        key = (k, name)
        ds = self._ds.get(key)
        if ds is None:
            ds = self._ds[key] = self.file(k)[name]
        if not 0 <= s < e <= len(ds):
            raise DatasetError(f"{where}: offsets [{s}, {e}) are not a range of the {len(ds)} "
                               f"bytes stored; the shard is damaged or forged")
        if e - s > IMAGE_MAX_BYTES:
            raise DatasetError(f"{where} is {e - s} bytes, more than the {IMAGE_MAX_BYTES} "
                               "a sample's payload may have")
        return read_rows(ds, s, e, self.paths[k]).tobytes()

    def meta_json(self, k: int, row: int) -> dict:
        """The dataset-specific metadata of sample ``row`` of shard ``k`` (``meta_json``):
        a JSON object of at most :data:`META_JSON_MAX_BYTES`, read through the bounded
        parser (:func:`sdfprep._records.parse_json`: UTF-8, nesting, duplicate keys), {} when
        empty. DatasetError naming the file and the row otherwise."""
        where = f"{self.paths[k]}: meta_json of sample row {row}"
        off = self.meta(k)["meta_json_offsets"]
        if off is not None:
            if not 0 <= row < len(off) - 1:
                raise DatasetError(f"{where}: no such row (the shard holds {len(off) - 1})")
            size = int(off[row + 1]) - int(off[row])
            if size > META_JSON_MAX_BYTES:  # refused before it is read
                raise DatasetError(f"{where} is {size} bytes, more than "
                                   f"{META_JSON_MAX_BYTES}")
        b = self.payload(k, "meta_json", row)
        if not b:
            return {}
        d = parse_json(b, where, what="sample metadata")
        if not isinstance(d, dict):
            raise DatasetError(f"{where}: a JSON {type(d).__name__}, not an object")
        return d

    def close(self):
        for f in self._files.values():
            try:
                f.close()
            except Exception:  # noqa: BLE001 - closing a dead handle must not raise
                pass
        self._files, self._meta, self._ds = {}, {}, {}


def cyclic_window(reader: ShardReader, k: int, start: int, stop: int, offset: int, n: int,
                  labels: bool = False):
    """``n`` consecutive rows of the block ``[start, stop)`` of shard ``k`` beginning at
    ``start + offset`` and wrapping around the block end (at most two slices; ``n`` must not
    exceed the block size). Row ``i`` of the result is block row ``(offset + i) % (stop -
    start)``.

    Returns
    -------
    points : (n, 5) float32
    labels : (n, 3) uint8 or None
    """
    m = stop - start
    if not 0 < n <= m:
        raise ValueError(f"window of {n} rows in a block of {m}")
    a = start + offset
    first = min(n, stop - a)
    parts = reader.rows(k, a, a + first, labels)
    if first < n:
        rest = reader.rows(k, start, start + n - first, labels)
        parts = [np.concatenate([p, q]) for p, q in zip(parts, rest, strict=True)]
    return parts[0], (parts[1] if labels else None)
