"""Where shard tasks run, and the one loop that drives them.

This process (:class:`InlineExecutor`, one worker), the local process pool
(:class:`LocalPool`) or an existing Dask cluster (:class:`DaskExecutor`): all are
``concurrent.futures.Executor`` objects, so :func:`run_shard_tasks` drives them with one loop.
Each adds what the loop needs to survive lost workers:

``capacity()``
    How many shard tasks to keep in flight (2 x the worker threads), so the driver never
    holds the futures of the whole dataset.
``shares_failures``
    True for the local pool: one dead worker process breaks every task in flight
    (``BrokenProcessPool``) without saying which task killed it. False for Dask: the
    scheduler tells which task was on the worker that died (``KilledWorker``).
``restart()``
    A fresh pool after ``BrokenProcessPool`` (the local pool only).
``n_workers()``
    Workers connected now (Dask only), so a cluster whose workers are all gone does not
    make the build wait forever.

Dask is imported only when a scheduler is given: ``import sdfprep`` and a local build never
import ``distributed``.

Retry policy (one, sdfprep's): a shard whose task was lost with its worker is resubmitted
up to ``retries`` times (``run_build``), then recorded as failed with the reason. Tasks are
submitted to Dask with ``retries=0``: a task that *raised* is a deterministic error of that
shard (recorded as such), never re-run by Dask. Below sdfprep, the Dask scheduler itself
reschedules the tasks of a worker that died, up to ``distributed.scheduler.allowed-failures``
times (default 3), before it reports ``KilledWorker``; sdfprep counts a ``KilledWorker`` as one
failed attempt. Start the scheduler with ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0``
to make sdfprep's ``retries`` the only count (see ``docs/cluster.md``).
"""

from __future__ import annotations

import concurrent.futures as cf
import concurrent.futures.process  # noqa: F401 - cf.process.BrokenProcessPool, also inline
import contextlib
import logging
import sys
import threading
import time
import uuid
from collections import deque
from pathlib import Path

from .._optional import require
from ..errors import ConfigError, SdfprepError
from ..threads import pin_threads
from .shard_task import build_shard

log = logging.getLogger(__name__)

#: Seconds a Dask build waits with no worker connected before it gives the remaining shards up.
DEFAULT_WORKER_TIMEOUT = 600.0


def _worker_init(threads: int) -> None:
    pin_threads(threads)


class InlineExecutor(cf.Executor):
    """Runs each task in this process when it is submitted (a build with one worker).

    The task's result or exception is in the returned, already finished future; an interrupt
    (``KeyboardInterrupt``) propagates at once. Nothing is pickled, so tests can patch
    library functions for an in-process build.
    """

    shares_failures = False

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:
            fut.set_exception(exc)
        return fut

    def capacity(self) -> int:
        """One task at a time."""
        return 1


class LocalPool(cf.Executor):
    """A process pool (one native thread per process) that can be restarted after a crash.

    Parameters
    ----------
    workers : int
        Worker processes.
    """

    shares_failures = True

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=self.workers, initializer=_worker_init,
                                      initargs=(1,))

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        return self._pool.submit(fn, *args, **kwargs)

    def capacity(self) -> int:
        """Tasks to keep in flight: 2 per worker process."""
        return 2 * self.workers

    def restart(self) -> None:
        """Drop a broken pool (its processes are gone or going) and start a fresh one."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def _pin_threads_plugin():
    """A ``distributed.WorkerPlugin`` pinning native libraries to one thread on each worker.

    Defined on demand (``distributed`` is optional); cloudpickle ships the class by value,
    so workers need sdfprep installed but nothing else registered.
    """
    distributed = require("distributed")

    class SdfprepPinThreads(distributed.WorkerPlugin):
        name = "sdfprep-pin-threads"

        def setup(self, worker):
            from sdfprep.threads import pin_threads as _pin

            _pin(1)
            nthreads = getattr(worker.state, "nthreads", None) if hasattr(worker, "state") \
                else getattr(worker, "nthreads", None)
            if nthreads and nthreads > 1:
                logging.getLogger("sdfprep.pipeline.scheduling").warning(
                    "Dask worker %s runs %d threads; sdfprep expects --nthreads 1 (one "
                    "process per core)", getattr(worker, "address", "?"), nthreads)

    return SdfprepPinThreads()


class DaskExecutor(cf.Executor):
    """Shard tasks on a ``distributed.Client``, as ``concurrent.futures`` futures.

    Parameters
    ----------
    client : distributed.Client
    worker_timeout : float
        Seconds without any connected worker after which :meth:`n_workers` callers (the
        runner) give the remaining shards up as failed instead of waiting forever.
    """

    shares_failures = False

    def __init__(self, client, worker_timeout: float = DEFAULT_WORKER_TIMEOUT):
        self.client = client
        self.worker_timeout = float(worker_timeout)
        self._threads = (0, -1e9)  # (total worker threads, when asked)
        self._live: set = set()
        self._lock = threading.Lock()

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        """Submit ``fn(*args)`` to the cluster; the Dask future is released once it is done.

        Releasing at once matters: the scheduler recomputes a finished task whose result
        was held by a worker that then died, as long as a client still wants it; a shard
        task would then write its shard a second time.
        """
        name = getattr(fn, "__name__", "task")
        # pure=False: a resubmitted shard is a new task, not the erred one again;
        # retries=0: sdfprep's retry policy is the only one (module docstring).
        dfut = self.client.submit(fn, *args, key=f"sdfprep-{name}-{uuid.uuid4().hex}",
                                  pure=False, retries=0, **kwargs)
        cf_fut: cf.Future = cf.Future()
        with self._lock:
            self._live.add(dfut)

        def transfer(d):
            try:
                if d.status == "finished":
                    value = d.result()
                    if not cf_fut.cancelled():
                        cf_fut.set_result(value)
                elif not cf_fut.cancelled():
                    if d.status == "cancelled":
                        cf_fut.set_exception(cf.CancelledError(f"Dask task {d.key} cancelled"))
                    else:
                        cf_fut.set_exception(d.exception())
            except BaseException as exc:  # e.g. the connection to the scheduler is gone
                if not cf_fut.done():
                    cf_fut.set_exception(exc)
            finally:
                with self._lock:
                    self._live.discard(d)
                d.release()

        def cancel_task(f):
            if f.cancelled():
                dfut.cancel()

        cf_fut.add_done_callback(cancel_task)
        dfut.add_done_callback(transfer)
        return cf_fut

    def _total_threads(self) -> int:
        value, when = self._threads
        if time.monotonic() - when > 2.0:
            try:
                value = int(sum(self.client.nthreads().values()))
            except Exception as exc:  # scheduler unreachable: keep the last value
                log.debug("cannot ask the scheduler for its workers: %s", exc)
            self._threads = (value, time.monotonic())
        return value

    def capacity(self) -> int:
        """Tasks to keep in flight: 2 per worker thread of the cluster now (at least 2)."""
        return max(2, 2 * self._total_threads())

    def n_workers(self) -> int:
        """Worker threads connected now (0: none; the runner then waits ``worker_timeout``)."""
        return self._total_threads()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            live = list(self._live)
        if live and (cancel_futures or not wait):
            self.client.cancel(live)
        elif live:
            distributed = require("distributed")
            distributed.wait(live)


def worker_lost(exc: BaseException) -> str | None:
    """Why a task's worker was lost, or None when ``exc`` is the task's own error.

    A worker lost (killed, preempted, out of memory) shows as ``BrokenProcessPool`` on the
    local pool; on Dask as ``KilledWorker``, ``CommClosedError`` or a cancelled future
    (scheduler connection lost). Dask's classes are checked only if ``distributed`` is
    already imported.
    """
    if isinstance(exc, cf.process.BrokenProcessPool):
        return f"worker process died ({exc})"
    if isinstance(exc, cf.CancelledError):
        return "task cancelled (worker or scheduler connection lost)"
    if "distributed" in sys.modules:
        from distributed import KilledWorker
        from distributed.comm.core import CommClosedError

        if isinstance(exc, KilledWorker):
            return f"Dask worker lost ({exc})"
        if isinstance(exc, CommClosedError):
            return f"Dask connection closed ({exc})"
        try:
            from distributed.client import FutureCancelledError
        except ImportError:  # older distributed
            FutureCancelledError = ()
        if FutureCancelledError and isinstance(exc, FutureCancelledError):
            return f"Dask task cancelled ({exc})"
    return None


@contextlib.contextmanager
def make_executor(scheduler: str | None = None, scheduler_file: str | None = None,
                  workers: int = 1, *, worker_timeout: float = DEFAULT_WORKER_TIMEOUT,
                  connect_timeout: float = 30.0):
    """The executor shard tasks run on, as a context manager.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    scheduler_file : str, optional
        Path of a Dask scheduler file (``dask scheduler --scheduler-file FILE``) on a
        shared filesystem. At most one of ``scheduler`` and ``scheduler_file``.
    workers : int
        Processes of the local pool (ignored with a scheduler: the cluster's workers count).
    worker_timeout : float
        Dask only: seconds with no worker connected before the remaining shards are given up.
    connect_timeout : float
        Dask only: seconds to wait for the scheduler.

    Yields
    ------
    concurrent.futures.Executor
        Without a scheduler, :class:`InlineExecutor` for ``workers <= 1`` and
        :class:`LocalPool` otherwise; else :class:`DaskExecutor`. Leaving the context shuts
        the pool down, or closes the Dask client (never the cluster).

    Raises
    ------
    ConfigError
        Both a scheduler and a scheduler file, a missing scheduler file, or no scheduler
        reachable.
    MissingDependencyError
        A scheduler is given but ``distributed`` is not installed (``pip install
        'sdfprep[cluster]'``).
    """
    if scheduler and scheduler_file:
        raise ConfigError("give either --scheduler or --scheduler-file, not both")
    if not scheduler and not scheduler_file and workers <= 1:
        yield InlineExecutor()
        return
    if not scheduler and not scheduler_file:
        pool = LocalPool(workers)
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    if scheduler_file and not Path(scheduler_file).is_file():
        raise ConfigError(f"Dask scheduler file {scheduler_file} does not exist (it is written "
                          f"by 'dask scheduler --scheduler-file {scheduler_file}')")
    distributed = require("distributed")
    where = scheduler or f"scheduler file {scheduler_file}"
    try:
        if scheduler:
            client = distributed.Client(scheduler, timeout=connect_timeout,
                                        set_as_default=False)
        else:
            client = distributed.Client(scheduler_file=scheduler_file, timeout=connect_timeout,
                                        set_as_default=False)
    except (OSError, ValueError) as exc:  # TimeoutError is an OSError
        raise ConfigError(f"cannot connect to the Dask scheduler ({where}): {exc}") from exc
    try:
        client.register_plugin(_pin_threads_plugin())
        ex = DaskExecutor(client, worker_timeout=worker_timeout)
        log.info("Dask scheduler %s: %d worker thread(s) connected (dashboard %s)",
                 client.scheduler.address, ex.n_workers(), client.dashboard_link)
        try:
            yield ex
        finally:
            ex.shutdown(wait=False, cancel_futures=True)
    finally:
        client.close()


def run_shard_tasks(reader, config, chunks, todo, out, chash, executor, finished,
                    retries) -> dict[int, str]:
    """Shard tasks on an executor, bounded in flight; lost workers retried, then given up.

    Returns ``{shard index: reason}`` of the shards that could not be built.

    Blame: on Dask the scheduler says which task was on a worker that died, so that shard is
    charged one attempt. On the local pool a dead process breaks every task in flight, so
    those shards are only *suspects*: each is then run alone, and a pool that breaks with one
    task in flight charges that task. A shard charged more than ``retries`` times is failed.

    Isolation: a shard charged once is resubmitted with ``isolate=True``, which builds each of
    its samples in a child process, so a sample that crashes its process (a signal) is
    recorded failed by itself, with the signal and its input files, and the shard's other
    samples are built.
    """
    failed: dict[int, str] = {}
    attempts = {k: 0 for k in todo}
    isolated: set[int] = set()
    suspects: set[int] = set()
    queue = deque(todo)
    in_flight: dict[cf.Future, int] = {}
    shared = getattr(executor, "shares_failures", True)
    capacity = getattr(executor, "capacity", None)
    worker_timeout = getattr(executor, "worker_timeout", None)
    no_workers_since = None

    def charge(k, why):
        attempts[k] += 1
        isolated.add(k)  # the next attempt builds each sample in its own process
        if attempts[k] > retries:
            failed[k] = f"shard failed: {why}; gave up after {attempts[k]} attempt(s)"
            log.error("shard %d: %s", k, failed[k])
        else:
            log.warning("shard %d: %s; resubmitting (attempt %d of %d)", k, why,
                        attempts[k] + 1, retries + 1)
            queue.appendleft(k)

    def submit(k):
        try:
            if k in isolated:
                fut = executor.submit(build_shard, reader, config, k, chunks[k], out, chash,
                                      isolate=True)
            else:
                fut = executor.submit(build_shard, reader, config, k, chunks[k], out, chash)
        except cf.process.BrokenProcessPool as exc:
            return exc
        except RuntimeError as exc:  # the executor (Dask client) is shut down
            charge(k, f"cannot submit the task ({exc})")
            return None
        in_flight[fut] = k
        return None

    while queue or in_flight:
        # submit: suspects of a broken pool alone, others up to the executor's capacity
        broken_at_submit = None
        while queue and broken_at_submit is None:
            k = queue[0]
            if shared and k in suspects:
                if in_flight:
                    break
                queue.popleft()
                broken_at_submit = submit(k)
                break
            if any(s in suspects for s in in_flight.values()):
                break
            limit = capacity() if capacity else 2
            if len(in_flight) >= limit:
                break
            queue.popleft()
            broken_at_submit = submit(k)
        if broken_at_submit is not None:  # a pool already broken refuses new tasks
            queue.appendleft(k)
            if not hasattr(executor, "restart"):
                for j in list(queue) + list(in_flight.values()):
                    failed[j] = f"shard failed: worker process died ({broken_at_submit})"
                return failed
            executor.restart()
            continue
        if not in_flight:
            continue
        done, _ = cf.wait(in_flight, timeout=2.0, return_when=cf.FIRST_COMPLETED)
        if not done:
            if worker_timeout is not None and executor.n_workers() == 0:
                no_workers_since = no_workers_since or time.monotonic()
                if time.monotonic() - no_workers_since > worker_timeout:
                    why = (f"shard failed: no Dask worker connected for {worker_timeout:.0f} s")
                    log.error("%s; giving up %d shard(s)", why, len(queue) + len(in_flight))
                    for fut, j in in_flight.items():
                        fut.cancel()
                        failed[j] = why
                    for j in queue:
                        failed[j] = why
                    return failed
            else:
                no_workers_since = None
            continue
        no_workers_since = None
        broken = None
        for fut in done:
            k = in_flight.pop(fut)
            try:
                finished(fut.result())
                continue
            except (Exception, cf.CancelledError) as exc:
                error = exc
                lost = worker_lost(exc)
                if lost is None:
                    if isinstance(exc, (OSError, SdfprepError)):  # e.g. the disk is full
                        failed[k] = f"shard failed: {type(exc).__name__}: {exc}"
                        log.error("shard %d failed: %s", k, exc)
                        continue
                    raise
            if shared and isinstance(error, cf.process.BrokenProcessPool):
                broken = broken or (lost, [])
                broken[1].append(k)
            else:
                charge(k, lost)
        if broken is not None:
            # every other task in flight on a broken pool is lost too
            lost, ks = broken
            ks += list(in_flight.values())
            in_flight.clear()
            if len(ks) == 1:
                charge(ks[0], lost)
            else:
                log.warning("a worker process died with %d shard(s) in flight; running each "
                            "of them alone to find the culprit", len(ks))
                suspects.update(ks)
                for j in sorted(ks, reverse=True):
                    queue.appendleft(j)
            if not hasattr(executor, "restart"):
                for j in list(queue):
                    failed[j] = f"shard failed: {lost} (the executor cannot be restarted)"
                return failed
            executor.restart()
    return failed
