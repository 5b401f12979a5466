"""One shard task: build the samples of a fixed chunk of ids into one shard file and its record.

A task receives the (picklable) reader, the config and the ids; it writes the shard and its
record and returns the record: no meshes cross process boundaries. It is idempotent: run twice
(a resubmission, or Dask recomputing a lost result), it returns the shard already published.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import time
from pathlib import Path

from .. import __version__
from .._files import Target, atomic_write_json
from ..errors import DatasetError, SdfprepError
from ..geometry.double_sided import DoubleSidedCache
from ..store.layout import BuildLayout
from ..store.records import SampleEntry, ShardRecord
from ..store.shard import ShardWriter, file_sha256
from .config import BuildConfig
from .sample import SampleOutcome, process_sample

log = logging.getLogger(__name__)

_worker_caches: dict[str, DoubleSidedCache] = {}


def _write_json(path: Path, payload) -> None:
    # atomic_write's temporary name is unique: several hosts may write the same shard's record
    # (a rerun while workers of a killed driver finish their task); the last rename wins, whole
    atomic_write_json(path, payload, indent=1, sort_keys=True)


def _entry(outcome: SampleOutcome, row: int) -> SampleEntry:
    m = outcome.measures
    return SampleEntry(
        id=outcome.sample_id, status=outcome.status, reason=outcome.reason, row=row,
        seconds=round(outcome.seconds, 4), inside_radius=m.get("inside_radius"),
        mesh_radius=m.get("mesh_radius"), contact=m.get("contact"),
        double_sided_object=m.get("double_sided_object"), twins_object=m.get("twins_object"),
        inside_fraction=m.get("inside_fraction"),
        wrist_discrepancy=_float_or_none(m.get("wrist_discrepancy")),
        mano_fit_error=_float_or_none(m.get("mano_fit_error")), flag=m.get("flag") or "",
        warnings=m.get("warnings") or None, object_model_id=m.get("object_model_id"))


def _float_or_none(x):
    return None if x is None else float(x)


def _one_sample(reader, sid: str, config: BuildConfig, cache, threads) -> SampleOutcome:
    """Prefilter, load and process one sample; errors become a failed outcome."""
    try:
        # cheap dataset filters first (DexYCB: hand side, invalid frames)
        why = reader.prefilter(sid) if hasattr(reader, "prefilter") else None
        if why is not None:
            return SampleOutcome(sid, "rejected", why)
        sample = reader.load(sid, with_image=config.embed_images)
        return process_sample(sample, config, cache, threads=threads)
    except SdfprepError as exc:
        return SampleOutcome(sid, "failed", str(exc))
    except MemoryError:
        return SampleOutcome(sid, "failed", "out of memory while building this sample (an "
                                            "input declares more data than this machine has)")
    except Exception as exc:  # a bug or an unexpected input: record it, go on
        log.debug("sample %s failed", sid, exc_info=True)
        return SampleOutcome(sid, "failed", f"{type(exc).__name__}: {exc}")


def _in_child(reader, sid: str, config: BuildConfig, cache, threads) -> SampleOutcome:
    """:func:`_one_sample` in a forked child process, so that a crash (a signal: SIGSEGV from
    a native library on a hostile file, SIGKILL from the OOM killer) loses only this sample.

    The child sends its outcome back through a pipe (pickled) and exits without running any
    cleanup of the parent's state (``os._exit``).
    """
    import pickle
    import signal

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 0
        try:
            os.close(r)
            data = pickle.dumps(_one_sample(reader, sid, config, cache, threads),
                                protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(w, "wb") as fh:
                fh.write(data)
        except BaseException:  # noqa: BLE001 - the child must never return into the parent
            code = 70
        finally:
            os._exit(code)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        data = fh.read()
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        files = getattr(reader, "input_files", None)
        named = ", ".join(files(sid)) if files is not None else "see the dataset reader"
        return SampleOutcome(sid, "failed", f"the process building this sample was killed by "
                                            f"{name} ({sig}); its input files: {named}")
    try:
        return pickle.loads(data)
    except Exception:  # noqa: BLE001 - an empty or cut pipe: the child failed to report
        return SampleOutcome(sid, "failed", f"the process building this sample exited with "
                                            f"status {os.WEXITSTATUS(status)} without a result")


def build_shard(reader, config: BuildConfig, index: int, ids: list[str], out_dir: str,
                chash: str, threads: int | None = 1, isolate: bool = False) -> ShardRecord:
    """Build one shard (runs in a worker process). Returns the shard's record.

    The file is written under a unique temporary name (``shard-XXXXX.h5.tmp-<pid>-<random>``,
    itself staged by :class:`~sdfprep.store.shard.ShardWriter` as ``...tmp``), fsynced and renamed
    to ``shard-XXXXX.h5``; then the record ``shard-XXXXX.json`` is written the same way. Two
    writers of one shard (a task lost by the driver but still running on a cluster, and its
    resubmission) never write to the same file.

    With ``isolate`` (a retry after the shard's worker died), each sample is built in a
    forked child process: a sample whose process dies by a signal is recorded failed, with
    the signal and its input files named, and the others are built.
    """
    layout = BuildLayout(out_dir)
    shard_path = layout.shard_path(index)
    # Idempotent: a task run twice (a resubmission of a task the driver lost that finished
    # after all, or Dask recomputing a result lost with its worker) returns the shard
    # already published instead of writing it again.
    done = valid_record(layout, index, ids, chash, verify=True)
    if done is not None:
        st = shard_path.stat()
        log.info("shard %d is already built; returning its record", index)
        done.file_id = [st.st_dev, st.st_ino]
        return done
    # the folders this task writes into, checked again where it runs (another host, later)
    target = Target(layout.root, create=False)
    target.dir(layout.shards_dir.relative_to(layout.root), create=False)
    target.dir(layout.double_sided_cache.relative_to(layout.root), create=False)
    cache_dir = str(layout.double_sided_cache)
    cache = _worker_caches.get(cache_dir)
    if cache is None:
        cache = _worker_caches[cache_dir] = DoubleSidedCache(cache_dir, config.double_sided)
    staging = shard_path.with_name(
        f"{shard_path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    attrs = {"dataset": reader.dataset, "split": reader.split, "shard_index": index,
             "config_json": json.dumps(config.to_dict(), sort_keys=True), "config_hash": chash}
    writer = ShardWriter(staging, attrs, precision=config.precision,
                         compression=config.compression,
                         compression_level=config.compression_level)
    entries = []
    try:
        for sid in ids:
            t0 = time.perf_counter()
            run = _in_child if isolate and hasattr(os, "fork") else _one_sample
            outcome = run(reader, sid, config, cache, threads)
            outcome.seconds = outcome.seconds or (time.perf_counter() - t0)
            row = -1
            if outcome.status == "kept":
                outcome.stored.seconds = outcome.seconds
                try:
                    row = writer.add(outcome.stored)
                except ValueError as exc:  # refused before anything was written (NaN, sizes)
                    outcome = SampleOutcome(sid, "failed", f"not stored: {exc}",
                                            seconds=outcome.seconds)
            entries.append(_entry(outcome, row))
            if outcome.status == "failed":
                log.warning("sample %s failed: %s", sid, outcome.reason)
            elif outcome.status == "rejected":
                log.debug("sample %s rejected: %s", sid, outcome.reason)
        digest = writer.close()
    except BaseException:
        writer.abort()
        raise
    try:
        os.replace(staging, shard_path)
        st = shard_path.stat()
    except BaseException:
        staging.unlink(missing_ok=True)
        raise
    # which file this record describes (not stored): the driver checks it is still the one
    record = ShardRecord(shard_index=index, file=layout.shard_file(index), sha256=digest,
                         bytes=st.st_size, config_hash=chash, ids=list(ids), samples=entries,
                         sdfprep_version=__version__, file_id=[st.st_dev, st.st_ino])
    _write_json(layout.record_path(index), record.to_dict())
    return record


def valid_record(layout: BuildLayout, index: int, ids: list[str], chash: str,
                 verify: bool) -> ShardRecord | None:
    """Shard ``index``'s record if the shard is finished for this configuration and these
    ids (its file present, of the recorded size and, with ``verify``, sha256); else None."""
    rec_path = layout.record_path(index)
    if not rec_path.exists():
        return None
    try:
        rec = ShardRecord.load(rec_path)
    except DatasetError as exc:
        log.warning("%s; rebuilding the shard", exc)
        return None
    if rec.config_hash != chash or rec.ids != list(ids):
        return None
    h5 = layout.resolve(rec.file)
    try:
        size = h5.stat().st_size
    except OSError:
        return None
    if rec.bytes and size != rec.bytes:  # truncated: even unverified
        log.warning("shard %s has %d bytes, its record says %d; rebuilding it", h5, size,
                    rec.bytes)
        return None
    try:
        if verify and file_sha256(h5) != rec.sha256:
            log.warning("shard %s does not match its recorded hash; rebuilding it", h5)
            return None
    except DatasetError as exc:  # not a regular file
        log.warning("%s; rebuilding the shard", exc)
        return None
    return rec
