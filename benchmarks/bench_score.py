"""Benchmark of `clusterhead score` on WILDTRACK (issue 19: dataset + noise + score of 200 frames
within 60 s on 2 cores): a small fixed run, `calibrate dataset wildtrack` and `calibrate noise` into a
temporary folder, then the first 20 frames scored in this process (the defaults: every selector,
k = 2,3,4, the three localizers), printed as ms of wall time per target and the 200-frame wall
time that rate implies on the machine's cores.

    .venv/bin/python -m benchmarks.bench_score [--data DIR] [--frames N]

DIR: a WILDTRACK folder in its own layout (default the shared even half, else the three frames of
tests/data/wildtrack). The first scoring pass is timed after one warm-up frame (numba's compiled
kernels come from its cache; a cold cache compiles them once).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from clusterhead.blas import limit_blas_threads
from clusterhead.cli import build_parser
from clusterhead.commands.score import protocol_from_args
from clusterhead.offline.score import frame_people, load_inputs, run_score

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path("/work/shared/data/wildtrack-even")
SMALL = ROOT / "tests" / "data" / "wildtrack"
TARGET_S = 60.0
GOAL_FRAMES = 200
PEOPLE_PER_FRAME = 23.8  # WILDTRACK's mean (4754 targets in its 200 even frames)


def _calibrate(data: Path, out: Path) -> float:
    """`calibrate dataset wildtrack` + `calibrate noise` as a user runs them: wall seconds."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    for cmd in (["dataset", "wildtrack", str(data), "-o", str(out)], ["noise", str(out)]):
        subprocess.run([sys.executable, "-m", "calibration.cli", *cmd], check=True, env=env, cwd=ROOT,
                       stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def bench(data: Path, frames: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "wt"
        calibrate_s = _calibrate(data, out)
        args = build_parser(["score"]).parse_args(["score", str(out)])
        dataset, scene = load_inputs(out, None)
        protocol = protocol_from_args(args, scene)
        people = frame_people(dataset, scene)[:frames]
        run_score(scene, people[:1], protocol, workers=1)  # warm-up: imports, numba's cache
        result = run_score(scene, people, protocol, workers=1)
    targets = result.tally.targets
    ms = 1e3 * result.elapsed_s / max(targets, 1)
    cores = os.cpu_count() or 1
    implied = calibrate_s + GOAL_FRAMES * PEOPLE_PER_FRAME * ms / 1e3 / cores
    load = os.getloadavg()
    print(f"clusterhead score on {data.name}: {len(people)} frames, {targets} targets, {result.elapsed_s:.1f} s "
          f"on 1 worker: {ms:.1f} ms per target; calibrate dataset + noise {calibrate_s:.1f} s")
    print(f"  implied {GOAL_FRAMES} frames on {cores} cores: {implied:.0f} s (target {TARGET_S:.0f} s: "
          f"{'met' if implied <= TARGET_S else 'MISSED'}); load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return {"ms_per_target": ms, "targets": targets, "calibrate_s": calibrate_s, "implied_s": implied}


def main(argv=None) -> int:
    limit_blas_threads()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=SHARED if SHARED.is_dir() else SMALL)
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args(argv)
    bench(args.data, args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
