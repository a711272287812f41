"""FireWire source benchmark: per-frame cost of dequeue + copy + conversion, 640x480 YUV422.

On the tests' fake libdc1394 (built here with gcc against the installed headers), so it runs
without a camera: frames arrive at 30 fps from the fake's timerfd; only the work after the frame
is ready is timed (the wait is the camera's, not ours). The fake redraws its moving marker inside
dequeue, which a real DMA ring does not, so the figures are an upper bound. Goal: <= 0.5 ms median.

Run: ``.venv/bin/python -m benchmarks.bench_firewire [--frames N] [--quick]``. Figures go to
docs/performance.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from labnode.sources import open_source  # noqa: E402

FAKE_SOURCE = REPO / "tests" / "labnode" / "firewire" / "fake" / "fake_dc1394.c"
GOAL_MS = 0.5


def build_fake(out_dir: Path) -> Path:
    out = out_dir / "libfake_dc1394.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(out), str(FAKE_SOURCE)], check=True)
    return out


def _stats(ms: list[float]) -> dict[str, float]:
    return {"median": statistics.median(ms), "p99": float(np.percentile(ms, 99)), "max": max(ms)}


def bench(frames: int) -> dict[str, dict[str, float]]:
    """Milliseconds per frame: the dequeue -> BGR path (wall clock, after the fd is readable), the
    CPU time of a whole ``read()``, and the OpenCV conversion alone for reference."""
    cv2.setNumThreads(1)  # as labnode run does
    path, cpu = [], []
    with open_source("dc1394:?mode=640x480_YUV422&fps=30") as src:
        for _ in range(10):  # warm-up
            src.read()
        for _ in range(frames):
            src._poll.poll(2000)  # the frame is ready: from here on it is our cost
            t0 = time.perf_counter()
            frame = src._dequeue_newest()
            if frame is None:
                continue
            image = src._copy_out(frame.contents)
            src._enqueue(frame)
            path.append((time.perf_counter() - t0) * 1e3)
            assert image.shape == (480, 640, 3)
            c0 = time.thread_time()
            src.read()
            cpu.append((time.thread_time() - c0) * 1e3)
    uyvy = np.random.default_rng(1).integers(0, 256, (480, 640, 2), dtype=np.uint8)
    conv = []
    for _ in range(frames):
        t0 = time.perf_counter()
        cv2.cvtColor(uyvy, cv2.COLOR_YUV2BGR_UYVY)
        conv.append((time.perf_counter() - t0) * 1e3)
    return {"dequeue+copy+convert": _stats(path), "read() CPU": _stats(cpu), "cvtColor UYVY alone": _stats(conv)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="frames timed (>= 500 for the figures)")
    ap.add_argument("--quick", action="store_true", help="100 frames")
    args = ap.parse_args(argv)
    frames = 100 if args.quick else args.frames
    with tempfile.TemporaryDirectory() as tmp:
        try:
            os.environ["CAMNET_LIBDC1394"] = str(build_fake(Path(tmp)))
        except (OSError, subprocess.CalledProcessError) as exc:
            print(f"skipped: cannot build the fake libdc1394 ({exc}; needs gcc and libdc1394-dev)")
            return 0
        results = bench(frames)
    print(f"640x480 YUV422 at 30 fps from the fake libdc1394, {frames} frames, one OpenCV thread")
    for name, st in results.items():
        print(f"  {name:22s} median {st['median']:.3f} ms   p99 {st['p99']:.3f} ms   max {st['max']:.3f} ms")
    median = results["dequeue+copy+convert"]["median"]
    print(f"goal <= {GOAL_MS} ms median: {'met' if median <= GOAL_MS else 'NOT met'} ({median:.3f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
