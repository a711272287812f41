"""`clusterhead simulate`'s edge: the study of `clusterhead.core.simulation` run on a pool of
worker processes, with progress as scenes finish.

Scene i is drawn from `SeedSequence(seed).spawn(scenes)[i]`, so the numbers depend on the seed
only, not on the number of worker processes. Reporting (table, JSON, plot) is in
`clusterhead.offline.simulate_report`; the flags in `clusterhead.commands.simulate`.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator

from clusterhead.core.simulation import SceneResult, SceneTask, SimulationConfig, run_task, scene_tasks


@dataclass(frozen=True)
class SimulationResult:
    """A whole study: the scenes in scene order, and how it ran (machine-dependent)."""

    config: SimulationConfig
    scenes: list[SceneResult]
    elapsed_s: float  # wall time, s
    workers: int


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Workers inherit one BLAS/OpenMP thread each: the pool itself fills the cores."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    os.environ.update({n: "1" for n in names})
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def _run_pool(todo: list[SceneTask], workers: int, results: list[SceneResult | None],
              progress: Callable[[int], None] | None) -> None:
    """Run the tasks on `workers` spawned processes, filling `results` by scene index."""
    with _single_threaded_children():
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init)
        try:
            pending: set[Future] = {pool.submit(run_task, task) for task in todo}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    r = fut.result()
                    results[r.index] = r
                    if progress:
                        progress(1)
        except BaseException:  # Ctrl-C or a failed scene: stop now, not after the running scenes
            workers_alive = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers_alive:
                proc.terminate()
            raise
        pool.shutdown(wait=True)


def run_simulation(config: SimulationConfig, workers: int | None = None,
                   progress: Callable[[int], None] | None = None) -> SimulationResult:
    """Run every scene of `config` on `workers` processes (default: all cores; 1: in this process).

    `progress(n)` is called as scenes finish. Results are in scene order whatever the workers.
    Workers are spawned processes, so a script calling this with workers > 1 needs the usual
    `if __name__ == "__main__":` guard.
    """
    t0 = time.perf_counter()
    todo = scene_tasks(config)
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    results: list[SceneResult | None] = [None] * len(todo)
    if workers == 1:
        for task in todo:
            results[task.index] = run_task(task)
            if progress:
                progress(1)
    else:
        _run_pool(todo, workers, results, progress)
    return SimulationResult(config, [r for r in results if r is not None], time.perf_counter() - t0, workers)
