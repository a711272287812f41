"""`clusterhead simulate`'s edge: the study of `clusterhead.core.simulation` run on a pool of
worker processes, with progress as scenes finish.

Scene i is drawn from `SeedSequence(seed).spawn(scenes)[i]`, so the numbers depend on the seed
only, not on the number of worker processes. Reporting (table, JSON, plot) is in
`clusterhead.offline.simulate_report`; the flags in `clusterhead.commands.simulate`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Callable

from clusterhead.core.simulation import SceneResult, SceneTask, SimulationConfig, run_task, scene_tasks
from clusterhead.offline.workers import map_in_pool


@dataclass(frozen=True)
class SimulationResult:
    """A whole study: the scenes in scene order, and how it ran (machine-dependent)."""

    config: SimulationConfig
    scenes: list[SceneResult]
    elapsed_s: float  # wall time, s
    workers: int


def _run_pool(todo: list[SceneTask], workers: int, results: list[SceneResult | None],
              progress: Callable[[int], None] | None) -> None:
    """Run the tasks on `workers` spawned processes, filling `results` by scene index."""
    def done(r: SceneResult) -> None:
        results[r.index] = r
        if progress:
            progress(1)

    map_in_pool(run_task, todo, workers, on_done=done)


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
