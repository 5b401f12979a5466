"""The output format's one home: where a build's files are, what they hold, how to read them.

* :mod:`~sdfprep.store.layout`: :class:`BuildLayout`, every path of a build directory;
* :mod:`~sdfprep.store.sample`: :class:`StoredSample`, what a shard stores per kept sample
  (its fields are the ``samples/<name>`` schema);
* :mod:`~sdfprep.store.shard`: the HDF5 shard file (writer, opening, point encoding);
* :mod:`~sdfprep.store.records`: the typed, versioned JSON records (:class:`ShardRecord`,
  :class:`SampleEntry`, :class:`Manifest`, :class:`ScaleSummary`);
* :mod:`~sdfprep.store.reader`: lazy, process-safe reading of a build's samples
  (:class:`ShardReader`, :func:`resolve_source`).

The pipeline writes through this package; stats, export and train read through it. It
imports numpy, h5py and the error types only.
"""

from .layout import LOCK, MARKER, BuildLayout, shard_name
from .reader import SampleIndex, ShardReader, cyclic_window, resolve_source, scale_factor_of
from .records import Manifest, ManifestShard, SampleEntry, ScaleSummary, ShardRecord, load_manifest
from .sample import SAMPLE_FIELDS, StoredSample
from .shard import (
    BLOCKS,
    POINT_CHUNK_ROWS,
    SHARD_FORMAT_VERSION,
    ShardWriter,
    decode_points,
    encode_points,
    file_sha256,
    keep_positive_sign,
    open_shard,
    read_sample_points,
    validate_block_rows,
)

__all__ = [
    "BLOCKS", "LOCK", "MARKER", "POINT_CHUNK_ROWS", "SAMPLE_FIELDS", "SHARD_FORMAT_VERSION",
    "BuildLayout", "Manifest", "ManifestShard", "SampleEntry", "SampleIndex", "ScaleSummary",
    "ShardReader", "ShardRecord", "ShardWriter", "StoredSample", "cyclic_window",
    "decode_points",
    "encode_points", "file_sha256", "keep_positive_sign", "load_manifest", "open_shard",
    "read_sample_points", "resolve_source", "scale_factor_of", "shard_name",
    "validate_block_rows",
]
