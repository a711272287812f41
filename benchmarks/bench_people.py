"""Detector + tracker per frame on a dataset's runs: issue 20's speed goal (≤ 10 ms with 7 cameras
and ~24 people), what `clusterhead track --cameras all` does per frame without the scoring.

Run: ``.venv/bin/python -m benchmarks.bench_people DATASET [--frames N] [--repeat R]`` with DATASET
made by ``calibrate dataset wildtrack ../shared/data/wildtrack-even -o DATASET``; without DATASET it
uses the three frames of tests/data/wildtrack. The runs (`--runs boxes`) are built before timing;
each frame's time is the detector (with the tracks' predictions as priors) and the tracker's step,
one thread. Prints the grid's set-up time, the median, p90 and mean ms per frame (wall clock, and the
thread's CPU time, which a loaded machine inflates less), the load average.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calibration.cli import main as calibrate  # noqa: E402
from clusterhead.blas import limit_blas_threads  # noqa: E402
from clusterhead.core.people import PeopleDetector  # noqa: E402
from clusterhead.core.tracks import Detection, MultiTracker  # noqa: E402
from clusterhead.offline.track import box_runs  # noqa: E402
from recordings.dataset import load_dataset  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", nargs="?", help="a dataset folder (default: tests/data/wildtrack's three frames)")
    p.add_argument("--frames", type=int, default=200, help="frames to time (from the first)")
    p.add_argument("--repeat", type=int, default=1, help="passes over those frames (fresh tracker each)")
    args = p.parse_args(argv)
    limit_blas_threads()
    path = args.dataset or _small_dataset()
    d = load_dataset(path)
    scene = d.scene
    scene_of = scene.camera_index(d.camera_ids)
    gt = d.positions
    area = (float(gt[:, 0].min()), float(gt[:, 0].max()), float(gt[:, 1].min()), float(gt[:, 1].max()))
    t0 = time.perf_counter()
    detector = PeopleDetector(scene, area=area)
    setup = time.perf_counter() - t0
    n = min(args.frames, d.n_frames)
    runs = [{scene_of[c]: r for c, r in box_runs(d, f, True).items()} for f in range(n)]
    fps = d.fps or 1.0
    detector.detect(runs[0])  # compile (or load the cache) outside the timing
    times, cpu, track_cpu, people = [], [], [], []
    for _ in range(args.repeat):
        tracker = MultiTracker(scene.people)
        for f in range(n):
            now = float(d.frames[f]) / fps
            t1, c1 = time.perf_counter(), time.thread_time()
            found = detector.detect(runs[f], priors=tracker.predicted(now))
            c2 = time.thread_time()
            tracker.step(now, [Detection(x.mean, x.cov) for x in found])
            times.append(time.perf_counter() - t1)
            cpu.append(time.thread_time() - c1)
            track_cpu.append(time.thread_time() - c2)
            people.append(len(found))
    ms, cpu_ms, track_ms = (1000.0 * np.array(x) for x in (times, cpu, track_cpu))
    load = os.getloadavg()
    print(f"{Path(path).name}: {n} frames x {args.repeat}, {len(d.cameras)} cameras, {np.mean(people):.1f} people "
          f"found per frame, {len(detector.cells)} cells (grid set-up {setup:.2f} s)")
    print(f"detector + tracker: median {np.median(ms):.1f} ms, p90 {np.percentile(ms, 90):.1f} ms, "
          f"mean {ms.mean():.1f} ms per frame; load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} "
          f"on {os.cpu_count()} cores")
    print(f"the thread's CPU time: median {np.median(cpu_ms):.1f} ms, p90 {np.percentile(cpu_ms, 90):.1f} ms per frame "
          f"(of which the tracker's step {np.median(track_ms):.2f} ms)")
    return 0


def _small_dataset() -> str:
    out = Path(tempfile.mkdtemp(prefix="bench_people_")) / "three"
    if calibrate(["dataset", "wildtrack", str(REPO / "tests" / "data" / "wildtrack"), "-o", str(out)]) != 0:
        raise SystemExit("could not make the small dataset")
    return str(out)


if __name__ == "__main__":
    sys.exit(main())
