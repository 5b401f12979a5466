"""Builds on a real Dask cluster (LocalCluster, worker processes): same shards, faults survived.

The cluster runs with ``distributed.scheduler.allowed-failures = 0`` so that a worker death
surfaces at once as ``KilledWorker`` and sdfprep's own retry policy is what is tested (see
``sdfprep/pipeline/scheduling.py``).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from sdfprep.datasets.obman import ObManReader
from sdfprep.errors import ConfigError, MissingDependencyError
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.run import run_build
from sdfprep.pipeline.scheduling import make_executor
from sdfprep.synthetic.obman import write_synthetic_obman

from .pipeline_fixtures import ToyReader
from .test_faults import CFG, FAST, N, assert_accounted, content_hashes, killing_reader

distributed = pytest.importorskip("distributed", reason="pip install -e '.[dev]' (distributed)")
dask = pytest.importorskip("dask")

ROOT = Path(__file__).resolve().parents[1]
OBMAN_CFG = BuildConfig(shard_size=2, double_sided=FAST)


@pytest.fixture(scope="module")
def cluster():
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=":0", silence_logs=logging.ERROR) as c:
            yield c


@pytest.fixture(scope="module")
def toy_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("toy_ref")
    run_build(ToyReader(n=N), CFG, out, workers=1)
    return content_hashes(out)


@pytest.fixture(scope="module")
def obman(tmp_path_factory):
    """A synthetic ObMan tree and its local-pool build (2 processes)."""
    root = tmp_path_factory.mktemp("obman_cluster")
    syn = write_synthetic_obman(root / "data", n_samples=8, seed=4)
    out = root / "local"
    run_build(ObManReader(syn.config()), OBMAN_CFG, out, workers=2)
    return syn, out


def wait_idle(out, quiet=1.0, limit=60.0):
    """Wait until no temporary file has appeared in ``out/shards`` for ``quiet`` seconds."""
    t_end = time.time() + limit
    last = time.time()
    while time.time() < t_end and time.time() - last < quiet:
        if list(Path(out, "shards").glob("*.tmp*")):
            last = time.time()
        time.sleep(0.05)


def test_dask_build_identical_to_local_pool(cluster, obman, tmp_path):
    syn, local = obman
    out = tmp_path / "dask"
    report = run_build(ObManReader(syn.config()), OBMAN_CFG, out,
                       scheduler=cluster.scheduler_address)
    assert report.shards_built == 4 and report.failed == 0
    assert_accounted(out, syn.ids)
    # point data bit for bit (the files differ in the stored per-sample timings)
    assert content_hashes(out) == content_hashes(local)
    m_dask = json.loads((out / "manifest.json").read_text())
    m_local = json.loads((local / "manifest.json").read_text())
    for key in ("id", "status", "reason", "shard", "row"):
        assert m_dask["samples"][key] == m_local["samples"][key]
    assert m_dask["scale_factor"] == m_local["scale_factor"]


def test_cli_scheduler_file(cluster, obman, tmp_path):
    from sdfprep.cli.main import cli

    syn, local = obman
    sched = tmp_path / "scheduler.json"
    # what `dask scheduler --scheduler-file` writes, reduced to what a client reads
    # (Client.write_scheduler_file fails on this distributed after tasks with tuple keys)
    sched.write_text(json.dumps({"type": "Scheduler", "address": cluster.scheduler_address}))
    out = tmp_path / "cli"
    res = CliRunner().invoke(cli, [
        "build-obman", "--obman-root", str(syn.obman_root), "--shapenet-root",
        str(syn.shapenet_root), "--mano-root", str(syn.mano_root), "--out", str(out),
        "--shard-size", "2", "--double-sided-views", "20", "--double-sided-resolution", "100",
        "--limit", "4", "--scheduler-file", str(sched)])
    assert res.exit_code == 0, res.output
    assert_accounted(out, syn.ids[:4])
    ref = content_hashes(local)
    assert content_hashes(out) == {k: ref[k] for k in ("shard-00000.h5", "shard-00001.h5")}


def test_dask_worker_killed_once_is_retried(cluster, toy_reference, tmp_path):
    reader = killing_reader(kill_id=ToyReader(n=N).sample_ids()[5],
                            marker=str(tmp_path / "killed"))
    out = tmp_path / "out"
    report = run_build(reader, CFG, out, scheduler=cluster.scheduler_address)
    assert (tmp_path / "killed").exists(), "the worker was not killed"
    assert report.failed == 0
    assert_accounted(out, reader.sample_ids())
    assert content_hashes(out) == toy_reference


def test_dask_worker_always_killed_only_the_culprit_fails(cluster, toy_reference, tmp_path):
    """A sample that kills every Dask worker that builds it: after the first loss the shard
    is retried sample by sample, so only the culprit fails, with the signal named."""
    ids = ToyReader(n=N).sample_ids()
    out = tmp_path / "out"
    report = run_build(killing_reader(kill_id=ids[4]), CFG, out,  # shard 2 = ids[4:6]
                       scheduler=cluster.scheduler_address, retries=1)
    status = assert_accounted(out, ids)
    st, why = status[ids[4]]
    assert st == "failed" and "killed by SIGKILL (9)" in why, why
    assert all(status[s][0] != "failed" for s in ids[:4] + ids[5:])
    assert report.failed == 1
    # the other shards were built once and are the reference ones
    got = content_hashes(out)
    assert got == {k: v for k, v in toy_reference.items() if k != "shard-00002.h5"} | {
        "shard-00002.h5": got["shard-00002.h5"]}
    # rerun once the cause is gone: only that shard is built
    report = run_build(ToyReader(n=N), CFG, out, scheduler=cluster.scheduler_address,
                       retry_failed=True)
    assert report.shards_built == 1 and report.shards_reused == 3 and report.failed == 0
    assert_accounted(out, ids)
    assert content_hashes(out) == toy_reference


def test_dask_driver_killed_and_rerun(cluster, toy_reference, tmp_path):
    """SIGKILL the driver mid-build; the cluster lives on; a new driver completes the build."""
    target = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        from tests.pipeline_fixtures import ToyReader
        from sdfprep.pipeline.config import BuildConfig
        from sdfprep.pipeline.run import run_build
        from sdfprep.geometry.double_sided import DoubleSidedConfig
        run_build(ToyReader(n={N}), BuildConfig(shard_size=2, double_sided=DoubleSidedConfig(
                  views=20, resolution=100)), {str(target)!r},
                  scheduler={cluster.scheduler_address!r})
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 120
    while time.time() < deadline and not list(target.glob("shards/shard-*.json")):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (target / "manifest.json").exists(), "build finished before the kill"
    # tasks of the dead driver may still be running on the workers: let them end (they
    # would be harmless, see test below, but the reuse count would vary)
    wait_idle(target)
    report = run_build(ToyReader(n=N), CFG, target, scheduler=cluster.scheduler_address)
    # some shards were finished by the dead driver, and some were left for the new one
    assert report.shards_reused >= 1 and report.shards_built >= 1 and report.failed == 0
    assert_accounted(target, ToyReader(n=N).sample_ids())
    assert content_hashes(target) == toy_reference


def test_no_worker_does_not_hang(tmp_path):
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0",
                                  silence_logs=logging.ERROR) as empty:
        t = time.time()
        report = run_build(ToyReader(n=4), CFG, tmp_path / "out",
                           scheduler=empty.scheduler_address, worker_timeout=3)
        assert time.time() - t < 30
    assert report.failed == 4
    status = assert_accounted(tmp_path / "out", ToyReader(n=4).sample_ids())
    assert all("no Dask worker connected" in why for _, why in status.values())


def test_scheduler_errors_are_typed(tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="not both"):
        run_build(ToyReader(n=2), CFG, tmp_path / "a", scheduler="tcp://x:1",
                  scheduler_file="f.json")
    with pytest.raises(ConfigError, match="does not exist"):
        run_build(ToyReader(n=2), CFG, tmp_path / "b", scheduler_file=str(tmp_path / "no.json"))
    with pytest.raises(ConfigError, match="cannot connect"):
        with make_executor("tcp://127.0.0.1:9", connect_timeout=1):
            pass
    from sdfprep import _optional

    _optional.require.cache_clear()
    monkeypatch.setitem(sys.modules, "distributed", None)  # not installed
    try:
        with pytest.raises(MissingDependencyError, match="distributed"):
            with make_executor("tcp://127.0.0.1:9"):
                pass
    finally:
        _optional.require.cache_clear()


def test_local_build_never_imports_dask(tmp_path):
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        import sdfprep.cli.main
        from tests.pipeline_fixtures import ToyReader
        from sdfprep.pipeline.config import BuildConfig
        from sdfprep.pipeline.run import run_build
        from sdfprep.geometry.double_sided import DoubleSidedConfig
        r = run_build(ToyReader(n=2), BuildConfig(shard_size=1, double_sided=DoubleSidedConfig(
                      views=20, resolution=100)), {str(tmp_path / "out")!r}, workers=2)
        assert r.kept == 2, r
        bad = sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed"))
        assert not bad, bad
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr
