"""Pinning native libraries to a fixed number of threads.

A build runs one process per core; each process must then use ONE thread, or embree, open3d's
TBB pool, OpenMP (point-cloud-utils, libigl) and BLAS oversubscribe the machine and every
process runs slower. The environment variables must be set before those libraries are loaded,
which is why worker processes call :func:`pin_threads` first thing; open3d queries also take
an explicit ``threads`` argument, which this module stores as the process default.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)

_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "TBB_NUM_THREADS",
    "IGL_NUM_THREADS",  # libigl's parallel_for (certified distances, exact winding numbers)
)

#: Threads a native query may use; 0 means "library default" (all cores).
_default_threads = 0


def pin_threads(n: int = 1) -> None:
    """Make native libraries in this process use ``n`` threads (call before heavy imports).

    Parameters
    ----------
    n : int
        Thread count, >= 1. Sets the usual environment variables (OpenMP, BLAS, TBB) and the
        default ``threads`` of sdfprep's open3d queries; also calls threadpoolctl when it is
        installed, for BLAS/OpenMP pools that are already loaded.
    """
    global _default_threads
    if n < 1:
        raise ValueError(f"thread count must be >= 1, got {n}")
    for name in _THREAD_ENV:
        os.environ[name] = str(n)
    _default_threads = n
    try:
        import threadpoolctl  # optional

        threadpoolctl.threadpool_limits(n)
    except ImportError:
        pass
    log.debug("native libraries pinned to %d thread(s)", n)


def default_threads() -> int:
    """Threads for native queries in this process (0 = all cores)."""
    return _default_threads
