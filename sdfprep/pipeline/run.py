"""Running a build: which shards to build, on which executor, then the manifest and scale factor.

Output directory::

    OUT/build.json              what is being built: dataset, split, reader and build config + hash
    OUT/shards/shard-00000.h5   samples (see docs/format.md), final once renamed from a
                                unique temporary name (shard-00000.h5.tmp-<pid>-<random>)
    OUT/shards/shard-00000.json the shard's status record: every input id, status, row, sha256
    OUT/cache/double_sided/     per-model double-sided results (content-hashed JSON)
    OUT/manifest.json           every input sample with status, reason, shard, row; shard hashes
    OUT/scale_factors.json      the dataset's scale factor and its per-sample distribution
    OUT/.sdfprep-build          marker: this directory is an sdfprep build (format, version, time)
    OUT/.sdfprep-lock           advisory lock (``flock``) held by the driver while a build runs

The unit of work is a shard: a fixed, contiguous chunk of the split's ids (``shard_size``
of them), so the assignment is deterministic and a rerun knows exactly which shards are done.
A task receives the (picklable) reader, the config and the ids; it writes the shard and its
record and returns the record: no meshes cross process boundaries. A rerun verifies each
finished shard (record present, same config hash and ids, file sha256 matches) and rebuilds only
the others; stale ``*.tmp*`` files (of killed workers) are removed.

sdfprep owns only what it writes: a first build refuses a non-empty directory without the
marker, ``--overwrite`` deletes only shard files, records, their temporaries and the manifest
and scale files (anything else is left, with a warning), and one build at a time runs in a
directory (the driver holds ``.sdfprep-lock``; workers and Dask tasks do not).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from .._files import LockHeld, atomic_write_json, is_empty_dir, lock_directory
from ..errors import ConfigError
from .config import FORMAT_VERSION, BuildConfig, config_hash
from .scheduling import DEFAULT_WORKER_TIMEOUT, make_executor, run_shard_tasks
from .shard_task import _valid_record, _write_json, shard_name

log = logging.getLogger(__name__)

#: The file that makes a directory an sdfprep build; written when a build starts.
MARKER = ".sdfprep-build"
#: The advisory lock file a running build holds (``fcntl.flock``, POSIX only).
LOCK = ".sdfprep-lock"
#: What a build writes in ``shards/``: shards, their records, and their temporaries.
_SHARD_FILE = re.compile(r"shard-[0-9]{5,}\.(h5|json)")
_SHARD_TEMP = re.compile(r"shard-[0-9]{5,}\.(h5|json)\.tmp.*")
#: What a build writes at the top of ``OUT`` that ``--overwrite`` replaces.
_TOP_FILES = ("manifest.json", "scale_factors.json")


@dataclass
class BuildReport:
    """Summary of a build run (also what ``manifest.json`` aggregates)."""

    out_dir: str
    total: int
    kept: int
    rejected: dict
    failed: int
    shards_built: int
    shards_reused: int
    scale_factor: float | None
    seconds: float
    failures: list = field(default_factory=list)

    @property
    def n_rejected(self) -> int:
        return int(sum(self.rejected.values()))


def _reason_key(reason: str) -> str:
    return reason.split(":", 1)[0] if reason else ""


def _chunks(ids: list[str], size: int) -> list[list[str]]:
    return [ids[i:i + size] for i in range(0, len(ids), size)]


def run_build(reader, config: BuildConfig, out_dir, *, workers: int = 1, limit: int | None = None,
              overwrite: bool = False, verify: bool = True,
              progress: Callable[[int, int, dict], None] | None = None,
              executor: cf.Executor | None = None, reader_options: dict | None = None,
              retries: int = 2, scheduler: str | None = None,
              scheduler_file: str | None = None,
              worker_timeout: float = DEFAULT_WORKER_TIMEOUT,
              retry_failed: bool = False) -> BuildReport:
    """Build (or resume) a sharded output directory from a reader.

    Parameters
    ----------
    reader : SampleReader
        Picklable dataset reader (ObMan, DexYCB, ...).
    config : BuildConfig
    out_dir : path
    workers : int
        Worker processes (one native thread each); 1 runs the shards in this process
        (:class:`~sdfprep.pipeline.scheduling.InlineExecutor`).
    limit : int, optional
        Only the first ``limit`` ids of the split.
    overwrite : bool
        Replace an output built with a different configuration, or whose ``build.json`` is
        unreadable (otherwise ConfigError). Only what sdfprep wrote is deleted: the shard
        files and records (``shards/shard-NNNNN.h5``, ``.json``, their ``*.tmp*``),
        ``manifest.json`` and ``scale_factors.json``; anything else in ``shards/`` is left
        (with a warning listing it).
    verify : bool
        Check finished shards' sha256 before reusing them.
    progress : callable(done, total, counts), optional
        Called after each shard.
    executor : concurrent.futures.Executor, optional
        Run shard tasks on this executor instead of a local process pool (one from
        :func:`~sdfprep.pipeline.scheduling.make_executor`, or any ``Executor``: one without
        ``restart()`` cannot recover from ``BrokenProcessPool``).
    reader_options : dict, optional
        Reader settings that change the output (hashed with the build config; paths are not).
    retry_failed : bool
        Rebuild finished shards that recorded failed samples (after the inputs were fixed);
        by default a finished shard is kept as it is, failures included.
    retries : int
        How many times a shard whose worker was lost (killed, preempted, out of memory) is
        resubmitted before all its samples are recorded as failed with the reason. Errors a
        task raises itself (a full disk) are not retried: the shard is recorded as failed
        and a rerun builds it.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): shard tasks run on that cluster.
        Needs ``distributed`` (``pip install 'sdfprep[cluster]'``); see docs/cluster.md.
    scheduler_file : str, optional
        A Dask scheduler file on a shared filesystem, instead of ``scheduler``.
    worker_timeout : float
        Dask only: seconds with no worker connected before the remaining shards are recorded
        as failed (the build never waits forever).

    Notes
    -----
    ``out_dir`` must be new, empty, or an sdfprep build: the marker ``OUT/.sdfprep-build`` is
    written when a build starts, and a non-empty directory without it is refused (nothing is
    written into it). A build from before the marker existed (``build.json`` and ``shards/``
    present) is accepted and gets the marker. While the build runs, this process holds an
    advisory lock on ``OUT/.sdfprep-lock`` (non-blocking ``fcntl.flock``, released at the end,
    also on errors; skipped where ``fcntl`` is missing, e.g. Windows): a second build on the
    same directory fails at once instead of deleting the first one's temporaries.

    Raises
    ------
    ConfigError
        Another configuration in ``out_dir`` (without ``overwrite``), an unreadable
        ``build.json`` (without ``overwrite``), a non-empty ``out_dir`` that is not an sdfprep
        build, another build running in ``out_dir``, both ``scheduler`` and
        ``scheduler_file``, or no reachable scheduler.
    """
    if executor is not None and (scheduler or scheduler_file):
        raise ConfigError("give either an executor or a Dask scheduler, not both")
    if scheduler and scheduler_file:
        raise ConfigError("give either --scheduler or --scheduler-file, not both")
    t0 = time.perf_counter()
    out = Path(out_dir)
    lock = _claim_output(out)
    try:
        return _build(reader, config, out, t0, workers=workers, limit=limit,
                      overwrite=overwrite, verify=verify, progress=progress,
                      executor=executor, reader_options=reader_options, retries=retries,
                      scheduler=scheduler, scheduler_file=scheduler_file,
                      worker_timeout=worker_timeout, retry_failed=retry_failed)
    finally:
        lock.release()


def _build(reader, config: BuildConfig, out: Path, t0: float, *, workers, limit, overwrite,
           verify, progress, executor, reader_options, retries, scheduler, scheduler_file,
           worker_timeout, retry_failed) -> BuildReport:
    """:func:`run_build` once ``out`` is claimed and locked."""
    (out / "shards").mkdir(parents=True, exist_ok=True)
    (out / "cache" / "double_sided").mkdir(parents=True, exist_ok=True)
    ids = list(reader.sample_ids())
    if limit is not None:
        ids = ids[:limit]
    identity = {"format_version": FORMAT_VERSION, "dataset": reader.dataset,
                "split": reader.split, "config": config.to_dict(),
                "reader_options": reader_options or {}}
    chash = config_hash(identity)
    build_json = out / "build.json"
    if build_json.exists():
        old = _read_build_json(build_json, overwrite)
        if old.get("config_hash") != chash:
            if not overwrite:
                why = (f"format version {old.get('format_version')}, this sdfprep writes "
                       f"{FORMAT_VERSION}" if old.get("format_version") != FORMAT_VERSION
                       else "another configuration")
                raise ConfigError(
                    f"{out} holds a build with {why} (hash "
                    f"{str(old.get('config_hash', '?'))[:12]} != {chash[:12]}); use a new "
                    f"output directory or --overwrite to replace it")
            log.warning("overwriting %s (configuration changed)", out)
            _clear_build(out)
    _write_json(build_json, {**identity, "config_hash": chash, "sdfprep_version": __version__,
                             "reader": getattr(reader, "describe", lambda: {})()})
    _remove_temporaries(out)

    chunks = _chunks(ids, config.shard_size)
    records: dict[int, dict] = {}
    todo = []
    for k, chunk in enumerate(chunks):
        rec = _valid_record(out, k, chunk, chash, verify)
        if rec is not None and retry_failed and any(
                smp["status"] == "failed" for smp in rec["samples"]):
            # forget the record (the shard file is replaced when the rebuild is published)
            (out / "shards" / f"{shard_name(k)}.json").unlink(missing_ok=True)
            rec = None
        if rec is not None:
            records[k] = rec
        else:
            todo.append(k)
    reused = len(records)
    done = sum(len(r["ids"]) for r in records.values())
    dask = bool(scheduler or scheduler_file)
    engine = (f"Dask scheduler {scheduler or scheduler_file}" if dask else
              "a given executor" if executor is not None else f"{workers} worker process(es)")
    log.info("%s %s: %d samples in %d shards (%d reused, %d to build) on %s",
             reader.dataset, reader.split, len(ids), len(chunks), reused, len(todo), engine)
    counts = _count(records.values())
    if progress:
        progress(done, len(ids), counts)

    def finished(rec):
        nonlocal done, counts
        records[rec["shard_index"]] = rec
        done += len(rec["ids"])
        counts = _count(records.values())
        if progress:
            progress(done, len(ids), counts)

    failed_shards: dict[int, str] = {}
    if todo:
        # one loop for every executor: in this process (workers <= 1), a local pool or Dask
        if executor is not None:
            failed_shards = run_shard_tasks(reader, config, chunks, todo, str(out), chash,
                                            executor, finished, retries)
        else:
            with make_executor(scheduler, scheduler_file, workers,
                               worker_timeout=worker_timeout) as ex:
                failed_shards = run_shard_tasks(reader, config, chunks, todo, str(out), chash,
                                                ex, finished, retries)
        _check_published(out, records, chunks, chash, failed_shards)
        # temporaries of tasks whose worker died (or was stopped with a broken pool)
        _remove_temporaries(out)

    # Shards that could not be written: every sample of theirs is failed, with the reason.
    for k, why in failed_shards.items():
        records[k] = {"shard_index": k, "file": None, "sha256": None, "bytes": 0,
                      "config_hash": chash, "ids": chunks[k], "unfinished": True,
                      "samples": [{"id": s, "status": "failed", "reason": why, "row": -1}
                                  for s in chunks[k]]}
    report = _write_manifest(out, reader, records, len(chunks), chash, identity)
    report.shards_built = len(todo) - len(failed_shards)
    report.shards_reused = reused
    report.seconds = time.perf_counter() - t0
    return report


def _claim_output(out: Path):
    """Refuse a directory sdfprep does not own, lock it, and mark it as a build.

    Returns the held :class:`~sdfprep._files.DirectoryLock` (the caller releases it).
    """
    marker = out / MARKER
    try:
        # the lock file and a marker being written by a build starting at the same time
        empty = is_empty_dir(out, lambda name: name == LOCK or name.startswith(MARKER + "."))
    except NotADirectoryError:
        raise ConfigError(f"--out {out} exists and is not a directory") from None
    legacy = (not empty and not marker.exists() and (out / "build.json").is_file()
              and (out / "shards").is_dir())
    if not empty and not marker.is_file() and not legacy:
        raise ConfigError(
            f"{out} is not empty and is not an sdfprep build (no {MARKER} marker); refusing "
            "to write into it: give a new or empty directory as --out")
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = lock_directory(out / LOCK)
    except LockHeld as e:
        raise ConfigError(f"another build is running in {out} ({e.holder or 'pid unknown'}); "
                          "wait for it to finish or use another --out") from None
    try:
        if not marker.is_file():
            if legacy:
                log.info("%s: a build from before the %s marker; marking it", out, MARKER)
            atomic_write_json(marker, {"format": "sdfprep-build",
                                       "format_version": FORMAT_VERSION,
                                       "sdfprep_version": __version__,
                                       "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
                              indent=1)
    except BaseException:
        lock.release()
        raise
    return lock


def _read_build_json(path: Path, overwrite: bool) -> dict:
    """The previous build's identity; ``{}`` (replaced) if unreadable and ``overwrite``."""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(old, dict):
            raise ValueError(f"a JSON {type(old).__name__}, not an object")
    except (OSError, ValueError) as e:  # JSONDecodeError and UnicodeDecodeError included
        if overwrite:
            log.warning("%s is unreadable (%s); overwriting the build", path, e)
            return {}
        raise ConfigError(f"{path} is corrupt ({e}); rerun with --overwrite to replace this "
                          "build, or use another output directory") from None
    return old


def _clear_build(out: Path) -> None:
    """Delete what a build wrote (``--overwrite``): shard files, records and their
    temporaries in ``shards/``, the manifest and scale files. Anything else stays."""
    left = []
    for p in sorted((out / "shards").iterdir()):
        if ((_SHARD_FILE.fullmatch(p.name) or _SHARD_TEMP.fullmatch(p.name))
                and (p.is_symlink() or not p.is_dir())):
            p.unlink(missing_ok=True)
        else:
            left.append(p.name)
    for name in _TOP_FILES:
        (out / name).unlink(missing_ok=True)
        for stale in out.glob(f"{name}.tmp-*"):
            stale.unlink(missing_ok=True)
    if left:
        log.warning("overwrite: left %d entr%s in %s that sdfprep did not write: %s", len(left),
                    "y" if len(left) == 1 else "ies", out / "shards", ", ".join(left))


def _remove_temporaries(out: Path) -> None:
    """Delete half-written shard files and records (``shard-NNNNN.h5.tmp*``,
    ``shard-NNNNN.json.tmp*``) in ``out/shards``: none can still be published. Other files
    are not sdfprep's and stay.

    At the start of a run they are left by a killed build; at the end by workers that died
    mid-shard. A task the driver has lost that is still writing on a cluster then fails its
    rename, which is harmless: its shard was resubmitted.
    """
    for stale in (out / "shards").glob("*.tmp*"):
        if _SHARD_TEMP.fullmatch(stale.name) and (stale.is_symlink() or not stale.is_dir()):
            log.debug("removing the temporary file %s", stale)
            stale.unlink(missing_ok=True)


def _check_published(out: Path, records: dict, chunks, chash: str, failed: dict) -> None:
    """Shards built in this run must still be the files their records describe.

    A task the driver lost (its worker vanished from the scheduler) may still finish on a
    cluster and rename its own copy over the resubmitted one: same samples, different file
    bytes (timings). Then the record on disk, if it matches the file, is taken instead.
    """
    for k, rec in list(records.items()):
        file_id = rec.pop("_file_id", None)
        if file_id is None:
            continue
        try:
            st = (out / rec["file"]).stat()
            same = [st.st_dev, st.st_ino] == file_id
        except OSError:
            same = False
        if same:
            continue
        other = _valid_record(out, k, chunks[k], chash, verify=True)
        if other is not None:
            log.warning("shard %d was replaced by another writer of the same shard; using "
                        "its record", k)
            records[k] = other
        else:
            del records[k]
            failed[k] = ("shard failed: its file was replaced during the build by another "
                         "writer; rerun to rebuild it")
            log.error("shard %d: %s", k, failed[k])


def _count(records) -> dict:
    c = {"kept": 0, "rejected": 0, "failed": 0}
    for r in records:
        for s in r["samples"]:
            c[s["status"]] += 1
    return c


def _write_manifest(out: Path, reader, records: dict, n_chunks: int, chash: str,
                    identity: dict) -> BuildReport:
    cols = {k: [] for k in ("id", "status", "reason", "shard", "row", "inside_radius",
                            "mesh_radius", "seconds", "twins_object", "inside_fraction")}
    rejected: dict[str, int] = {}
    failures = []
    shards = []
    for k in range(n_chunks):
        rec = records[k]
        if rec.get("file"):
            shards.append({"index": k, "file": rec["file"], "sha256": rec["sha256"],
                           "bytes": rec["bytes"],
                           "samples": sum(s["status"] == "kept" for s in rec["samples"])})
        for s in rec["samples"]:
            cols["id"].append(s["id"])
            cols["status"].append(s["status"])
            cols["reason"].append(s["reason"])
            cols["shard"].append(k if s["status"] == "kept" else -1)
            cols["row"].append(s["row"])
            cols["inside_radius"].append(s.get("inside_radius"))
            cols["mesh_radius"].append(s.get("mesh_radius"))
            cols["seconds"].append(s.get("seconds"))
            cols["twins_object"].append(s.get("twins_object"))
            cols["inside_fraction"].append(s.get("inside_fraction"))
            if s["status"] == "rejected":
                key = _reason_key(s["reason"])
                rejected[key] = rejected.get(key, 0) + 1
            elif s["status"] == "failed":
                failures.append((s["id"], s["reason"]))
    kept = cols["status"].count("kept")
    radii = np.array([r for r, st in zip(cols["inside_radius"], cols["status"], strict=True)
                      if st == "kept" and r], float)
    scale = scale_summary(radii, np.array([r for r, st in zip(cols["mesh_radius"], cols["status"],
                                                              strict=True)
                                           if st == "kept" and r], float))
    manifest = {
        "filter_chain": filter_chain(len(cols["id"]), rejected, len(failures)),
        "format": "sdfprep-manifest", "format_version": FORMAT_VERSION,
        "sdfprep_version": __version__, "dataset": reader.dataset, "split": reader.split,
        "config_hash": chash, "config": identity["config"],
        "counts": {"total": len(cols["id"]), "kept": kept, "rejected": rejected,
                   "failed": len(failures)},
        "scale_factor": scale.get("scale_factor"),
        "shards": shards, "samples": cols,
    }
    _write_json(out / "manifest.json", manifest)
    _write_json(out / "scale_factors.json", {"dataset": reader.dataset, "split": reader.split,
                                             **scale})
    return BuildReport(str(out), len(cols["id"]), kept, rejected, len(failures), 0, 0,
                       scale.get("scale_factor"), 0.0, failures)


#: Filters in the order a build applies them, with the label of what survives each.
FILTER_ORDER = (("side", "hand side"), ("invalid_frame", "valid frame"),
                ("no_contact", "contact"), ("double_sided_object", "object double-sided test"),
                ("double_sided_hand", "hand double-sided test"),
                ("no_interior_object", "object has an inside"),
                ("no_interior_hand", "hand has an inside"))


def filter_chain(total: int, rejected: dict, failed: int) -> list:
    """[(step, samples remaining), ...]: the split, then after each filter that removed any."""
    chain = [["input samples", total]]
    left = total
    for key, label in FILTER_ORDER:
        if rejected.get(key):
            left -= rejected[key]
            chain.append([label, left])
    for key, n in rejected.items():  # any other filter a reader may add
        if key not in dict(FILTER_ORDER):
            left -= n
            chain.append([key, left])
    if failed:
        left -= failed
        chain.append(["without errors", left])
    return chain


def scale_summary(inside_radii: np.ndarray, mesh_radii: np.ndarray) -> dict:
    """The dataset scale factor (AlignSDF ``SdfScaleFactor``) and its per-sample distribution.

    Definition (AlignSDF's author): the inverse of the largest distance from the wrist of
    any point inside the hand or the object, over the whole split. ``inside_radii`` are the
    per-sample maxima over sampled inside points (metres); ``mesh_radii`` the per-sample
    maxima over hand and object vertices, an upper bound that does not depend on sampling.
    """
    if len(inside_radii) == 0:
        return {"scale_factor": None, "samples": 0,
                "definition": "1 / max distance from the wrist of a point inside hand or object"}
    per_sample = 1.0 / inside_radii
    return {
        "scale_factor": float(1.0 / inside_radii.max()),
        "max_inside_radius_m": float(inside_radii.max()),
        "samples": int(len(inside_radii)),
        "definition": "1 / max over kept samples of the largest distance from the wrist "
                      "(MANO joint 0) of a sampled point with sdf_hand < 0 or sdf_obj < 0",
        # the dataset factor is the minimum of the per-sample factors 1 / r_i
        "per_sample_scale_quantiles": {f"q{q:g}": float(np.quantile(per_sample, q))
                                       for q in (0.0, 0.001, 0.01, 0.1, 0.5, 0.9, 1.0)},
        "per_sample_inside_radius_m": {"min": float(inside_radii.min()),
                                       "median": float(np.median(inside_radii)),
                                       "max": float(inside_radii.max())},
        "mesh_vertex_scale_factor": float(1.0 / mesh_radii.max()) if len(mesh_radii) else None,
    }
