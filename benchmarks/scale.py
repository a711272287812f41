"""A lab of N cameras for the scale benchmark: the scene, and the measurement logs its nodes would
have written while the target walked an ellipse (`labnode run --log-measurements` format,
`labnode.mlog`), so `labnode replay-measurements` can stand in for N cameras on a small machine.

    python -m benchmarks.scale --cameras 128 --fps 30 --seconds 20 --out out/bench-scale

The room is the demo's (`recordings/demo`, 264 x 228 inches, the paper's Fig. 9 set-up) with its
cameras' lenses and noise model; the N cameras stand evenly along the walls, each aimed at a point
near the room's centre. A camera sees the target when the target's centre projects into its image
and lies within its field of view; its column is the camera model's projection
(`camnet.camera.PinholeCamera.project_floor`) plus noise of the scene's model,
sigma_v^2 = sigma_o^2 + zeta d^2 (scene units at distance d, turned into pixels). Every camera runs
at `fps` with its own phase, as free-running cameras do. Deterministic for a seed.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from camnet import protocol as P  # noqa: E402
from camnet.camera import PinholeCamera  # noqa: E402
from camnet.network import zenoh_config  # noqa: E402
from camnet.scene import Scene, SelectionConfig, load_scene, save_scene  # noqa: E402
from clusterhead.live import loop as live  # noqa: E402
from clusterhead.live import queries as live_queries  # noqa: E402
from clusterhead.core.planning import Head, HeadConfig  # noqa: E402
from clusterhead.offline.nodes import free_port, start_log_nodes, stop_nodes  # noqa: E402
from labnode.mlog import MeasurementLogWriter, log_path, read_log  # noqa: E402

DEMO_SCENE = ROOT / "recordings" / "demo" / "scene.toml"
T0 = 1_700_000_000.0  # s: the logs' first capture time (replay-measurements shifts it to "now")
TARGET_WIDTH = 12.0  # scene units: the target's width, for the scan-line run's width in pixels


def perimeter_points(boundary: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points evenly spaced along a closed polygon (a random start), (n, 2)."""
    b = np.asarray(boundary, float)
    edges = np.roll(b, -1, axis=0) - b
    lengths = np.linalg.norm(edges, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = (rng.uniform(0, cum[-1] / n) + np.arange(n) * cum[-1] / n) % cum[-1]
    i = np.searchsorted(cum, s, side="right") - 1
    return b[i] + edges[i] * ((s - cum[i]) / lengths[i])[:, None]


def scale_scene(cameras: int, seed: int = 0, k: int = 9) -> Scene:
    """The demo room with `cameras` cameras along its walls, each aimed near the room's centre."""
    base = load_scene(DEMO_SCENE)
    rng = np.random.default_rng(seed)
    centre = base.room.center
    inset = 0.5  # scene units: a camera on the wall stands just inside it
    pos = perimeter_points(base.room.boundary, cameras, rng)
    pos = pos + (centre - pos) / np.linalg.norm(centre - pos, axis=1, keepdims=True) * inset
    aims = centre + rng.normal(0.0, 25.0, (cameras, 2))
    width = len(str(cameras - 1))
    cams = []
    for i in range(cameras):
        template = base.cameras[i % len(base.cameras)]
        d = aims[i] - pos[i]
        cams.append(replace(template, id=f"cam{i:0{max(width, 2)}d}", position=pos[i],
                            theta=math.atan2(d[1], d[0])))
    room = replace(base.room, name=f"scale{cameras}")
    return replace(base, room=room, cameras=tuple(cams), selection=replace(base.selection or SelectionConfig(), k=k))


def ellipse_path(scene: Scene, t: np.ndarray, period: float = 8.0) -> np.ndarray:
    """The target's floor position (len(t), 2) at times t (s): an ellipse about the prior's mean."""
    c = np.asarray(scene.target.mean, float)
    return np.column_stack([c[0] + 18 * np.cos(2 * np.pi * t / period), c[1] + 24 * np.sin(2 * np.pi * t / period)])


@dataclass(frozen=True)
class CameraTrack:
    """One camera's view of the walk: per frame, its capture time, whether it sees, its column."""

    timestamps: np.ndarray  # (F,) s
    seen: np.ndarray  # (F,) bool
    columns: np.ndarray  # (F,) px (NaN when not seen)
    widths: np.ndarray  # (F,) px


def camera_track(camera, fps: float, frames: int, scene: Scene, rng: np.random.Generator) -> CameraTrack:
    intr = camera.intrinsics
    pin = PinholeCamera.from_floor(camera.position, camera.height, camera.theta, camera.tilt, intr)
    stamps = T0 + rng.uniform(0, 1 / fps) + np.arange(frames) / fps
    xy = ellipse_path(scene, stamps - T0)
    cols, depth = pin.project_floor(xy)
    rel = xy - camera.position
    dist = np.linalg.norm(rel, axis=1)
    angle = np.arctan2(rel[:, 1], rel[:, 0]) - camera.theta
    angle = (angle + np.pi) % (2 * np.pi) - np.pi
    sigma_px = np.sqrt(camera.sigma_o ** 2 + camera.zeta * dist ** 2) / np.maximum(depth, 1e-9) * intr.fx
    cols = cols + rng.normal(0.0, 1.0, frames) * sigma_px
    seen = (depth > 1e-6) & (np.abs(angle) <= camera.fov / 2) & (cols >= -0.5) & (cols <= intr.width - 0.5)
    widths = np.where(seen, TARGET_WIDTH / np.maximum(depth, 1e-9) * intr.fx, 0.0)
    return CameraTrack(stamps, seen, np.where(seen, cols, np.nan), widths)


def write_logs(scene: Scene, folder: Path, fps: float, seconds: float, seed: int = 0) -> list[Path]:
    """One `<camera>.jsonl` per camera in `folder` (its NodeInfo, then a Measurement per frame)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    frames = int(round(seconds * fps))
    paths = []
    for cam in scene.cameras:
        path = log_path(folder, cam.id)
        path.unlink(missing_ok=True)
        track = camera_track(cam, fps, frames, scene, rng)
        writer = MeasurementLogWriter(folder, cam.id)
        intr = cam.intrinsics
        writer.write(P.NodeInfo(room=scene.room.name, camera_id=cam.id, resolution=(intr.width, intr.height),
                                source="synthetic:benchmarks.scale", fps=fps, version="scale-bench",
                                hostname="scale-bench").to_bytes())
        for i in range(frames):
            seen = bool(track.seen[i])
            writer.write(P.Measurement(room=scene.room.name, camera_id=cam.id, frame_index=i,
                                       timestamp=float(track.timestamps[i]), seen=seen,
                                       center_col=float(track.columns[i]) if seen else None,
                                       width_px=float(track.widths[i]), image_width=intr.width,
                                       node_version="scale-bench").to_bytes())
        writer.close()
        paths.append(path)
    return paths


def make_lab(folder: Path, cameras: int, fps: float, seconds: float, seed: int = 0) -> tuple[Path, Path]:
    """The scene file and the logs folder of an N-camera lab under `folder` (reused when present)."""
    scene_path, logs = folder / "scene.toml", folder / "logs"
    stamp = folder / f"made-{cameras}-{fps:g}-{seconds:g}-{seed}"
    if stamp.is_file() and scene_path.is_file():
        return scene_path, logs
    scene = scale_scene(cameras, seed)
    folder.mkdir(parents=True, exist_ok=True)
    save_scene(scene, scene_path)
    write_logs(scene, logs, fps, seconds, seed)
    stamp.write_text("")
    return scene_path, logs


@dataclass(frozen=True)
class ScaleFigures:
    """One N's head figures (ms; CPU in ms per published tick)."""

    cameras: int
    processes: int
    ticks: int
    rate_hz: float
    latency_p50: float
    latency_p99: float
    tick_cpu_p50: float  # the loop thread, whole tick
    tick_cpu_p99: float
    compute_cpu_p50: float  # of which selection + localization
    bookkeeping_cpu_p50: float  # the rest: refresh, candidates, queries, publication
    bookkeeping_cpu_p99: float
    process_cpu_per_tick: float  # every thread of the head process
    timeouts: int
    reused: int
    all_ticks: int
    rms_error: float  # scene units, the published fixes against the walk
    breakdown_p99: tuple[float, float, float] = (0.0, 0.0, 0.0)  # capture->query, query->answers, answers->published


class GetPerTick:
    """The query path before issue 22, kept here to measure against: one `Session.get` per camera
    per tick on its exact key (the same interface as `clusterhead.live.queries.CameraQuerier`)."""

    def __init__(self, session, room: str, camera_id: str, timeout: float):
        self.session, self.camera_id, self.timeout = session, camera_id, timeout
        self.key = P.query_key(room, camera_id)

    def get(self, request: P.MeasurementRequest):
        return self.session.get(self.key, payload=request.to_bytes(), timeout=self.timeout)

    def close(self) -> None:
        pass


QUERY_PATHS = {"queriers": None, "gets": GetPerTick}  # None: the head's own (CameraQuerier)


@contextlib.contextmanager
def query_path(name: str):
    """The head's per-camera queries made the `name` way (QUERY_PATHS) while the block runs."""
    own = live_queries.CameraQuerier
    live_queries.CameraQuerier = QUERY_PATHS[name] or own
    try:
        yield
    finally:
        live_queries.CameraQuerier = own


def _pct(a, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


def bench_scale(cameras: int, *, fps: float = 30.0, seconds: float = 20.0, warmup: float = 6.0, k: int = 9,
                processes: int | None = None, localizer: str = "bayes", reuse_kl: float = 0.05,
                selection_thread: bool = False, node_nice: int = 0, queries: str = "queriers",
                out: Path = ROOT / "out" / "bench-scale") -> ScaleFigures:
    """The head (in this process) over `cameras` measurement-log nodes at `fps`, k-greedy; `queries`:
    how it asks the cameras (QUERY_PATHS: its queriers, or the old path's gets to compare)."""
    processes = processes or (2 if cameras <= 32 else 4)
    span = seconds + warmup + 8.0
    scene_path, logs = make_lab(out / str(cameras), cameras, fps, span)
    scene = load_scene(scene_path)
    ep = f"tcp/127.0.0.1:{free_port()}"
    shift = int(math.ceil(time.time() + 3.0 - T0))  # the logs' first frame plays about 3 s from now
    records, cpu_marks = [], []
    t_start = time.time()

    def on_tick(rec) -> None:
        records.append(rec)
        if not cpu_marks and rec.published_ts - t_start > warmup:
            cpu_marks.append((time.process_time(), len(records)))

    with tempfile.TemporaryDirectory(prefix="camnet-scale-") as tmp:
        nodes = start_log_nodes(sorted(logs.glob("*.jsonl")), ep, Path(tmp), processes=processes, shift=shift,
                                nice=node_nice)
        try:
            config = HeadConfig(k=min(k, cameras), method="greedy", localizer=localizer, reuse_kl=reuse_kl)
            with query_path(queries):
                summary = live.main(zenoh_config(listen=[ep]), scene, config, rate=fps, duration=seconds + warmup,
                                    stop=threading.Event(), tick_mode="frame", on_tick=on_tick,
                                    selection_thread=selection_thread)
            cpu_end = time.process_time()
        finally:
            stop_nodes(nodes)
    first = cpu_marks[0][1] - 1 if cpu_marks else len(records)
    steady = [r for r in records[first:] if r.capture_ts is not None]
    lat = np.array([r.published_ts - r.capture_ts for r in steady]) * 1e3
    tick_cpu = np.array([r.tick_cpu_s for r in steady]) * 1e3
    comp = np.array([r.compute_cpu_s for r in steady]) * 1e3
    truth = ellipse_path(scene, np.array([r.capture_ts - shift - T0 for r in steady]))
    errors = [np.linalg.norm(np.asarray(r.mean) - t) for r, t in zip(steady, truth) if r.mean is not None]
    proc_cpu = (cpu_end - cpu_marks[0][0]) / max(len(records) - first, 1) * 1e3 if cpu_marks else float("nan")
    return ScaleFigures(cameras, processes, len(steady), len(steady) / seconds, _pct(lat, 50), _pct(lat, 99),
                        _pct(tick_cpu, 50), _pct(tick_cpu, 99), _pct(comp, 50), _pct(tick_cpu - comp, 50),
                        _pct(tick_cpu - comp, 99), proc_cpu, summary.link.timeouts, summary.selections_reused,
                        summary.ticks, float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan"),
                        tuple(_pct(np.array(a) * 1e3, 99) for a in (
                            [r.query_ts - r.capture_ts for r in steady], [r.answers_ts - r.query_ts for r in steady],
                            [r.published_ts - r.answers_ts for r in steady])))


def print_scale(rows: list[ScaleFigures], fps: float, k: int, localizer: str, thread: bool = False,
                queries: str = "queriers") -> None:
    print(f"bench_service --cameras: measurement-log nodes at {fps:g} fps, k = {k} greedy, {localizer} localizer, "
          f"frame ticks, selection {'in a thread of its own' if thread else 'in the loop'}, queries by {queries} "
          "(ms; CPU per published tick)")
    print(f"{'N':>4} {'procs':>5} {'ticks/s':>7} {'lat p50':>8} {'lat p99':>8} {'tick CPU p50/p99':>17} "
          f"{'sel+loc p50':>11} {'rest p50/p99':>13} {'process/tick':>12} {'timeouts':>8} {'reused':>11} "
          f"{'rms err':>7}")
    for r in rows:
        print(f"{r.cameras:>4} {r.processes:>5} {r.rate_hz:>7.1f} {r.latency_p50:>8.1f} {r.latency_p99:>8.1f} "
              f"{r.tick_cpu_p50:>8.2f}/{r.tick_cpu_p99:<8.2f} {r.compute_cpu_p50:>11.2f} "
              f"{r.bookkeeping_cpu_p50:>6.2f}/{r.bookkeeping_cpu_p99:<6.2f} {r.process_cpu_per_tick:>12.2f} "
              f"{r.timeouts:>8} {r.reused:>5}/{r.all_ticks:<5} {r.rms_error:>7.2f}")
    parts = [f"N = {r.cameras}: " + " / ".join(f"{v:.1f}" for v in r.breakdown_p99) for r in rows]
    print("  p99 of capture -> query / query -> answers / answers -> published: " + "; ".join(parts))
    if rows:
        last = rows[-1]
        print(f"  goal: p99 <= 20 ms at N = {last.cameras}: ratio {last.latency_p99 / 20.0:.2f}; bookkeeping per "
              f"tick at N = {last.cameras} vs N = {rows[0].cameras}: ratio "
              f"{last.bookkeeping_cpu_p50 / max(rows[0].bookkeeping_cpu_p50, 1e-9):.2f} (flat: about 1)")


def print_query_ratios(new: list[ScaleFigures], old: list[ScaleFigures]) -> None:
    """The queriers' figures as ratios to the per-tick gets' of the same run, N by N."""
    print("  queriers / gets, same run (below 1: better; ticks/s above 1: better):")
    for a, b in zip(new, old):
        ratio = lambda x, y: x / y if y else float("nan")  # noqa: E731
        print(f"  N = {a.cameras:>4}: ticks/s {ratio(a.rate_hz, b.rate_hz):.2f}, latency p50 "
              f"{ratio(a.latency_p50, b.latency_p50):.2f} p99 {ratio(a.latency_p99, b.latency_p99):.2f}, query -> "
              f"answers p99 {ratio(a.breakdown_p99[1], b.breakdown_p99[1]):.2f}, rest CPU p50 "
              f"{ratio(a.bookkeeping_cpu_p50, b.bookkeeping_cpu_p50):.2f}, process CPU per tick "
              f"{ratio(a.process_cpu_per_tick, b.process_cpu_per_tick):.2f}")


PROBE_MODES = ("get", "querier", "room-wildcard")


def probe_queries(cameras: int, k: int, processes: int = 2, rounds: int = 300, fps: float = 30.0,
                  out: Path = ROOT / "out" / "bench-scale") -> dict[str, dict[str, np.ndarray]]:
    """Bare zenoh queries (no head): k random cameras' latest measurements asked at once, `rounds`
    times at `fps`, from `processes` log-replay processes, three ways interleaved round by round
    (so the machine's load falls on all alike): "get", one `Session.get` per camera per round (the
    head before issue 22); "querier", one `Session.declare_querier` per camera, declared once and
    reused (the head now); "room-wildcard", one get on the room's `node/*/query`, the only single
    key expression over several cameras zenoh's key expressions can write (no alternation), which
    reaches every camera of the room and keeps the k asked. Per mode: the time to issue and to have
    every asked camera's answer, ms."""
    scene_path, logs = make_lab(out / str(cameras), cameras, fps, 40.0)
    scene = load_scene(scene_path)
    room = scene.room.name
    ep = f"tcp/127.0.0.1:{free_port()}"
    shift = int(math.ceil(time.time() + 3.0 - T0))
    times = {m: ([], []) for m in PROBE_MODES}
    with tempfile.TemporaryDirectory() as tmp:
        nodes = start_log_nodes(sorted(logs.glob("*.jsonl")), ep, Path(tmp), processes=processes, shift=shift)
        try:
            with zenoh.open(zenoh_config(listen=[ep])) as session:
                time.sleep(8.0)  # every node connected and publishing
                queriers = {c: session.declare_querier(P.query_key(room, c), timeout=0.1) for c in scene.camera_ids}
                wildcard = f"{P.KEY_PREFIX}/{room}/node/*/query"
                rng = np.random.default_rng(0)
                request = P.MeasurementRequest().to_bytes()
                for i in range(rounds):
                    cams = [str(c) for c in rng.choice(scene.camera_ids, min(k, cameras), replace=False)]
                    mode = PROBE_MODES[i % len(PROBE_MODES)]
                    t0 = time.perf_counter()
                    if mode == "get":
                        handles = [session.get(P.query_key(room, c), payload=request, timeout=0.1) for c in cams]
                    elif mode == "querier":
                        handles = [queriers[c].get(payload=request) for c in cams]
                    else:
                        handles = [session.get(wildcard, payload=request, timeout=0.1)]
                    t1 = time.perf_counter()
                    if mode == "room-wildcard":
                        wanted = {P.query_key(room, c) for c in cams}
                        for reply in handles[0]:  # every camera answers; the asked ones are kept
                            if reply.ok is not None and str(reply.ok.key_expr) in wanted:
                                wanted.discard(str(reply.ok.key_expr))
                                if not wanted:
                                    break
                    else:
                        for h in handles:
                            list(h)
                    times[mode][0].append(t1 - t0)
                    times[mode][1].append(time.perf_counter() - t0)
                    time.sleep(1 / fps)
                for q in queriers.values():
                    q.undeclare()
        finally:
            stop_nodes(nodes)
    return {m: {"issue": np.array(a) * 1e3, "total": np.array(b) * 1e3} for m, (a, b) in times.items()}


def print_probe(cameras: int, k: int, r: dict[str, dict[str, np.ndarray]]) -> None:
    """Each mode's percentiles, and its medians as ratios to the per-camera gets of the same run."""
    base = {name: np.median(a) for name, a in r["get"].items()}
    for mode, arrays in r.items():
        pct = {name: np.percentile(a, [50, 90, 99]) for name, a in arrays.items()}
        print(f"{cameras} cameras, {k} asked, {mode:>13}: issued in {pct['issue'][0]:.2f} ms (p50, ratio "
              f"{pct['issue'][0] / base['issue']:.2f}), every answer in {pct['total'][0]:.2f} / "
              f"{pct['total'][1]:.2f} / {pct['total'][2]:.2f} ms (p50 / p90 / p99; p50 ratio to get "
              f"{pct['total'][0] / base['total']:.2f})")


def selection_lag(cameras: int, lag: int, ticks: int = 300, k: int = 9, fps: float = 30.0,
                  out: Path = ROOT / "out" / "bench-scale") -> np.ndarray:
    """What a selection `lag` ticks old costs (`clusterhead run --selection-thread`): the head
    tracks the logged walk, selecting fresh at every tick; per tick (after 30), the predicted MSE
    of the subset chosen `lag` ticks before under this tick's priors, over the fresh one's."""
    scene_path, logs = make_lab(out / str(cameras), cameras, fps, 40.0)
    scene = load_scene(scene_path)
    by_camera = {p.stem: read_log(p) for p in sorted(logs.glob("*.jsonl"))}
    head = Head(scene, HeadConfig(k=k, method="greedy", localizer="bayes", reuse_kl=0.0))
    alive = set(by_camera)
    sizes = {c: (lg.info.resolution if lg.info else (320, 240)) for c, lg in by_camera.items()}
    plans, ratios = [], []
    for i in range(ticks):
        plan = head.plan(T0 + i / fps, alive, sizes)
        plans.append(plan)
        if i > 30 and len(plans) > lag:
            index = {c: j for j, c in enumerate(plan.room.cameras.ids)}
            old = [index[c] for c in plans[-1 - lag].camera_ids]
            ratios.append(plan.metric.mse(old) / plan.selection.mse)
        head.finish(plan, {c: by_camera[c].measurements[i] for c in plan.camera_ids}, sizes)
    return np.array(ratios)


def tick_budget(cameras: int, ticks: int = 300, k: int = 9, fps: float = 30.0, reuse_kl: float = 0.05,
                out: Path = ROOT / "out" / "bench-scale") -> dict[str, np.ndarray]:
    """The head's per-tick compute alone (no network), on the logged walk: `Head.plan` (the tracker's
    prior, the selection or its reuse, the localizer's preparation) and `Head.finish` (the Bayes
    localizer on the k answers, the tracker's update), thread CPU per tick after 30 ticks, ms."""
    scene_path, logs = make_lab(out / str(cameras), cameras, fps, 40.0)
    scene = load_scene(scene_path)
    by_camera = {p.stem: read_log(p) for p in sorted(logs.glob("*.jsonl"))}
    head = Head(scene, HeadConfig(k=k, method="greedy", localizer="bayes", reuse_kl=reuse_kl))
    alive = set(by_camera)
    sizes = {c: (lg.info.resolution if lg.info else (320, 240)) for c, lg in by_camera.items()}
    plan_ms, finish_ms, fresh = [], [], []
    for i in range(ticks):
        t0 = time.thread_time()
        plan = head.plan(T0 + i / fps, alive, sizes)
        t1 = time.thread_time()
        head.finish(plan, {c: by_camera[c].measurements[i] for c in plan.camera_ids}, sizes)
        t2 = time.thread_time()
        if i >= 30:
            plan_ms.append((t1 - t0) * 1e3)
            finish_ms.append((t2 - t1) * 1e3)
            fresh.append(not plan.reused)
    fresh_a = np.array(fresh)
    return {"plan": np.array(plan_ms), "finish": np.array(finish_ms), "fresh": fresh_a}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=128)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "bench-scale")
    p.add_argument("--probe-queries", type=int, default=None, metavar="K",
                   help="instead: time bare zenoh queries of K cameras at once (gets, queriers, one room-wide "
                        "get) against the lab's log-replay nodes")
    p.add_argument("--selection-lag", type=int, default=None, metavar="T",
                   help="instead: the predicted-MSE cost of selections 1..T ticks old along the walk")
    p.add_argument("--tick-budget", action="store_true",
                   help="instead: the head's per-tick compute alone (plan, Bayes localizer) on the logged walk")
    args = p.parse_args(argv)
    if args.tick_budget:
        for reuse in (0.0, 0.05):
            r = tick_budget(args.cameras, fps=args.fps, reuse_kl=reuse)
            f = r["fresh"]
            print(f"{args.cameras} cameras, k = 9, reuse_kl {reuse:g} ({int(f.sum())} of {len(f)} ticks selected "
                  f"afresh): plan p50 {np.median(r['plan']):.2f} ms (fresh {np.median(r['plan'][f]):.2f}), finish "
                  f"(Bayes localizer + tracker) p50 {np.median(r['finish']):.2f} ms, p99 "
                  f"{np.percentile(r['finish'], 99):.2f} ms (thread CPU)")
        return 0
    if args.selection_lag:
        for lag in range(1, args.selection_lag + 1):
            r = selection_lag(args.cameras, lag, fps=args.fps)
            print(f"{args.cameras} cameras, a selection {lag} tick(s) old: predicted MSE / a fresh one's median "
                  f"{np.median(r):.4f}, p99 {np.percentile(r, 99):.4f}, worst {r.max():.4f} ({len(r)} ticks)")
        return 0
    if args.probe_queries:
        for k in sorted({1, args.probe_queries}):
            print_probe(args.cameras, k, probe_queries(args.cameras, k, fps=args.fps))
        return 0
    scene_path, logs = make_lab(args.out / str(args.cameras), args.cameras, args.fps, args.seconds, args.seed)
    print(f"scene {scene_path}, logs {logs} ({args.cameras} cameras, {args.fps:g} fps, {args.seconds:g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
