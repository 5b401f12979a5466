"""Fault injection on the local process pool: worker killed, truncated shard, input gone, disk full.

Every test ends with the invariant a user relies on after a rerun: every input sample is
either in exactly one valid shard or recorded as failed (or rejected) with a reason; none is
duplicated, none is missing (``check_output`` plus explicit id accounting from the manifest
and from the shard files themselves). The driver killed mid-build is in ``test_build.py``
(local pool) and ``test_cluster.py`` (Dask).
"""

from __future__ import annotations

import errno
import json
import os
import signal
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from sdfprep.datasets.obman import ObManReader
from sdfprep.geometry.double_sided import DoubleSidedConfig
from sdfprep.pipeline import shard_task as runner
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.stats import check_output
from sdfprep.store import ShardWriter, open_shard
from sdfprep.synthetic.obman import write_synthetic_obman

from .pipeline_fixtures import ToyReader

FAST = DoubleSidedConfig(views=20, resolution=100)
CFG = BuildConfig(shard_size=2, double_sided=FAST)
N = 8  # 4 shards of 2


# ------------------------------------------------------------------------ shared helpers
def content_hashes(out) -> dict:
    hashes = {}
    for p in sorted(Path(out, "shards").glob("*.h5")):
        with open_shard(p) as f:
            hashes[p.name] = f.attrs["content_sha256"]
    return hashes


def assert_accounted(out, ids) -> dict:
    """The invariant after a (re)run; returns {id: (status, reason)}."""
    out = Path(out)
    res = check_output(out)
    assert res["ok"], res["problems"]
    m = json.loads((out / "manifest.json").read_text())
    cols = m["samples"]
    assert Counter(cols["id"]) == Counter(ids), "every input id exactly once in the manifest"
    status = {i: (st, r)
              for i, st, r in zip(cols["id"], cols["status"], cols["reason"], strict=True)}
    # the shard files themselves: every kept id stored exactly once, nothing else stored
    stored = Counter()
    for s in m["shards"]:
        with open_shard(out / s["file"]) as f:
            stored.update(x.decode() for x in f["samples/sample_id"][:])
    kept = {i for i, (st, _) in status.items() if st == "kept"}
    assert set(stored) == kept and all(n == 1 for n in stored.values())
    on_disk = {p.name for p in (out / "shards").glob("*.h5")}
    assert on_disk == {Path(s["file"]).name for s in m["shards"]}, "no orphan shard file"
    for i, (st, r) in status.items():
        assert st in ("kept", "rejected", "failed")
        assert st == "kept" or r, f"{i} {st} without a reason"
    assert not list((out / "shards").glob("*.tmp*"))
    return status


@dataclass
class KillingReader(ToyReader):
    """Loading ``kill_id`` SIGKILLs the worker process (never the driver).

    With ``marker``, only while that file does not exist (it is created first): the first
    attempt dies, the retry succeeds. Without it, every attempt dies.
    """

    kill_id: str = ""
    marker: str | None = None
    driver_pid: int = 0

    def load(self, sample_id, with_image=True):
        if sample_id == self.kill_id and os.getpid() != self.driver_pid:
            if self.marker is None or not os.path.exists(self.marker):
                if self.marker:
                    Path(self.marker).write_text("killed once")
                os.kill(os.getpid(), signal.SIGKILL)
        return super().load(sample_id, with_image)


def killing_reader(**kw) -> KillingReader:
    return KillingReader(n=N, driver_pid=os.getpid(), **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted build of the toy data (in process)."""
    out = tmp_path_factory.mktemp("reference")
    run_build(ToyReader(n=N), CFG, out, workers=1)
    return out, content_hashes(out)


# ------------------------------------------------------------------ worker killed mid-shard
def test_worker_killed_once_is_retried(reference, tmp_path):
    ref_out, ref = reference
    reader = killing_reader(kill_id=ToyReader(n=N).sample_ids()[3],
                            marker=str(tmp_path / "killed"))
    report = run_build(reader, CFG, tmp_path / "out", workers=2)
    assert (tmp_path / "killed").exists(), "the worker was not killed"
    assert report.failed == 0 and report.shards_built == 4
    assert_accounted(tmp_path / "out", reader.sample_ids())
    assert content_hashes(tmp_path / "out") == ref


def test_worker_always_killed_only_the_culprit_fails(reference, tmp_path):
    """A sample that kills its process every time (issue 12, finding 1): the shard is retried
    sample by sample, so only the culprit is failed, naming the signal and its files."""
    ref_out, ref = reference
    ids = ToyReader(n=N).sample_ids()
    reader = killing_reader(kill_id=ids[2])  # shard 1 = ids[2:4]
    out = tmp_path / "out"
    report = run_build(reader, CFG, out, workers=2, retries=1)
    status = assert_accounted(out, ids)
    st, why = status[ids[2]]
    assert st == "failed" and "killed by SIGKILL (9)" in why, why
    assert status[ids[3]][0] != "failed", status[ids[3]]  # the innocent neighbour is built
    assert report.failed == 1 and report.shards_built == 4
    # the other shards, in flight when the pool broke, are built as in the reference
    assert {k: v for k, v in content_hashes(out).items() if k != "shard-00001.h5"} == \
        {k: v for k, v in ref.items() if k != "shard-00001.h5"}
    # rerun with a reader that no longer kills, after fixing the input: all as the reference
    report = run_build(ToyReader(n=N), CFG, out, workers=2, retry_failed=True)
    assert report.shards_reused == 3 and report.shards_built == 1 and report.failed == 0
    assert_accounted(out, ids)
    assert content_hashes(out) == ref


# ------------------------------------------------------------------ truncated shard file
@pytest.mark.parametrize("verify", [True, False])
def test_truncated_shard_is_rebuilt(reference, tmp_path, verify):
    ref_out, ref = reference
    out = tmp_path / "out"
    run_build(ToyReader(n=N), CFG, out, workers=1)
    with open(out / "shards/shard-00002.h5", "r+b") as fh:
        fh.truncate(1000)  # e.g. a copy interrupted, a node lost while syncing
    # a half-written temporary of a writer that died
    (out / "shards/shard-00003.h5.tmp-4242-deadbeef.tmp").write_bytes(b"half")
    res = check_output(out)
    assert not res["ok"]
    assert any("shard-00002" in p for p in res["problems"])
    assert any("leftover temporary" in p for p in res["problems"])
    report = run_build(ToyReader(n=N), CFG, out, workers=1, verify=verify)
    assert report.shards_built == 1 and report.shards_reused == 3
    assert_accounted(out, ToyReader(n=N).sample_ids())
    assert content_hashes(out) == ref


# ------------------------------------------------------------------ input unreadable mid-build
class VanishingObManReader(ObManReader):
    """Loading ``trigger`` deletes one later sample's meta file and truncates another's."""

    def __init__(self, config, trigger, delete, corrupt):
        super().__init__(config)
        self.trigger, self.delete, self.corrupt = trigger, delete, corrupt

    def __getstate__(self):
        return {**super().__getstate__(), "faults": (self.trigger, self.delete, self.corrupt)}

    def __setstate__(self, state):
        super().__setstate__(state)
        self.trigger, self.delete, self.corrupt = state["faults"]

    def load(self, sample_id, with_image=True):
        if sample_id == self.trigger:
            meta = Path(self.config.split_dir) / "meta"
            (meta / f"{self.delete}.pkl").unlink(missing_ok=True)
            p = meta / f"{self.corrupt}.pkl"
            if p.exists():
                p.write_bytes(p.read_bytes()[:40])
        return super().load(sample_id, with_image)


def test_input_unreadable_mid_build(tmp_path):
    syn = write_synthetic_obman(tmp_path / "data", n_samples=6, seed=3, with_images=False)
    ids = list(syn.ids)
    cfg = BuildConfig(shard_size=3, double_sided=FAST, embed_images=False)
    reader = VanishingObManReader(syn.config(), trigger=ids[0], delete=ids[1], corrupt=ids[2])
    out = tmp_path / "out"
    report = run_build(reader, cfg, out, workers=2)
    status = assert_accounted(out, ids)
    assert status[ids[1]][0] == "failed" and f"{ids[1]}" in status[ids[1]][1]
    assert status[ids[2]][0] == "failed" and f"{ids[2]}" in status[ids[2]][1]
    for sid in ids[:1] + ids[3:]:  # the rest is built (or rejected as the generator says)
        want = "rejected" if syn.samples[sid].expected_rejected else "kept"
        assert status[sid][0] == want, (sid, status[sid])
    assert report.failed == 2
    # rerun: the corrupt sample stays failed with its reason. The deleted one is no longer
    # part of the split (ObMan's split is the listing of meta/), so the ids of every shard
    # after it shift and those shards are rebuilt; the manifest accounts for the new split.
    now = ObManReader(syn.config()).sample_ids()
    assert now == ids[:1] + ids[2:]
    report = run_build(ObManReader(syn.config()), cfg, out, workers=1)
    assert report.failed == 1
    again = assert_accounted(out, now)
    assert again == {i: status[i] for i in now}


# ------------------------------------------------------------------ output disk full
class FullDiskWriter(ShardWriter):
    """The shard writer with a disk that fills up during the second sample of shard 0."""

    full = True

    def add(self, outcome):
        if FullDiskWriter.full and self.file.attrs["shard_index"] == 0 and self.n == 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.tmp))
        return super().add(outcome)


@pytest.mark.parametrize("workers", [1, 2])
def test_disk_full_shard_failed_then_rerun_completes(reference, tmp_path, monkeypatch, workers):
    ref_out, ref = reference
    ids = ToyReader(n=N).sample_ids()
    out = tmp_path / "out"
    monkeypatch.setattr(runner, "ShardWriter", FullDiskWriter)  # pool workers fork: inherited
    report = run_build(ToyReader(n=N), CFG, out, workers=workers)
    status = assert_accounted(out, ids)  # includes: no .tmp left behind
    for sid in ids[0:2]:
        st, why = status[sid]
        assert st == "failed" and "No space left on device" in why, why
    assert report.failed == 2 and report.shards_built == 3
    assert not (out / "shards/shard-00000.h5").exists()
    assert not (out / "shards/shard-00000.json").exists()
    FullDiskWriter.full = False  # space is freed
    try:
        report = run_build(ToyReader(n=N), CFG, out, workers=workers)
    finally:
        FullDiskWriter.full = True
    assert report.shards_built == 1 and report.shards_reused == 3 and report.failed == 0
    assert_accounted(out, ids)
    assert content_hashes(out) == ref
