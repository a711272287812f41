"""Calibration benchmark: the cost of each fit, and of the board detection per view.

Run: ``.venv/bin/python -m benchmarks.bench_calibration`` (``--quick`` for fewer repeats).
Accuracy against the number of points is `python -m calibration.accuracy` (docs/calibration.md).
With the shared WILDTRACK frames present it also times `calibrate dataset wildtrack` and
`calibrate noise` on them, in this process (wall and CPU seconds; imports excluded).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calibration.accuracy import ROOM  # noqa: E402
from calibration.intrinsics import BoardDetector, parse_board  # noqa: E402
from calibration.noise import camera_residuals, fit_noise  # noqa: E402
from calibration.pose import fit_pose  # noqa: E402
from calibration.synthetic import TrueNoise, fig9_cameras, synthetic_measurements  # noqa: E402
from clusterhead.blas import limit_blas_threads  # noqa: E402

DATA = REPO.parent / "shared" / "data"


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main(argv=None) -> int:
    limit_blas_threads()
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    reps = 3 if args.quick else 9

    cams = fig9_cameras()
    cam = cams[1]
    rows = []
    for n in (400, 3000):
        rng = np.random.default_rng(0)
        pts = rng.uniform(*ROOM, size=(n, 2))
        m = synthetic_measurements(cams, {c.id: TrueNoise(1.0, 1e-4) for c in cams}, pts, rng)[cam.id].visible()
        theta = _median_ms(lambda: fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, None,
                                            cam.tilt), reps)
        full = _median_ms(lambda: fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, None,
                                           cam.tilt, refine=("position", "focal")), reps)
        cr = camera_residuals(cam.id, m.points, m.columns, m.groups, cam, cam.intrinsics)
        noise0 = _median_ms(lambda: fit_noise(cam.id, cr.residuals, cr.distances, cr.groups, bootstrap=0), reps)
        noise300 = _median_ms(lambda: fit_noise(cam.id, cr.residuals, cr.distances, cr.groups, bootstrap=300),
                              max(1, reps // 3))
        rows.append((n, m.n_seen, theta, full, noise0, noise300))
    print("fits per camera (median ms):")
    print(f"{'placements':>10} {'seen':>6} {'pose θ':>9} {'pose θ+pos+f':>13} {'noise':>8} {'noise+300 boot':>15}")
    for n, seen, a, b, c, d in rows:
        print(f"{n:>10} {seen:>6} {a:>9.1f} {b:>13.1f} {c:>8.2f} {d:>15.1f}")
    print(f"ratio refine/theta at {rows[-1][0]} placements: {rows[-1][3] / rows[-1][2]:.1f}x; "
          f"bootstrap/plain noise fit: {rows[-1][5] / rows[-1][4]:.0f}x")

    left = DATA / "opencv-chessboard-left-right" / "left01.jpg"
    if left.exists():
        img = cv2.imread(str(left))
        det = BoardDetector(parse_board("chessboard:9x6:25"))
        found = _median_ms(lambda: det.detect(img, "left01"), reps)
        miss = _median_ms(lambda: BoardDetector(parse_board("chessboard:10x7:25")).detect(img, "x"), max(1, reps // 3))
        print(f"chessboard detection, 640x480: found {found:.1f} ms/view, not found (SB fallback) {miss:.0f} ms/view "
              f"({miss / found:.0f}x)")
    _wildtrack()
    return 0


def _wildtrack() -> None:
    """`calibrate dataset wildtrack` + `calibrate noise` on the shared even frames, if present."""
    src = DATA / "wildtrack-even"
    if not src.is_dir():
        return
    from calibration.cli import main as calibrate  # every calibrate command: only when the shared frames are here

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "wildtrack"
        times = []
        for argv in (["dataset", "wildtrack", str(src), "-o", str(out), "--json"], ["noise", str(out), "--json"]):
            wall, cpu = time.perf_counter(), time.process_time()
            with contextlib.redirect_stdout(io.StringIO()):
                assert calibrate(argv) == 0
            times.append((time.perf_counter() - wall, time.process_time() - cpu))
    (dw, dc), (nw, nc) = times
    print(f"WILDTRACK 200 frames, 21 321 boxes: calibrate dataset {dw:.2f} s ({dc:.2f} s CPU), "
          f"calibrate noise (7 cameras + pooled, 300 resamples) {nw:.2f} s ({nc:.2f} s CPU)")


if __name__ == "__main__":
    sys.exit(main())
