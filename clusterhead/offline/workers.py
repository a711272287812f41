"""The process pools of the offline runs (`simulate`'s scenes, `score`'s frames, `place`'s target
samples): spawned workers of one thread each, results in the order of the tasks, and a Ctrl-C or a
failed task stops every worker at once instead of after the running ones."""

from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
              "CAMNET_SELECTION_THREADS")
"""What each worker gets as 1: the pool itself fills the cores (clusterhead.core.parallel too)."""


@contextmanager
def single_threaded_children() -> Iterator[None]:
    """Children started inside inherit one BLAS/OpenMP/numba/selection thread each; the parent's
    environment is restored after."""
    saved = {n: os.environ.get(n) for n in ONE_THREAD}
    os.environ.update({n: "1" for n in ONE_THREAD})
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def _init(initializer: Callable[..., None] | None, initargs: tuple) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def process_pool(workers: int, *, initializer: Callable[..., None] | None = None,
                 initargs: tuple[Any, ...] = ()) -> Iterator[ProcessPoolExecutor]:
    """`workers` spawned one-thread processes kept for the block (tasks many and small, like one
    objective evaluation each); a Ctrl-C or a failed task inside stops every worker at once."""
    with single_threaded_children():
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init,
                                   initargs=(initializer, initargs))
    try:
        yield pool
    except BaseException:  # Ctrl-C or a failed task: stop now, not after the running ones
        alive = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in alive:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def map_in_pool(fn: Callable[[T], R], tasks: Sequence[T], workers: int, *,
                initializer: Callable[..., None] | None = None, initargs: tuple[Any, ...] = (),
                on_done: Callable[[R], None] | None = None) -> list[R]:
    """`[fn(t) for t in tasks]` on `workers` spawned processes (`fn`, `initializer` importable by
    name); `on_done(result)` as each finishes (progress), the list in the tasks' order."""
    with process_pool(workers, initializer=initializer, initargs=initargs) as pool:
        futures = [pool.submit(fn, task) for task in tasks]
        pending: set[Future] = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                if on_done is not None:
                    on_done(fut.result())
        return [fut.result() for fut in futures]
