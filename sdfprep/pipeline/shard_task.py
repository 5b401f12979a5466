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
from .._files import atomic_write_json
from ..errors import SdfprepError
from ..geometry.double_sided import DoubleSidedCache
from ..shards import ShardWriter, file_sha256
from .config import BuildConfig
from .sample import SampleOutcome, process_sample

log = logging.getLogger(__name__)

_worker_caches: dict[str, DoubleSidedCache] = {}


def shard_name(index: int) -> str:
    return f"shard-{index:05d}"


def _write_json(path: Path, payload) -> None:
    # atomic_write's temporary name is unique: several hosts may write the same shard's record
    # (a rerun while workers of a killed driver finish their task); the last rename wins, whole
    atomic_write_json(path, payload, indent=1, sort_keys=True)


def build_shard(reader, config: BuildConfig, index: int, ids: list[str], out_dir: str,
                chash: str, threads: int | None = 1) -> dict:
    """Build one shard (runs in a worker process). Returns the shard's status record.

    The file is written under a unique temporary name (``shard-XXXXX.h5.tmp-<pid>-<random>``,
    itself staged by :class:`~sdfprep.shards.ShardWriter` as ``...tmp``), fsynced and renamed
    to ``shard-XXXXX.h5``; then the record ``shard-XXXXX.json`` is written the same way. Two
    writers of one shard (a task lost by the driver but still running on a cluster, and its
    resubmission) never write to the same file.
    """
    out = Path(out_dir)
    shard_path = out / "shards" / f"{shard_name(index)}.h5"
    # Idempotent: a task run twice (a resubmission of a task the driver lost that finished
    # after all, or Dask recomputing a result lost with its worker) returns the shard
    # already published instead of writing it again.
    done = _valid_record(out, index, ids, chash, verify=True)
    if done is not None:
        st = shard_path.stat()
        log.info("shard %d is already built; returning its record", index)
        return {**done, "_file_id": [st.st_dev, st.st_ino]}
    cache_dir = str(out / "cache" / "double_sided")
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
            try:
                # cheap dataset filters first (DexYCB: hand side, invalid frames)
                why = reader.prefilter(sid) if hasattr(reader, "prefilter") else None
                if why is not None:
                    outcome = SampleOutcome(sid, "rejected", why)
                else:
                    sample = reader.load(sid, with_image=config.embed_images)
                    outcome = process_sample(sample, config, cache, threads=threads)
            except SdfprepError as exc:
                outcome = SampleOutcome(sid, "failed", str(exc))
            except Exception as exc:  # a bug or an unexpected input: record it, go on
                log.debug("sample %s failed", sid, exc_info=True)
                outcome = SampleOutcome(sid, "failed", f"{type(exc).__name__}: {exc}")
            outcome.seconds = outcome.seconds or (time.perf_counter() - t0)
            row = -1
            if outcome.status == "kept":
                try:
                    row = writer.add(outcome)
                except ValueError as exc:  # refused before anything was written (NaN, sizes)
                    outcome = SampleOutcome(sid, "failed", f"not stored: {exc}",
                                            seconds=outcome.seconds)
            m = outcome.meta
            entries.append({
                "id": sid, "status": outcome.status, "reason": outcome.reason, "row": row,
                "seconds": round(outcome.seconds, 4),
                "inside_radius": m.get("inside_radius"), "mesh_radius": m.get("mesh_radius"),
                "contact": m.get("contact"), "double_sided_object": m.get("double_sided_object"),
                "twins_object": m.get("twins_object"), "inside_fraction": m.get("inside_fraction"),
            })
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
    record = {"shard_index": index, "file": f"shards/{shard_name(index)}.h5", "sha256": digest,
              "bytes": st.st_size, "config_hash": chash, "ids": list(ids),
              "samples": entries, "sdfprep_version": __version__}
    _write_json(out / "shards" / f"{shard_name(index)}.json", record)
    # which file this record describes (not stored): the driver checks it is still the one
    return {**record, "_file_id": [st.st_dev, st.st_ino]}


def _valid_record(out: Path, index: int, ids: list[str], chash: str, verify: bool) -> dict | None:
    rec_path = out / "shards" / f"{shard_name(index)}.json"
    if not rec_path.exists():
        return None
    try:
        rec = json.loads(rec_path.read_text())
    except (OSError, ValueError):
        log.warning("shard record %s is unreadable; rebuilding the shard", rec_path)
        return None
    if rec.get("config_hash") != chash or rec.get("ids") != list(ids):
        return None
    h5 = out / rec["file"]
    try:
        size = h5.stat().st_size
    except OSError:
        return None
    if rec.get("bytes") is not None and size != rec["bytes"]:  # truncated: even unverified
        log.warning("shard %s has %d bytes, its record says %d; rebuilding it", h5, size,
                    rec["bytes"])
        return None
    if verify and file_sha256(h5) != rec.get("sha256"):
        log.warning("shard %s does not match its recorded hash; rebuilding it", h5)
        return None
    return rec
