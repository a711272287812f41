"""Benchmark of `clusterhead simulate`: the full default paper-fig6 run (20 scenes x 5000 drops,
k = 3..9, all four methods including optimal) on every core, wall time against the 60 s target,
with the time split by phase (summed over the worker processes) so that the dominant part shows.

    .venv/bin/python -m benchmarks.bench_simulate [--without-optimal]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from camnet.scene import SELECTION_METHODS as METHODS
from clusterhead.blas import limit_blas_threads
from clusterhead.core.simulation import PRESET_DEFAULTS, SimulationConfig
from clusterhead.offline.simulate import run_simulation
from clusterhead.offline.simulate_report import summary_json

TARGET_S = 60.0


def bench(methods: tuple[str, ...], workers: int | None = None) -> dict:
    scenes, drops, ks = PRESET_DEFAULTS["paper-fig6"]
    config = SimulationConfig("paper-fig6", None, scenes, drops, ks, methods, seed=0)
    t0 = time.perf_counter()
    summary = summary_json(run_simulation(config, workers))
    wall = time.perf_counter() - t0
    run = summary["run"]
    print(f"paper-fig6 {scenes} scenes x {drops} drops, k = {ks[0]}..{ks[-1]}, methods {','.join(methods)}: "
          f"{wall:.1f} s wall on {run['workers']} workers (target {TARGET_S:.0f} s: "
          f"{'met' if wall <= TARGET_S else 'MISSED'}, ratio {wall / TARGET_S:.2f})")
    total = sum(run["worker_s"].values())
    for phase, seconds in sorted(run["worker_s"].items(), key=lambda kv: -kv[1]):
        print(f"  {phase:<16} {seconds:7.1f} worker-s  {seconds / max(total, 1e-9):6.1%}")
    if "optimal" in methods:
        ms = run["selection_ms_median"]["optimal"]
        print("  optimal median ms per k: " + ", ".join(f"k={k}: {t:.0f}" for k, t in zip(ks, ms)))
    return summary


def main(argv=None) -> int:
    limit_blas_threads()
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--without-optimal", action="store_true", help="also time the run without optimal")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    print(f"bench_simulate: {os.cpu_count()} cores")
    bench(METHODS, args.workers)
    if args.without_optimal:
        bench(tuple(m for m in METHODS if m != "optimal"), args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
