"""Running a build: which shards to build, on which executor, then the manifest and scale factor.

The output directory's files are named in :class:`sdfprep.store.layout.BuildLayout`, its
records typed in :mod:`sdfprep.store.records`.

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
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from .._files import LockHeld, atomic_write_json, is_empty_dir, lock_directory
from ..errors import ConfigError
from ..filters import filter_chain
from ..store.layout import LOCK, MARKER, TOP_FILES, BuildLayout
from ..store.records import (
    MANIFEST_COLUMNS,
    MANIFEST_EXTRA_COLUMNS,
    Manifest,
    ManifestShard,
    ScaleSummary,
    ShardRecord,
    read_build_json,
)
from ..tolerances import (
    PAPER_SCALE_FACTOR_MIN_SAMPLES,
    PAPER_SCALE_FACTOR_WARN,
    PAPER_SCALE_FACTORS,
)
from .config import FORMAT_VERSION, BuildConfig, config_hash
from .scheduling import DEFAULT_WORKER_TIMEOUT, make_executor, run_shard_tasks
from .shard_task import _write_json, valid_record

log = logging.getLogger(__name__)

__all__ = ["LOCK", "MARKER", "BuildReport", "filter_chain", "run_build"]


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


def _compare_with_paper(dataset: str, factor: float | None, kept: int | None = None) -> None:
    """Warn when a full split's scale factor is far from the one AlignSDF hard-codes
    (``kept``: the split's kept samples; fewer than PAPER_SCALE_FACTOR_MIN_SAMPLES are not
    compared)."""
    paper = PAPER_SCALE_FACTORS.get(dataset)
    if paper is None or not factor:
        return
    if kept is not None and kept < PAPER_SCALE_FACTOR_MIN_SAMPLES:
        log.debug("%s: %d kept samples, too few to compare the scale factor with the paper's",
                  dataset, kept)
        return
    rel = factor / paper - 1.0
    if abs(rel) > PAPER_SCALE_FACTOR_WARN:
        log.warning("%s: the split's scale factor %.4f differs from the paper's %.4f by "
                    "%+.1f %% (more than %.0f %%): models trained with AlignSDF's hard-coded "
                    "value see differently scaled SDFs; `sdfprep stats` names the samples "
                    "that set it", dataset, factor, paper, 100 * rel,
                    100 * PAPER_SCALE_FACTOR_WARN)


def _reader_options(reader) -> dict:
    options = getattr(reader, "output_options", None)
    return dict(options()) if options is not None else {}


def _chunks(ids: list[str], size: int) -> list[list[str]]:
    return [ids[i:i + size] for i in range(0, len(ids), size)]


def run_build(reader, config: BuildConfig, out_dir, *, workers: int = 1, limit: int | None = None,
              id_list=None,
              overwrite: bool = False, verify: bool = True,
              progress: Callable[[int, int, dict], None] | None = None,
              executor: cf.Executor | None = None, retries: int = 2, scheduler: str | None = None,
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
        Only the first ``limit`` ids of the split (after ``id_list``).
    id_list : sdfprep.datasets.idlists.IdList, optional
        Build exactly the split's samples this published list names (in the split's
        order); its digest is part of the build's identity and its description (with the
        listed ids the split lacks) goes into the manifest. Pair it with
        ``BuildConfig(flag_only=True)`` to build listed samples a filter would reject.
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
                      executor=executor, retries=retries, id_list=id_list,
                      scheduler=scheduler, scheduler_file=scheduler_file,
                      worker_timeout=worker_timeout, retry_failed=retry_failed)
    finally:
        lock.release()


def _build(reader, config: BuildConfig, out: Path, t0: float, *, workers, limit, overwrite,
           verify, progress, executor, retries, scheduler, scheduler_file, id_list,
           worker_timeout, retry_failed) -> BuildReport:
    """:func:`run_build` once ``out`` is claimed and locked."""
    layout = BuildLayout(out)
    layout.create()
    ids = list(reader.sample_ids())
    listed = None
    if id_list is not None:
        from ..datasets.idlists import restrict_ids

        ids, missing = restrict_ids(ids, id_list, dataset=reader.dataset)
        listed = {**id_list.describe(), "in_split": len(ids), "missing": list(missing)}
        if missing:
            log.warning("%d of the %d listed ids are not in %s %s (first: %s)", len(missing),
                        len(id_list.ids), reader.dataset, reader.split, missing[0])
    if limit is not None:
        ids = ids[:limit]
    identity = {"format_version": FORMAT_VERSION, "dataset": reader.dataset,
                "split": reader.split, "config": config.to_dict(),
                # the reader settings that change the output (SampleReader.output_options)
                "reader_options": _reader_options(reader)}
    if id_list is not None:
        identity["id_list_sha256"] = id_list.digest()
    chash = config_hash(identity)
    build_json = layout.build_json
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
        rec = valid_record(layout, k, chunk, chash, verify)
        if rec is not None and retry_failed and rec.count()["failed"]:
            # forget the record (the shard file is replaced when the rebuild is published)
            layout.record_path(k).unlink(missing_ok=True)
            rec = None
        if rec is not None:
            records[k] = rec
        else:
            todo.append(k)
    reused = len(records)
    done = sum(len(r.ids) for r in records.values())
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
        records[rec.shard_index] = rec
        done += len(rec.ids)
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
        records[k] = ShardRecord.failed(k, chunks[k], chash, why)
    report = _write_manifest(out, reader, records, len(chunks), chash, identity, listed)
    if limit is None and id_list is None:
        _compare_with_paper(reader.dataset, report.scale_factor, report.kept)
    report.shards_built = len(todo) - len(failed_shards)
    report.shards_reused = reused
    report.seconds = time.perf_counter() - t0
    return report


def _claim_output(out: Path):
    """Refuse a directory sdfprep does not own, lock it, and mark it as a build.

    Returns the held :class:`~sdfprep._files.DirectoryLock` (the caller releases it).
    """
    layout = BuildLayout(out)
    marker = layout.marker
    try:
        # the lock file and a marker being written by a build starting at the same time
        empty = is_empty_dir(out, lambda name: name == LOCK or name.startswith(MARKER + "."))
    except NotADirectoryError:
        raise ConfigError(f"--out {out} exists and is not a directory") from None
    legacy = (not empty and not marker.exists() and layout.build_json.is_file()
              and layout.shards_dir.is_dir())
    if not empty and not marker.is_file() and not legacy:
        raise ConfigError(
            f"{out} is not empty and is not an sdfprep build (no {MARKER} marker); refusing "
            "to write into it: give a new or empty directory as --out")
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = lock_directory(layout.lock)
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
        return read_build_json(path, error=ConfigError)
    except ConfigError as e:
        if overwrite:
            log.warning("%s is unreadable (%s); overwriting the build", path, e)
            return {}
        raise ConfigError(f"{e}; the build's identity is corrupt: rerun with --overwrite to "
                          "replace this build, or use another output directory") from None


def _clear_build(out: Path) -> None:
    """Delete what a build wrote (``--overwrite``): shard files, records and their
    temporaries in ``shards/``, the manifest and scale files. Anything else stays."""
    layout = BuildLayout(out)
    left = []
    for p in sorted(layout.shards_dir.iterdir()):
        if ((layout.is_shard_file(p.name) or layout.is_shard_temporary(p.name))
                and (p.is_symlink() or not p.is_dir())):
            p.unlink(missing_ok=True)
        else:
            left.append(p.name)
    for name in TOP_FILES:
        (out / name).unlink(missing_ok=True)
        for stale in out.glob(f"{name}.tmp-*"):
            stale.unlink(missing_ok=True)
    if left:
        log.warning("overwrite: left %d entr%s in %s that sdfprep did not write: %s", len(left),
                    "y" if len(left) == 1 else "ies", layout.shards_dir, ", ".join(left))


def _remove_temporaries(out: Path) -> None:
    """Delete half-written shard files and records (``shard-NNNNN.h5.tmp*``,
    ``shard-NNNNN.json.tmp*``) in ``out/shards``: none can still be published. Other files
    are not sdfprep's and stay.

    At the start of a run they are left by a killed build; at the end by workers that died
    mid-shard. A task the driver has lost that is still writing on a cluster then fails its
    rename, which is harmless: its shard was resubmitted.
    """
    layout = BuildLayout(out)
    for stale in layout.shards_dir.glob("*.tmp*"):
        if layout.is_shard_temporary(stale.name) and (stale.is_symlink() or not stale.is_dir()):
            log.debug("removing the temporary file %s", stale)
            stale.unlink(missing_ok=True)


def _check_published(out: Path, records: dict, chunks, chash: str, failed: dict) -> None:
    """Shards built in this run must still be the files their records describe.

    A task the driver lost (its worker vanished from the scheduler) may still finish on a
    cluster and rename its own copy over the resubmitted one: same samples, different file
    bytes (timings). Then the record on disk, if it matches the file, is taken instead.
    """
    layout = BuildLayout(out)
    for k, rec in list(records.items()):
        file_id, rec.file_id = rec.file_id, None
        if file_id is None:
            continue
        try:
            st = layout.resolve(rec.file).stat()
            same = [st.st_dev, st.st_ino] == file_id
        except OSError:
            same = False
        if same:
            continue
        other = valid_record(layout, k, chunks[k], chash, verify=True)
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
        for status, n in r.count().items():
            c[status] += n
    return c


def _write_manifest(out: Path, reader, records: dict, n_chunks: int, chash: str,
                    identity: dict, listed: dict | None = None) -> BuildReport:
    layout = BuildLayout(out)
    cols = {k: [] for k in (*MANIFEST_COLUMNS, *MANIFEST_EXTRA_COLUMNS)}
    rejected: dict[str, int] = {}
    failures = []
    shards = []
    for k in range(n_chunks):
        rec = records[k]
        if rec.file:
            shards.append(ManifestShard(k, rec.file, rec.sha256, rec.bytes, rec.count()["kept"]))
        for s in rec.samples:
            cols["id"].append(s.id)
            cols["status"].append(s.status)
            cols["reason"].append(s.reason)
            cols["shard"].append(k if s.status == "kept" else -1)
            cols["row"].append(s.row)
            for name in MANIFEST_EXTRA_COLUMNS:
                cols[name].append(getattr(s, name))
            if s.status == "rejected":
                rejected[s.reason_key] = rejected.get(s.reason_key, 0) + 1
            elif s.status == "failed":
                failures.append((s.id, s.reason))
    kept = cols["status"].count("kept")
    kept_entries = [s for k in range(n_chunks) for s in records[k].samples if s.status == "kept"]
    scale = ScaleSummary.from_radii(
        reader.dataset, reader.split,
        [s.inside_radius for s in kept_entries if s.inside_radius],
        [s.mesh_radius for s in kept_entries if s.mesh_radius])
    manifest = Manifest(
        dataset=reader.dataset, split=reader.split, config_hash=chash,
        config=identity["config"],
        counts={"total": len(cols["id"]), "kept": kept, "rejected": rejected,
                "failed": len(failures)},
        scale_factor=scale.scale_factor,
        filter_chain=filter_chain(len(cols["id"]), rejected, len(failures)),
        shards=shards, samples=cols, sdfprep_version=__version__, id_list=listed)
    _write_json(layout.manifest, manifest.to_dict())
    _write_json(layout.scale_factors, scale.to_dict())
    return BuildReport(str(out), len(cols["id"]), kept, rejected, len(failures), 0, 0,
                       scale.scale_factor, 0.0, failures)


