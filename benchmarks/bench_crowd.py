"""The live head tracking everyone (`clusterhead run --people`, clusterhead.core.crowd_head) with N
synthetic walkers: ticks per second against the nodes' frame rate.

    python benchmarks/bench_crowd.py [--walkers 16] [--fps 30] [--seconds 15] [--k 3] [--selection-thread] [--no-people]

The demo room's 16 cameras (recordings/walkers' scene has 8 of them; here all 16, with the same
`[people]` body) watch N walkers on random-waypoint paths, the last wearing the target colour. What
ideal nodes would send for them (clusterhead.core.crowd_views: every run with its foot row, the
marked walker's centre column unless a nearer walker covers it) is written as measurement logs
(`labnode.mlog`) and served by `labnode replay-measurements` (2 processes) at --fps, so the head
meets real zenoh, real queries and real clocks without 16 video decoders. The head runs in this
process, frame-locked, after a warm-up; printed: ticks/s (of --fps), the tick's compute (selection,
fusion, detection, tracking) p50 / p90, the people tracked, how many ticks selected for everyone.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from camnet import protocol as P  # noqa: E402
from camnet.network import zenoh_config  # noqa: E402
from camnet.scene import load_scene  # noqa: E402
from clusterhead.blas import limit_blas_threads  # noqa: E402
from clusterhead.core.crowd_head import CrowdHead  # noqa: E402
from clusterhead.core.crowd_views import ideal_answers  # noqa: E402
from clusterhead.core.planning import HeadConfig  # noqa: E402
from clusterhead.live import loop as live  # noqa: E402
from clusterhead.offline.nodes import free_port, start_log_nodes, stop_nodes  # noqa: E402
from labnode.mlog import MeasurementLogWriter  # noqa: E402
from recordings.synth.render import people_paths  # noqa: E402

DEMO = ROOT / "recordings" / "demo" / "scene.toml"
WALKERS = ROOT / "recordings" / "walkers" / "scene.toml"


def crowd_scene():
    """The demo room's 16 cameras with the walkers session's `[people]`."""
    return replace(load_scene(DEMO), people_given=load_scene(WALKERS).people_given,
                   moving_occluders=replace(load_scene(DEMO).moving_occluders, priors=()))


def write_logs(scene, walkers: int, fps: float, seconds: float, folder: Path, seed: int = 0) -> list[Path]:
    """One log per camera: its NodeInfo, then what an ideal node sends each frame."""
    frames = int(round(seconds * fps))
    paths = people_paths(scene, walkers, frames, fps, 0.9 / 0.0254, 2 * scene.people.radius,
                         np.random.default_rng((seed, 3)))
    writers = {c.id: MeasurementLogWriter(folder, c.id) for c in scene.cameras}
    for cam in scene.cameras:
        intr = cam.intrinsics
        writers[cam.id].write(P.NodeInfo(scene.room.name, cam.id, (intr.width, intr.height), "synthetic:bench_crowd",
                                         fps, "bench-crowd", "bench-crowd", foot_rows=True).to_bytes())
    for f in range(frames):
        for cid, m in ideal_answers(scene, paths[f], walkers - 1, f, 1.0 + f / fps).items():
            writers[cid].write(m.to_bytes())
    for w in writers.values():
        w.close()
    return [w.path for w in writers.values()]


def warm_up(scene, k: int) -> None:
    """Compile the kernels (numba) before the clock matters."""
    head = CrowdHead(scene, HeadConfig(k=k))
    xy = np.array([[40.0 + 12 * i, 40.0 + 9 * i] for i in range(6)])
    for f in range(4):
        plan = head.plan(1.0 + f / 30, scene.camera_ids)
        head.finish(plan, ideal_answers(scene, xy, 0, f, 1.0 + f / 30, plan.camera_ids))


def bench(walkers: int, fps: float, seconds: float, k: int, selection_thread: bool, warmup: float = 4.0,
          people: bool = True) -> dict:
    scene = crowd_scene()
    warm_up(scene, k)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        logs = write_logs(scene, walkers, fps, seconds + warmup + 6.0, tmp / "logs")
        ep = f"tcp/127.0.0.1:{free_port()}"
        nodes = start_log_nodes(logs, ep, tmp, processes=2)
        records: list[live.TickRecord] = []
        stop = threading.Event()
        t_first: list[float] = []

        def on_tick(rec: live.TickRecord) -> None:
            if not t_first:
                t_first.append(rec.published_ts)
            if rec.published_ts - t_first[0] >= warmup:
                records.append(rec)
            if rec.published_ts - t_first[0] >= warmup + seconds:
                stop.set()

        try:
            summary = live.main(zenoh_config(listen=[ep]), scene, HeadConfig(k=k), rate=fps, duration=seconds + 60,
                                stop=stop, on_tick=on_tick, people=people, selection_thread=selection_thread)
        finally:
            stop_nodes(nodes)
    span = records[-1].published_ts - records[0].published_ts if len(records) > 1 else float("nan")
    compute = np.array([r.compute_s for r in records]) * 1e3
    return {"walkers": walkers, "fps": fps, "k": k, "selection_thread": selection_thread, "people": people,
            "ticks_per_s": (len(records) - 1) / span if span > 0 else None,
            "compute_ms_p50": float(np.percentile(compute, 50)), "compute_ms_p90": float(np.percentile(compute, 90)),
            "ticks": len(records), "failed_ticks": summary.failed_ticks}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--walkers", type=int, default=16)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--k", type=int, default=3)
    p.add_argument("--selection-thread", action="store_true")
    p.add_argument("--no-people", action="store_true", help="the head tracks the target alone (the baseline)")
    args = p.parse_args(argv)
    limit_blas_threads()
    print(json.dumps(bench(args.walkers, args.fps, args.seconds, args.k, args.selection_thread,
                           people=not args.no_people)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
