"""The bump watch's cost (labnode.drift): per camera, a sample every 0.4 s on the frame path, and once
a second, off it, the median of five samples and the turn estimate against the view reference.

Run: ``.venv/bin/python -m benchmarks.bench_drift`` (a few seconds). Figures go to docs/calibration.md,
"A bumped camera"; CPU time of the calling thread, so another process's load inflates them little.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from camnet.camera import turn_homography  # noqa: E402
from camnet.scene import load_scene  # noqa: E402
from labnode.drift import compare_scale, estimate_turn, grey_scaled, median_background  # noqa: E402
from calibration.repose import reference_of  # noqa: E402


def _cpu_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return 1e3 * statistics.median(times)


def main() -> int:
    scene = load_scene(REPO / "recordings" / "demo" / "scene.toml")
    cam = next(c for c in scene.cameras if c.id == "cam03")
    ref = reference_of(cam, cam.intrinsics, Path("unused.png"))
    plate = cv2.imread(str(REPO / "recordings" / "demo" / "cam03.background.jpg"))
    turned = cv2.warpPerspective(plate, turn_homography(cam.intrinsics.matrix, ref.pose, math.radians(2.0), 0.0),
                                 (ref.width, ref.height), borderMode=cv2.BORDER_REPLICATE)
    rng = np.random.default_rng(0)
    samples = [grey_scaled(turned, 1.0) + rng.normal(0, 2, turned.shape[:2]).astype(np.float32) for _ in range(5)]
    reference = grey_scaled(plate, 1.0)
    background = median_background(samples)
    frame_vga = cv2.resize(plate, (640, 480))
    rows = [("sample a 640x480 frame (grey, to 320 px; every 0.4 s, frame path)",
             _cpu_ms(lambda: grey_scaled(frame_vga, compare_scale(640)), 200)),
            ("median of 5 samples, 320x240 (once a second, its thread)",
             _cpu_ms(lambda: median_background(samples), 30)),
            ("turn estimate, 320x240 (once a second, its thread)",
             _cpu_ms(lambda: estimate_turn(reference, background, ref), 30))]
    for what, ms in rows:
        print(f"{ms:7.2f} ms CPU  {what}")
    turn = estimate_turn(reference, background, ref)
    print(f"estimate of a 2.000° turn: {turn.pan_deg:.3f}° pan, {turn.tilt_deg:.3f}° tilt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
