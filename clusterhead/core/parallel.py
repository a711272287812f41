"""Camera rows of the metric's compiled kernels split over a few threads, with the same results.

Every per-camera kernel (the stadium tables, the occluder tables, the moments, a column's pair
factors) computes row i from row i's inputs alone, so rows can go to different threads and each
entry is computed by the same code on the same values as in one thread: the tables, and so the
selections, are bit for bit the same whatever the count. The kernels are compiled with
nogil=True, so plain Python threads run them in parallel.

The count is one process-wide setting, `set_threads` (default 1: today's single thread). The
head's entry points set it from CAMNET_SELECTION_THREADS (`clusterhead.blas`); it is capped at
the CPUs this process may run on, so a head never runs more selection threads than cores.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

ROW_BLOCK = 16  # rows go to the threads in blocks of this many (balanced, no shared cache lines)
MIN_ROWS = 64  # fewer rows than this stay on the calling thread (a dispatch costs ~50 us)

_threads = 1
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_lock = threading.Lock()


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def set_threads(count: int) -> int:
    """Use up to `count` threads (>= 1) for the metric's camera rows, at most the CPUs available;
    returns the count in force."""
    global _threads
    if int(count) < 1:
        raise ValueError(f"selection threads must be >= 1, got {count}")
    _threads = min(int(count), available_cpus())
    return _threads


def threads() -> int:
    """The count in force (set_threads)."""
    return _threads


def _executor(workers: int) -> ThreadPoolExecutor:
    """The pool of helper threads (made on first use, grown when a larger count is set)."""
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < workers:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="camnet-metric")
            _pool_size = workers
        return _pool


def row_parts(n: int, parts: int) -> list[np.ndarray]:
    """Rows 0..n-1 dealt to `parts` parts in blocks of ROW_BLOCK (int64 arrays, ascending)."""
    rows = np.arange(n, dtype=np.int64)
    owner = (rows // ROW_BLOCK) % parts
    return [rows[owner == t] for t in range(parts)]


def for_rows(kernel: Callable, n: int, *args) -> None:
    """kernel(rows, *args) over rows 0..n-1: once on the calling thread, or split over the
    threads in force (each part an ascending int64 array; the kernel writes only its rows)."""
    parts = min(_threads, max(n // MIN_ROWS, 1))
    if parts <= 1:
        kernel(np.arange(n, dtype=np.int64), *args)
        return
    chunks = row_parts(n, parts)
    pool = _executor(parts - 1)
    futures = [pool.submit(kernel, rows, *args) for rows in chunks[1:]]
    try:
        kernel(chunks[0], *args)
    finally:
        for future in futures:
            future.result()


def map_rows(function: Callable, n: int) -> list:
    """function(rows) for each part of 0..n-1 (as for_rows), results in part order, with the parts."""
    parts = min(_threads, max(n // MIN_ROWS, 1))
    chunks = row_parts(n, parts) if parts > 1 else [np.arange(n, dtype=np.int64)]
    if len(chunks) == 1:
        return [(chunks[0], function(chunks[0]))]
    pool = _executor(len(chunks) - 1)
    futures = [pool.submit(function, rows) for rows in chunks[1:]]
    try:
        first = function(chunks[0])
    finally:
        rest = [future.result() for future in futures]
    return list(zip(chunks, [first] + rest))
