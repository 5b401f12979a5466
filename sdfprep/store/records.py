"""The JSON records of a build, typed and versioned: shard records, the manifest, the scale factor.

Each record is a dataclass with ``to_dict`` (what is written, JSON-ready) and ``from_dict``
(what is read back, schema-checked). A file written by a newer sdfprep, with a format version
this one does not know, is refused with a message that says so; a file that is not the
record it claims to be is a :class:`~sdfprep.errors.DatasetError` naming the file and the
first field that is wrong. Nothing here reads shards (:mod:`sdfprep.store.shard`) or decides
what to build (:mod:`sdfprep.pipeline`).

On disk (``docs/format.md``):

* ``shards/shard-NNNNN.json``: :class:`ShardRecord`, one :class:`SampleEntry` per input id;
* ``manifest.json``: :class:`Manifest`, the shard records gathered: per-sample columns, the
  shards with their hashes, counts, the filter chain and the scale factor;
* ``scale_factors.json``: :class:`ScaleSummary`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path, PurePosixPath

import numpy as np

from .._records import check_list, is_kind, read_json, show
from .._records import field as typed
from ..errors import DatasetError

MANIFEST_FORMAT = "sdfprep-manifest"
#: Manifest versions this sdfprep reads (it writes the last). 2: sessions 1-3 onward.
MANIFEST_VERSIONS = (2,)
RECORD_FORMAT = "sdfprep-shard-record"
#: Shard record versions this sdfprep reads (it writes the last). Records written before the
#: version field existed read as version 1 (same fields).
RECORD_VERSIONS = (1,)
SCALE_FORMAT = "sdfprep-scale-factors"
SCALE_VERSIONS = (1,)

#: Largest files read back (bytes; parsing takes a few times as much memory). A manifest holds
#: ~1 kB per input sample (a million samples: ~1 GB); a shard record a few hundred samples.
MANIFEST_MAX_BYTES = 1 << 30
RECORD_MAX_BYTES = 64 << 20
SCALE_MAX_BYTES = 1 << 20

#: Per-sample status values.
STATUSES = ("kept", "rejected", "failed")
#: Per-sample manifest columns every reader relies on (all the same length).
MANIFEST_COLUMNS = ("id", "status", "reason", "shard", "row")
#: Further per-sample manifest columns (None where a sample has no value).
MANIFEST_EXTRA_COLUMNS = ("inside_radius", "mesh_radius", "seconds", "twins_object",
                          "inside_fraction", "wrist_discrepancy", "mano_fit_error", "flag",
                          "warnings", "object_model_id")

SCALE_DEFINITION = ("1 / max over kept samples of the largest distance from the wrist "
                    "(MANO joint 0) of a sampled point with sdf_hand < 0 or sdf_obj < 0")


def check_relative(name, where: str) -> str:
    """``name`` as a file inside the build: a relative POSIX path without ``..``.

    Raises
    ------
    DatasetError
        Naming ``where``: an absolute name or one that climbs out of the build would make a
        reader open (and an export write) a file elsewhere.
    """
    if not isinstance(name, str) or not name:
        raise DatasetError(f"{where}: shard file {name!r} is not a file name")
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or "\\" in name or Path(name).is_absolute():
        raise DatasetError(f"{where}: shard file {name!r} is not inside the build")
    return name


def _check_version(d: dict, fmt: str, versions: tuple, where: str, what: str,
                   legacy: int | None = None) -> int:
    got_fmt = d.get("format", fmt if legacy is not None else None)
    if got_fmt != fmt:
        raise DatasetError(f"{where}: not {what} (format {got_fmt!r}, expected {fmt!r})")
    v = d.get("format_version", legacy)
    if not isinstance(v, int) or isinstance(v, bool):
        raise DatasetError(f"{where}: {what} without an integer format_version ({v!r})")
    if v not in versions:
        newer = v > max(versions)
        raise DatasetError(
            f"{where}: {what} format version {v} is "
            + (f"newer than this sdfprep reads ({max(versions)}); upgrade sdfprep"
               if newer else f"not supported (this sdfprep reads {list(versions)}); rebuild it "
                             "(same command with --overwrite)"))
    return v


def _read_json(path: Path, what: str, limit: int):
    """JSON from ``path`` through the bounded reader (:func:`sdfprep._records.read_json`: at
    most ``limit`` bytes, UTF-8, nested at most 32 deep, no duplicate keys), or a
    DatasetError naming the file (missing, unreadable, not JSON)."""
    if not path.exists() and not path.is_symlink():
        raise DatasetError(f"{path}: no {what}")
    return read_json(path, what, limit=limit)


#: Typed manifest columns: item type and, for a per-sample list, its length (None: a scalar).
#: Every item may also be null (a sample that did not get that far).
_COLUMN_KINDS = {"status": (str, None), "shard": (int, None), "row": (int, None),
                 "inside_radius": (float, None), "mesh_radius": (float, None),
                 "seconds": (float, None),
                 "wrist_discrepancy": (float, None), "mano_fit_error": (float, None),
                 "twins_object": (int, 5), "inside_fraction": (float, 2),
                 "flag": (str, None), "object_model_id": (str, None)}

#: List-valued fields of a sample entry: item type and length.
_ENTRY_LISTS = {"contact": (float, 5), "double_sided_object": (float, 3),
                "twins_object": (int, 5), "inside_fraction": (float, 2)}


@dataclass
class SampleEntry:
    """One input sample in a shard record: what happened to it and the filters' measurements.

    Attributes
    ----------
    id : str
        Dataset sample id (ObMan frame stem, DexYCB toolkit index).
    status : {"kept", "rejected", "failed"}
    reason : str
        ``"<filter key>: <why>"`` for a rejection, the error message for a failure, "" if kept.
    row : int
        Row in the shard (kept), else -1.
    seconds : float or None
        Wall time spent on the sample.
    inside_radius, mesh_radius : float or None
        Metres, wrist frame: the largest distance from the wrist of a sampled inside point,
        and of a hand or object vertex (the scale factor's inputs).
    contact : list of 5 float or None
        Mesh distance (m), vertex distance (m), intersecting (0/1), hand and object
        penetration depths (m).
    double_sided_object : list of 3 float or None
        Wrong-observation ratio, bad-triangle ratio, tested (0/1).
    twins_object : list of 5 int or None
        Twin sets, two-sided sets, reoriented faces, dropped faces, sheet faces.
    inside_fraction : list of 2 float or None
        Fraction of near-surface points inside the hand and the object.
    wrist_discrepancy : float or None
        Metres: the dataset's wrist joint against the wrist of its own MANO hand.
    mano_fit_error : float or None
        Metres: RMS vertex residual of the recovered MANO pose (ObMan; 0 for DexYCB).
    flag : str
        For a sample kept because it is on the build's id list (``--ids``): the reason the
        first filter that would have rejected it gives; "" otherwise.
    warnings : list of str or None
        The reader's first-run insurance notes (``"<key>: <what>"``), e.g. ObMan's
        ``object_scale_mismatch``.
    object_model_id : str or None
        The object model of every sample the reader loaded, kept or not (ObMan
        ``shapenet/<synset>/<model>``, DexYCB ``ycb/<name>``); None for a sample rejected
        before loading (DexYCB's prefilter) or that failed to load.
    """

    id: str
    status: str
    reason: str = ""
    row: int = -1
    seconds: float | None = None
    inside_radius: float | None = None
    mesh_radius: float | None = None
    contact: list | None = None
    double_sided_object: list | None = None
    twins_object: list | None = None
    inside_fraction: list | None = None
    wrist_discrepancy: float | None = None
    mano_fit_error: float | None = None
    flag: str = ""
    warnings: list | None = None
    object_model_id: str | None = None

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d, where: str) -> SampleEntry:
        """A sample entry checked field by field (type, range, list lengths); unknown
        fields are ignored. DatasetError naming ``where`` and the field."""
        if not isinstance(d, dict):
            raise DatasetError(f"{where}: a sample entry is a JSON {type(d).__name__}")
        sid = typed(d, "id", str, where=f"{where}: a sample entry")
        at = f"{where}: sample {show(sid)}"
        status = typed(d, "status", str, where=at, choices=STATUSES)
        row = typed(d, "row", int, where=at, default=-1,
                    min=0 if status == "kept" else -1)
        kw = {"id": sid, "status": status, "row": row,
              "reason": typed(d, "reason", str, where=at, default=""),
              "flag": typed(d, "flag", str, where=at, default="", none=True) or ""}
        for name in ("seconds", "inside_radius", "mesh_radius", "wrist_discrepancy",
                     "mano_fit_error"):
            kw[name] = typed(d, name, float, where=at, default=None, none=True, finite=False)
        for name, (kind, n) in _ENTRY_LISTS.items():
            kw[name] = typed(d, name, list, where=at, default=None, none=True)
            if kw[name] is not None:
                check_list([kw[name]], kind, where=at, name=name, length=n)
        kw["warnings"] = typed(d, "warnings", list, where=at, default=None, none=True)
        if kw["warnings"] is not None:
            check_list(kw["warnings"], str, where=at, name="warnings")
        kw["object_model_id"] = typed(d, "object_model_id", str, where=at, default=None,
                                      none=True)
        return cls(**kw)

    @property
    def reason_key(self) -> str:
        """The filter key of a rejection (``"no_contact"``), "" otherwise."""
        from ..filters import reason_key

        return reason_key(self.reason) if self.status == "rejected" else ""


@dataclass
class ShardRecord:
    """The record of one shard task (``shards/shard-NNNNN.json``).

    Attributes
    ----------
    shard_index : int
    file : str or None
        The shard file relative to the build (``shards/shard-00000.h5``); None when the shard
        could not be written (``unfinished``).
    sha256 : str or None
        The shard file's sha256 (whole file).
    bytes : int
        The shard file's size.
    config_hash : str
        The build configuration the shard was made with.
    ids : list of str
        The chunk of input ids, in order.
    samples : list of SampleEntry
        One per id, same order.
    sdfprep_version : str
    unfinished : bool
        In memory only: every sample failed because the shard could not be built.
    file_id : list of int or None
        In memory only: ``[st_dev, st_ino]`` of the file this record describes, so the driver
        can tell whether another writer replaced it (never stored).
    """

    shard_index: int
    file: str | None
    sha256: str | None
    bytes: int
    config_hash: str
    ids: list
    samples: list
    sdfprep_version: str = ""
    unfinished: bool = False
    file_id: list | None = field(default=None, compare=False)

    def to_dict(self) -> dict:
        return {"format": RECORD_FORMAT, "format_version": RECORD_VERSIONS[-1],
                "shard_index": self.shard_index, "file": self.file, "sha256": self.sha256,
                "bytes": self.bytes, "config_hash": self.config_hash, "ids": list(self.ids),
                "samples": [s.to_dict() for s in self.samples],
                "sdfprep_version": self.sdfprep_version}

    @classmethod
    def from_dict(cls, d, where: str) -> ShardRecord:
        if not isinstance(d, dict):
            raise DatasetError(f"{where}: a shard record is a JSON object, not "
                               f"{type(d).__name__}")
        _check_version(d, RECORD_FORMAT, RECORD_VERSIONS, where, "a shard record", legacy=1)
        idx = typed(d, "shard_index", int, where=where, min=0)
        ids = check_list(typed(d, "ids", list, where=where), str, where=where, name="ids")
        samples = typed(d, "samples", list, where=where)
        entries = [SampleEntry.from_dict(s, where) for s in samples]
        if [e.id for e in entries] != ids:
            raise DatasetError(f"{where}: the record's samples do not match its ids")
        return cls(shard_index=idx, file=check_relative(d.get("file"), where),
                   sha256=typed(d, "sha256", str, where=where, default=None, none=True),
                   bytes=typed(d, "bytes", int, where=where, default=0, none=True, min=0) or 0,
                   config_hash=typed(d, "config_hash", str, where=where, default=""),
                   ids=ids, samples=entries,
                   sdfprep_version=typed(d, "sdfprep_version", str, where=where, default=""))

    @classmethod
    def load(cls, path) -> ShardRecord:
        path = Path(path)
        return cls.from_dict(_read_json(path, "shard record", RECORD_MAX_BYTES), str(path))

    @classmethod
    def failed(cls, index: int, ids: list, config_hash: str, why: str) -> ShardRecord:
        """A shard that could not be written: every sample failed with ``why``."""
        return cls(shard_index=index, file=None, sha256=None, bytes=0, config_hash=config_hash,
                   ids=list(ids), samples=[SampleEntry(s, "failed", why) for s in ids],
                   unfinished=True)

    def count(self) -> dict:
        c = dict.fromkeys(STATUSES, 0)
        for s in self.samples:
            c[s.status] += 1
        return c


@dataclass
class ScaleSummary:
    """The dataset scale factor (AlignSDF's ``SdfScaleFactor``) and its distribution.

    Definition (AlignSDF's author): the inverse of the largest distance from the wrist of any
    point inside the hand or the object, over the whole split.

    Attributes
    ----------
    dataset, split : str
    scale_factor : float or None
        1 / ``max_inside_radius_m``; None for a build that kept nothing.
    max_inside_radius_m : float or None
    samples : int
        Kept samples it is computed over.
    per_sample_scale_quantiles : dict
        Quantiles ``q0`` ... ``q1`` of the per-sample factors ``1 / r_i`` (the dataset's factor
        is their minimum).
    per_sample_inside_radius_m : dict
        min, median, max of ``r_i`` (metres).
    mesh_vertex_scale_factor : float or None
        The same over hand and object vertices: an upper bound independent of sampling.
    """

    dataset: str
    split: str
    scale_factor: float | None
    samples: int = 0
    max_inside_radius_m: float | None = None
    per_sample_scale_quantiles: dict = field(default_factory=dict)
    per_sample_inside_radius_m: dict = field(default_factory=dict)
    mesh_vertex_scale_factor: float | None = None
    definition: str = SCALE_DEFINITION

    @classmethod
    def from_radii(cls, dataset: str, split: str, inside_radii, mesh_radii) -> ScaleSummary:
        """From the kept samples' ``inside_radius`` and ``mesh_radius`` (metres)."""
        inside_radii = np.asarray(inside_radii, float)
        mesh_radii = np.asarray(mesh_radii, float)
        if len(inside_radii) == 0:
            return cls(dataset, split, None,
                       definition="1 / max distance from the wrist of a point inside hand or "
                                  "object")
        per_sample = 1.0 / inside_radii
        return cls(
            dataset, split, float(1.0 / inside_radii.max()), samples=int(len(inside_radii)),
            max_inside_radius_m=float(inside_radii.max()),
            per_sample_scale_quantiles={f"q{q:g}": float(np.quantile(per_sample, q))
                                        for q in (0.0, 0.001, 0.01, 0.1, 0.5, 0.9, 1.0)},
            per_sample_inside_radius_m={"min": float(inside_radii.min()),
                                        "median": float(np.median(inside_radii)),
                                        "max": float(inside_radii.max())},
            mesh_vertex_scale_factor=(float(1.0 / mesh_radii.max()) if len(mesh_radii)
                                      else None))

    def to_dict(self) -> dict:
        d = {"format": SCALE_FORMAT, "format_version": SCALE_VERSIONS[-1],
             "dataset": self.dataset, "split": self.split, "scale_factor": self.scale_factor,
             "samples": self.samples, "definition": self.definition}
        if self.scale_factor is not None:
            d.update(max_inside_radius_m=self.max_inside_radius_m,
                     per_sample_scale_quantiles=self.per_sample_scale_quantiles,
                     per_sample_inside_radius_m=self.per_sample_inside_radius_m,
                     mesh_vertex_scale_factor=self.mesh_vertex_scale_factor)
        return d

    @classmethod
    def from_dict(cls, d, where: str) -> ScaleSummary:
        if not isinstance(d, dict):
            raise DatasetError(f"{where}: unreadable scale factor (a JSON {type(d).__name__})")
        _check_version(d, SCALE_FORMAT, SCALE_VERSIONS, where, "a scale factor file", legacy=1)
        sf = d.get("scale_factor")
        if sf is not None and (isinstance(sf, bool) or not isinstance(sf, (int, float))
                               or not np.isfinite(sf) or sf <= 0):
            raise DatasetError(f"{where}: unreadable scale factor ({sf!r} is not a positive "
                               "number)")
        kw = {"scale_factor": None if sf is None else float(sf)}
        for name in ("dataset", "split", "definition"):
            kw[name] = typed(d, name, str, where=where, default=getattr(cls, name, ""))
        kw["samples"] = typed(d, "samples", int, where=where, default=0, min=0)
        for name in ("max_inside_radius_m", "mesh_vertex_scale_factor"):
            kw[name] = typed(d, name, float, where=where, default=None, none=True, min=0)
        for name in ("per_sample_scale_quantiles", "per_sample_inside_radius_m"):
            values = typed(d, name, dict, where=where, default={})
            for key in values:
                typed(values, key, float, where=f"{where}: {name}", finite=False)
            kw[name] = values
        return cls(**kw)

    @classmethod
    def load(cls, path) -> ScaleSummary:
        path = Path(path)
        return cls.from_dict(_read_json(path, "scale factor file (scale_factors.json)",
                                        SCALE_MAX_BYTES),
                             str(path))


@dataclass
class ManifestShard:
    """A shard as the manifest lists it."""

    index: int
    file: str
    sha256: str
    bytes: int
    samples: int

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class Manifest:
    """``manifest.json``: every input sample of a build, the shards, counts and scale factor.

    Attributes
    ----------
    dataset, split, config_hash, sdfprep_version : str
    config : dict
        The resolved :class:`~sdfprep.pipeline.config.BuildConfig` (as JSON).
    counts : dict
        ``{"total", "kept", "rejected": {filter key: n}, "failed"}``.
    scale_factor : float or None
    filter_chain : list of [step, samples remaining]
    shards : list of ManifestShard
    samples : dict of column name -> list
        Per-sample columns of equal length, in input order: :data:`MANIFEST_COLUMNS`
        (``shard`` is -1 unless kept) and :data:`MANIFEST_EXTRA_COLUMNS`.
    format_version : int
    id_list : dict or None
        A build restricted to a published list (``--ids``): the list's path, form, kind,
        count, digest, how many of its ids the split holds (``in_split``) and the others
        (``missing``).
    """

    dataset: str
    split: str
    config_hash: str
    config: dict
    counts: dict
    scale_factor: float | None
    filter_chain: list
    shards: list
    samples: dict
    sdfprep_version: str = ""
    format_version: int = MANIFEST_VERSIONS[-1]
    id_list: dict | None = None

    def to_dict(self) -> dict:
        d = {"format": MANIFEST_FORMAT, "format_version": self.format_version,
             "sdfprep_version": self.sdfprep_version, "dataset": self.dataset,
             "split": self.split, "config_hash": self.config_hash, "config": self.config,
             "counts": self.counts, "scale_factor": self.scale_factor,
             "filter_chain": self.filter_chain,
             "shards": [s.to_dict() for s in self.shards], "samples": self.samples}
        if self.id_list is not None:
            d["id_list"] = self.id_list
        return d

    def __len__(self) -> int:
        return len(self.samples["id"])

    def kept(self) -> list[tuple[str, int, int]]:
        """``(sample id, shard index, row)`` of every kept sample, in manifest order."""
        c = self.samples
        return [(sid, sh, r) for sid, st, sh, r in zip(c["id"], c["status"], c["shard"],
                                                       c["row"], strict=True) if st == "kept"]

    def shard_files(self) -> dict[int, str]:
        """Shard index -> file relative to the build."""
        return {s.index: s.file for s in self.shards}

    @classmethod
    def from_dict(cls, m, where: str) -> Manifest:
        """Schema-check a parsed manifest.

        Raises
        ------
        DatasetError
            Not an object, an unknown format or version, no ``samples`` columns of equal
            length, a column item of the wrong type (:data:`_COLUMN_KINDS`; ``id`` and
            ``reason`` strings, ``warnings`` lists of strings), no ``shards`` list of
            ``{index, file, sha256, bytes, samples}`` of their types with a plain relative
            file name, a status other than kept/rejected/failed, a kept sample without an
            integer shard and row >= 0, ``counts`` not integers >= 0, ``filter_chain`` not
            ``[step, samples]`` pairs, a ``scale_factor`` that is not a positive number or
            null. The message names ``where`` and the field.
        """
        def bad(why):
            return DatasetError(f"{where}: not a valid sdfprep manifest ({why})")

        if not isinstance(m, dict):
            raise bad(f"a JSON {type(m).__name__}, not an object")
        version = _check_version(m, MANIFEST_FORMAT, MANIFEST_VERSIONS, where, "the manifest")
        cols = m.get("samples")
        if not isinstance(cols, dict) or any(not isinstance(cols.get(c), list)
                                             for c in MANIFEST_COLUMNS):
            raise bad(f"'samples' must hold the columns {', '.join(MANIFEST_COLUMNS)}")
        lengths = {len(v) for v in cols.values() if isinstance(v, list)}
        if len(lengths) != 1:
            raise bad("the 'samples' columns differ in length")
        at = f"{where}: samples"
        for name in MANIFEST_EXTRA_COLUMNS:
            if name in cols and not isinstance(cols[name], list):
                raise bad(f"column {name!r} is {show(cols[name])}, not a list")
        check_list(cols["id"], str, where=at, name="id")
        check_list(cols["reason"], str, where=at, name="reason")
        for name, (kind, n) in _COLUMN_KINDS.items():
            if name in cols:
                check_list(cols[name], kind, where=at, name=name, none=True, length=n)
        for i, w in enumerate(cols.get("warnings") or ()):
            if w is not None and not (isinstance(w, list) and all(isinstance(x, str)
                                                                  for x in w)):
                raise bad(f"warnings[{i}] is {show(w)}, not a list of strings")
        shards = typed(m, "shards", list, where=where)
        listed = []
        for i, s in enumerate(shards):
            if not isinstance(s, dict):
                raise bad(f"shards[{i}] is {show(s)}, not an object")
            sw = f"{where}: shards[{i}]"
            try:
                file = check_relative(s.get("file"), where)
            except DatasetError:
                raise bad(f"shard file {show(s.get('file'))} is not inside the build") from None
            listed.append(ManifestShard(
                typed(s, "index", int, where=sw, min=0), file,
                typed(s, "sha256", str, where=sw, default=""),
                typed(s, "bytes", int, where=sw, default=0, min=0),
                typed(s, "samples", int, where=sw, default=0, min=0)))
        for sid, st, sh, row in zip(*(cols[c] for c in ("id", "status", "shard", "row")),
                                    strict=True):
            if st not in STATUSES:
                raise bad(f"sample {show(sid)} has status {show(st)}")
            # shard and row are integers or null (the column check above)
            if st == "kept" and (sh is None or row is None or sh < 0 or row < 0):
                raise bad(f"kept sample {show(sid)} has shard {show(sh)}, row {show(row)}")
        counts = m.get("counts")
        if not isinstance(counts, dict):
            raise bad("no 'counts' object")
        cw = f"{where}: counts"
        for name in ("total", "kept", "failed"):
            typed(counts, name, int, where=cw, default=0, min=0)
        rejected = typed(counts, "rejected", dict, where=cw, default={})
        for key in rejected:
            typed(rejected, key, int, where=f"{cw}: rejected", min=0)
        chain = typed(m, "filter_chain", list, where=where, default=None, none=True) or []
        for i, step in enumerate(chain):
            if not (isinstance(step, list) and len(step) == 2 and isinstance(step[0], str)
                    and is_kind(step[1], int)):
                raise bad(f"filter_chain[{i}] is {show(step)}, not [step, samples]")
        sf = typed(m, "scale_factor", float, where=where, default=None, none=True)
        if sf is not None and sf <= 0:
            raise bad(f"scale_factor {show(sf)} is not positive")
        id_list = m.get("id_list")
        return cls(dataset=typed(m, "dataset", str, where=where, default=""),
                   split=typed(m, "split", str, where=where, default=""),
                   config_hash=typed(m, "config_hash", str, where=where, default=""),
                   config=typed(m, "config", dict, where=where, default=None, none=True) or {},
                   counts=counts, scale_factor=sf, filter_chain=chain, shards=listed,
                   samples=cols,
                   sdfprep_version=typed(m, "sdfprep_version", str, where=where, default=""),
                   format_version=version,
                   id_list=id_list if isinstance(id_list, dict) else None)

    @classmethod
    def load(cls, out_dir) -> Manifest:
        """The manifest of the build in ``out_dir``, schema-checked (see :meth:`from_dict`)."""
        path = Path(out_dir) / "manifest.json"
        if not path.exists():
            raise DatasetError(f"{out_dir}: no manifest.json (not an sdfprep build, or "
                               "unfinished)")
        return cls.from_dict(_read_json(path, "manifest", MANIFEST_MAX_BYTES), str(path))


#: Largest ``build.json`` read back (bytes): sdfprep writes a few kB.
BUILD_JSON_MAX_BYTES = 16 << 20
#: Known keys of ``build.json``'s ``reader`` (the reader's ``describe()``) and
#: ``reader_options`` (its ``output_options()``), with their kinds: a path or option of
#: another type would reach a reader's configuration.
_READER_KINDS = {"obman_root": str, "shapenet_root": str, "mano_root": str,
                 "dexycb_root": str, "hand_labels": str, "hand_labels_sha256": str,
                 "split": str, "setup": str, "subset": str, "wrist_cap": str, "sides": list,
                 "strict": bool, "frame_step": int}


def read_build_json(path, error=DatasetError) -> dict:
    """``build.json`` (a build's identity: dataset, split, configuration and its hash, the
    reader's paths and options), read through the bounded JSON reader and checked field by
    field: ``dataset`` and ``split`` strings, ``format_version`` an integer, ``config`` and
    ``reader`` / ``reader_options`` objects whose known keys have their types (paths are
    strings, ``sides`` a list of strings, ``strict`` a boolean, ``frame_step`` an integer
    >= 1). Returns the parsed object.

    Raises
    ------
    error
        (Default DatasetError.) Missing, too large (16 MiB), not JSON, or a field of the wrong
        type; the message names the file and the field.
    """
    where = str(path)
    d = read_json(path, "build identity (build.json)", limit=BUILD_JSON_MAX_BYTES, error=error)
    if not isinstance(d, dict):
        raise error(f"{where}: a JSON {type(d).__name__}, not an object")
    for name in ("dataset", "split"):
        typed(d, name, str, where=where, error=error)
    typed(d, "format_version", int, where=where, error=error, default=None, none=True)
    for name in ("config_hash", "sdfprep_version", "id_list_sha256"):
        typed(d, name, str, where=where, error=error, default=None, none=True)
    typed(d, "config", dict, where=where, error=error, default=None, none=True)
    for part in ("reader", "reader_options"):
        sub = typed(d, part, dict, where=where, error=error, default=None, none=True) or {}
        at = f"{where}: {part}"
        for key, kind in _READER_KINDS.items():
            typed(sub, key, kind, where=at, error=error, default=None, none=True,
                  min=1 if key == "frame_step" else None)
        if isinstance(sub.get("sides"), list):
            check_list(sub["sides"], str, where=at, name="sides", error=error)
    return d


def load_manifest(out_dir) -> Manifest:
    """:meth:`Manifest.load`."""
    return Manifest.load(out_dir)
