"""Lab-node benchmark: scan-line cost vs MOG2, node CPU with 2 cameras x 30 fps, zenoh latency, and
the CPU of measurement-log replay (128 cameras x 30 fps in 4 processes).

Run: ``.venv/bin/python -m benchmarks.bench_labnode`` (or ``python benchmarks/bench_labnode.py``).
Add ``--quick`` for a shorter run, ``--replay-only`` for the replay figure alone (``--cameras``,
``--processes``, ``--fps``). Figures go to docs/performance.md.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from camnet import protocol as P  # noqa: E402
from camnet.network import zenoh_config  # noqa: E402
from labnode import synthetic as S  # noqa: E402
from labnode.scanline import CameraProcessor  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _frames(n: int = 200) -> tuple[np.ndarray, list[np.ndarray]]:
    base = S.background(640, 480, seed=1)
    cols = S.target_path(n)
    frames = [S.render(base, float(c), occluders=(S.Occluder(500 - 2 * i, 60),), seed=i) for i, c in enumerate(cols)]
    return base, frames


def bench_scanline(n: int = 300) -> dict[str, float]:
    """Median ms per 640x480 frame on one OpenCV thread; MOG2 at one thread and at OpenCV's default."""
    base, frames = _frames(200)
    default_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    proc = CameraProcessor()
    for i in range(proc.config.learn_frames):
        proc.process(base, i, 0.0)
    times, cpu = [], []
    for k in range(n):
        f = frames[k % len(frames)]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        proc.process(f, k, 0.0)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)

    def mog2(threads: int) -> float:
        cv2.setNumThreads(threads)
        m = cv2.createBackgroundSubtractorMOG2()
        for f in frames[:20]:
            m.apply(f)
        ts, cs = [], []
        for k in range(min(n, 200)):
            f = frames[k % len(frames)]
            c0 = time.process_time()
            t0 = time.perf_counter()
            m.apply(f)
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
        return _best_block_median(ts) * 1e3, statistics.median(cs) * 1e3

    (mog_1, mog_1_cpu) = mog2(1)
    (mog_default, _) = mog2(default_threads)
    cv2.setNumThreads(default_threads)
    med = statistics.median(times) * 1e3
    med_cpu = statistics.median(cpu) * 1e3
    best = _best_block_median(times) * 1e3
    return {"scanline_median_ms": med, "scanline_cpu_median_ms": med_cpu,
            "scanline_best_block_median_ms": best,
            "mog2_1thread_cpu_median_ms": mog_1_cpu, "ratio_mog2_1thread_cpu": mog_1_cpu / med_cpu,
            "scanline_mean_ms": statistics.fmean(times) * 1e3,
            "scanline_p99_ms": float(np.percentile(times, 99)) * 1e3,
            "mog2_1thread_median_ms": mog_1, "mog2_default_median_ms": mog_default,
            "mog2_default_threads": float(default_threads),
            "ratio_mog2_1thread": mog_1 / best, "ratio_mog2_default": mog_default / best}


def _best_block_median(times: list[float], blocks: int = 6) -> float:
    """Median of the least-disturbed of ``blocks`` consecutive blocks: on a shared machine the
    other blocks measure the neighbours as much as the code (timeit's min, applied to medians)."""
    size = max(1, len(times) // blocks)
    return min(statistics.median(times[i:i + size]) for i in range(0, len(times) - size + 1, size))


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process from /proc/<pid>/stat (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def bench_node_cpu(seconds: float = 10.0) -> dict[str, float]:
    """One `labnode run` process, two file: cameras paced at 30 fps; CPU % of one core, and the
    frames per second it actually published (a subscriber in this process counts them)."""
    with tempfile.TemporaryDirectory() as tmp:
        videos = []
        for k in range(2):
            v = Path(tmp) / f"cam{k}.avi"
            S.write_video(v, n_frames=90, fps=30.0, empty_frames=10, seed=k)
            videos.append(v)
        port = _free_port()
        args = [sys.executable, "-m", "labnode", "--log-level", "warning", "run", "--room", "bench",
                "--listen", f"tcp/127.0.0.1:{port}", "--loop"]
        for k, v in enumerate(videos):
            args += ["--camera", f"cam{k}", "--source", f"file:{v}"]
        proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL)
        counts = {"cam0": 0, "cam1": 0}
        lock = threading.Lock()

        def on_sample(sample):
            cam = P.camera_id_from_key(sample.key_expr)
            with lock:
                counts[cam] += 1

        try:
            with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
                s.declare_subscriber(P.measurement_wildcard("bench"), on_sample)
                deadline = time.monotonic() + 30
                while sum(counts.values()) < 60 and time.monotonic() < deadline:
                    time.sleep(0.1)
                time.sleep(1.0)  # warm-up: imports done, backgrounds learned
                c0, t0 = _cpu_seconds(proc.pid), time.monotonic()
                with lock:
                    n0 = dict(counts)
                time.sleep(seconds)
                c1, t1 = _cpu_seconds(proc.pid), time.monotonic()
                with lock:
                    n1 = dict(counts)
        finally:
            proc.terminate()
            proc.wait(10)
    wall = t1 - t0
    return {"node_cpu_percent_of_one_core": 100.0 * (c1 - c0) / wall,
            "cam0_fps": (n1["cam0"] - n0["cam0"]) / wall, "cam1_fps": (n1["cam1"] - n0["cam1"]) / wall,
            "window_s": wall}


_PUBLISHER = r"""
import sys, time, zenoh
sys.path.insert(0, sys.argv[1])
from camnet import protocol as P
from camnet.network import zenoh_config
port, n, rate = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
with zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s:
    pub = s.declare_publisher(P.measurement_key("bench", "lat"), express=True)
    while not pub.matching_status.matching:
        time.sleep(0.01)
    time.sleep(0.5)
    for i in range(n):
        m = P.Measurement(room="bench", camera_id="lat", frame_index=i, timestamp=time.time(), seen=True,
                          center_col=320.5, width_px=14.0, image_width=640, occluder_runs=[(10.0, 70.0)],
                          node_version="bench")
        pub.put(m.to_bytes())
        time.sleep(1.0 / rate)
    time.sleep(0.5)
"""


def bench_latency(n: int = 2000, rate: float = 200.0) -> dict[str, float]:
    """Publish (another process, Measurement stamped just before put) to receive (this process)
    on loopback, including JSON encode + decode and validation."""
    port = _free_port()
    lat: list[float] = []
    done = threading.Event()

    def on_sample(sample):
        t = time.time()
        m = P.Measurement.from_bytes(sample.payload.to_bytes())
        lat.append(t - m.timestamp)
        if m.frame_index == n - 1:
            done.set()

    with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
        s.declare_subscriber(P.measurement_key("bench", "lat"), on_sample)
        pub = subprocess.Popen([sys.executable, "-c", _PUBLISHER, str(REPO), str(port), str(n), str(rate)])
        try:
            done.wait(n / rate + 30)
        finally:
            pub.wait(30)
    arr = np.array(lat) * 1e3
    return {"latency_p50_ms": float(np.percentile(arr, 50)), "latency_p99_ms": float(np.percentile(arr, 99)),
            "latency_max_ms": float(arr.max()), "latency_samples": float(arr.size), "latency_lost": float(n - arr.size)}


def _write_logs(folder: Path, cameras: int, fps: float, seconds: float) -> list[Path]:
    """One synthetic measurement log per camera: a target seen, two occluder runs, `fps` frames/s."""
    folder.mkdir(parents=True, exist_ok=True)
    t0 = 1_700_000_000.0
    rng = np.random.default_rng(0)
    paths = []
    for c in range(cameras):
        cam = f"cam{c:03d}"
        phase = rng.uniform(0, 1 / fps)  # cameras are not in step, as in a real lab
        lines = []
        for i in range(int(seconds * fps)):
            m = P.Measurement(room="bench", camera_id=cam, frame_index=i, timestamp=t0 + phase + i / fps, seen=True,
                              center_col=float(100 + i % 300) + 0.25, width_px=12.0, image_width=640,
                              occluder_runs=((10.0, 40.0), (400.0, 460.0)), node_version="bench")
            lines.append(m.to_bytes())
        path = folder / f"{cam}.jsonl"
        path.write_bytes(b"\n".join(lines) + b"\n")
        paths.append(path)
    return paths


def bench_replay_cpu(cameras: int = 128, processes: int = 4, fps: float = 30.0, seconds: float = 10.0) -> dict:
    """`processes` replay-measurements processes serving `cameras` logs at `fps`: the CPU % of one
    core they use together (after start-up), and the measurements/s a subscriber here received."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = _write_logs(Path(tmp) / "logs", cameras, fps, seconds + 6.0)
        port = _free_port()
        got = [0]
        lock = threading.Lock()

        def on_sample(_sample):
            with lock:
                got[0] += 1

        with zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as session:
            sub = session.declare_subscriber(P.measurement_wildcard("bench"), on_sample)
            procs = [subprocess.Popen([sys.executable, "-m", "labnode", "--log-level", "warning",
                                       "replay-measurements", *map(str, paths[k::processes]),
                                       "--connect", f"tcp/127.0.0.1:{port}"], cwd=REPO)
                     for k in range(processes)]
            try:
                time.sleep(4.0)  # start-up: imports, reading the logs, the first frames
                cpu0 = sum(_cpu_seconds(p.pid) for p in procs)
                n0, t0 = got[0], time.monotonic()
                time.sleep(seconds)
                cpu1 = sum(_cpu_seconds(p.pid) for p in procs)
                n1, t1 = got[0], time.monotonic()
            finally:
                for p in procs:
                    p.terminate()
                for p in procs:
                    p.wait(20)
            sub.undeclare()
    dt = t1 - t0
    return {"replay_cpu_percent_of_one_core": 100 * (cpu1 - cpu0) / dt, "replay_received_per_s": (n1 - n0) / dt,
            "replay_expected_per_s": cameras * fps, "window_s": dt, "cameras": cameras, "processes": processes}


def _print_replay(r: dict) -> None:
    print(f"replay-measurements, {r['cameras']} cameras x {r['replay_expected_per_s'] / r['cameras']:.0f} fps in "
          f"{r['processes']} processes: {r['replay_cpu_percent_of_one_core']:.1f} % of one core together over "
          f"{r['window_s']:.1f} s; received {r['replay_received_per_s']:.0f} of {r['replay_expected_per_s']:.0f} "
          "measurements/s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter run")
    ap.add_argument("--replay-only", action="store_true", help="only the measurement-log replay figure")
    ap.add_argument("--cameras", type=int, default=128, help="replay: cameras (default 128)")
    ap.add_argument("--processes", type=int, default=4, help="replay: processes (default 4)")
    ap.add_argument("--fps", type=float, default=30.0, help="replay: frames/s per camera (default 30)")
    args = ap.parse_args(argv)
    if args.replay_only:
        _print_replay(bench_replay_cpu(args.cameras, args.processes, args.fps, 4.0 if args.quick else 10.0))
        return 0
    print(f"labnode benchmark; load average before: {_loadavg()} on {os.cpu_count()} CPUs "
          "(wall-clock figures suffer when the machine is shared; CPU-time figures much less)")
    s = bench_scanline(150 if args.quick else 600)
    print(f"scan-line 640x480, 1 thread: median {s['scanline_median_ms']:.3f} ms wall "
          f"(best-block median {s['scanline_best_block_median_ms']:.3f}), {s['scanline_cpu_median_ms']:.3f} ms CPU; "
          f"mean wall {s['scanline_mean_ms']:.3f}, p99 wall {s['scanline_p99_ms']:.3f}  target <= 0.5 ms")
    print(f"MOG2 640x480 (best-block medians): {s['mog2_1thread_median_ms']:.3f} ms on 1 thread "
          f"({s['mog2_1thread_cpu_median_ms']:.3f} ms CPU), {s['mog2_default_median_ms']:.3f} ms on "
          f"{int(s['mog2_default_threads'])} threads; MOG2 / scan-line = {s['ratio_mog2_1thread']:.1f}x (1 thread), "
          f"{s['ratio_mog2_1thread_cpu']:.1f}x (CPU time), {s['ratio_mog2_default']:.1f}x "
          f"(MOG2 on {int(s['mog2_default_threads'])} threads)")
    c = bench_node_cpu(4.0 if args.quick else 10.0)
    print(f"node, 2 cameras x 30 fps (file: MJPEG 640x480, decode included): "
          f"{c['node_cpu_percent_of_one_core']:.1f} % of one core over {c['window_s']:.1f} s; "
          f"published {c['cam0_fps']:.1f} + {c['cam1_fps']:.1f} fps  target < 25 %")
    lat = bench_latency(500 if args.quick else 2000)
    print(f"publish->receive on loopback (JSON Measurement, other process): p50 {lat['latency_p50_ms']:.3f} ms, "
          f"p99 {lat['latency_p99_ms']:.3f} ms, max {lat['latency_max_ms']:.3f} ms, "
          f"{int(lat['latency_samples'])} samples, {int(lat['latency_lost'])} lost  target p99 <= 2 ms")
    _print_replay(bench_replay_cpu(args.cameras, args.processes, args.fps, 4.0 if args.quick else 10.0))
    print(f"load average after: {_loadavg()}")
    return 0


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
