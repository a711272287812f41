"""Camera rows of the metric's compiled kernels split over a few threads, with the same results.

Every per-camera kernel (the stadium tables, the occluder tables, the moments, a column's pair
factors) computes row i from row i's inputs alone, so rows can go to different threads and each
entry is computed by the same code on the same values as in one thread: the tables, and so the
selections, are bit for bit the same whatever the count. The kernels are compiled with
nogil=True, so plain Python threads run them in parallel.

The rows are cut into a few chunks per thread, which the threads take in turn as they finish
one: where another process holds a core, the calling thread simply does more of the chunks, so a
split is never much slower than one thread (a static half each would wait for the slower half).

The count is one process-wide setting, `set_threads` (default 1: the calling thread only). The
head's entry points set it from CAMNET_SELECTION_THREADS (`clusterhead.blas`); it is capped at
the CPUs this process may run on, so the head never runs more selection threads than cores.
"""

from __future__ import annotations

import os
import threading
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

MIN_ROWS = 64  # a part has at least this many rows (fewer cameras stay on the calling thread)
CHUNKS_PER_THREAD = 4  # chunks per thread taking part (a dispatch costs a few microseconds)

_threads = 1
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_pid = 0  # the process that made the pool (a forked child has none of its threads)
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
    global _pool, _pool_size, _pool_pid
    from concurrent.futures import ThreadPoolExecutor  # only with threads: a one-shot select never needs it

    with _lock:
        if _pool is None or _pool_size < workers or _pool_pid != os.getpid():
            if _pool is not None and _pool_pid == os.getpid():
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="camnet-metric")
            _pool_size, _pool_pid = workers, os.getpid()
        return _pool


def row_chunks(n: int, parts: int) -> list[np.ndarray]:
    """Rows 0..n-1 as CHUNKS_PER_THREAD * parts contiguous, ascending int64 chunks (fewer when
    they would be shorter than MIN_ROWS / CHUNKS_PER_THREAD), in order."""
    count = max(min(CHUNKS_PER_THREAD * parts, n * CHUNKS_PER_THREAD // MIN_ROWS), 1)
    return np.array_split(np.arange(n, dtype=np.int64), count)


def map_rows(function: Callable, n: int) -> list[tuple[np.ndarray, object]]:
    """(rows, function(rows)) for chunks of 0..n-1 covering each row once, in row order: one call
    on the calling thread for all rows, or chunks taken in turn by the threads in force."""
    parts = min(_threads, max(n // MIN_ROWS, 1))
    if parts <= 1:
        rows = np.arange(n, dtype=np.int64)
        return [(rows, function(rows))]
    chunks = row_chunks(n, parts)
    results: list = [None] * len(chunks)
    turn = iter(range(len(chunks)))
    lock = threading.Lock()

    def drain() -> None:
        while True:
            with lock:
                c = next(turn, None)
            if c is None:
                return
            results[c] = function(chunks[c])

    futures = [_executor(parts - 1).submit(drain) for _ in range(parts - 1)]
    try:
        drain()
    finally:
        for future in futures:  # a helper that has not started by now has nothing left to do
            if not future.cancel():
                future.result()
    return list(zip(chunks, results))


def for_rows(kernel: Callable, n: int, *args) -> None:
    """kernel(rows, *args) over rows 0..n-1 (map_rows; the kernel writes only its rows)."""
    if _threads <= 1 or n < 2 * MIN_ROWS:
        kernel(np.arange(n, dtype=np.int64), *args)
        return
    map_rows(lambda rows: kernel(rows, *args), n)
