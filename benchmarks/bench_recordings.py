"""Recordings: how fast sessions are written, validated, read and rendered.

    python -m benchmarks.bench_recordings
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from camnet.presets import paper_fig9_scene
from recordings.session import SessionWriter, iter_frames, load_session
from recordings.synth import METRES, CameraRenderer, RenderOptions, Room3D, complete_scene, pinhole, tripod_objects

REPO = Path(__file__).resolve().parents[1]


def _median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def bench_write(tmp: Path, n: int = 120) -> tuple[float, float]:
    """ms per 640x480 frame through SessionWriter (q90, checkpoints every second) and cv2.VideoWriter."""
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (9, 9), 3)
    frames = [np.clip(base.astype(int) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8) for _ in range(8)]
    ours = []
    with SessionWriter(tmp / "w", fps=30.0, quality=90) as w:
        w.add_camera("a", 640, 480)
        for i in range(n):
            t0 = time.perf_counter()
            w.write("a", frames[i % 8], i / 30)
            ours.append(time.perf_counter() - t0)
    theirs = []
    vw = cv2.VideoWriter(str(tmp / "cv.avi"), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 90)
    for i in range(n):
        t0 = time.perf_counter()
        vw.write(frames[i % 8])
        theirs.append(time.perf_counter() - t0)
    vw.release()
    return _median_ms(ours), _median_ms(theirs)


def bench_demo() -> dict[str, float]:
    demo = REPO / "recordings" / "demo"
    loads = []
    for _ in range(3):
        t0 = time.perf_counter()
        s = load_session(demo)
        loads.append(time.perf_counter() - t0)
    decode = []
    it = iter_frames(s, "cam01")
    t0 = time.perf_counter()
    for _ in it:
        t1 = time.perf_counter()
        decode.append(t1 - t0)
        t0 = t1
    return {"load_ms": _median_ms(loads), "decode_ms": _median_ms(decode[1:]),
            "frames": len(s.cameras) * s.n_frames}


def bench_render(n: int = 30) -> tuple[float, float]:
    """Seconds to set up one 320x240 camera (static room, 3x3 rays per pixel); ms per frame with the target."""
    opts = RenderOptions()
    scene = complete_scene(paper_fig9_scene(np.random.default_rng(9)), opts)
    room = Room3D(scene, opts, 0, [])
    t0 = time.perf_counter()
    cam = scene.cameras[0]
    r = CameraRenderer(room, pinhole(cam), (cam.intrinsics.width, cam.intrinsics.height), opts.supersample)
    setup = time.perf_counter() - t0
    per = []
    rng = np.random.default_rng(1)
    for _ in range(n):
        xy = scene.target.mean + rng.normal(0, 8, 2)
        t0 = time.perf_counter()
        ob, bb = tripod_objects(xy, opts, METRES["inch"], 0.3)
        r.render(ob, [bb])
        per.append(time.perf_counter() - t0)
    return setup, _median_ms(per)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = bench_write(Path(tmp))
    print(f"write 640x480 q90: SessionWriter {ours:.2f} ms/frame median, cv2.VideoWriter(MJPG) {theirs:.2f} ms/frame "
          f"(ratio {ours / theirs:.2f}; ours is crash-safe and checkpoints)")
    if (REPO / "recordings" / "demo" / "session.toml").exists():
        d = bench_demo()
        print(f"demo session: load_session (full validation, {d['frames']} frames) {d['load_ms']:.0f} ms median; "
              f"iter_frames decode {d['decode_ms']:.2f} ms/frame (320x240)")
    setup, per = bench_render()
    print(f"synth 320x240: camera setup {setup:.2f} s, {per:.1f} ms/frame with the target (median)")


if __name__ == "__main__":
    main()
