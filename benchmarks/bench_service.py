"""Cluster head service benchmark: a live replay of 16 lab-node processes at 15 fps.

    python benchmarks/bench_service.py [--seconds 20] [--localizer bayes] [--session tracking|demo] [--reuse-kl 0]
                                       [--keys]
    python benchmarks/bench_service.py --cameras 16,32,64,128 --fps 30 [--k 9] [--processes P]
                                       [--queries queriers|gets|both]

Prints, from a frame's capture timestamp to the published estimate, the p50 and p99 latency
(target p99 <= 20 ms on loopback), and the head's selection + localization time per tick
(target <= 5 ms median), each for the steady state after a warm-up, and the head's clock-exchange
cost per node. --keys: the same over mutual TLS with the lab's access control (keys made for the
run in a temporary folder; every endpoint tls/127.0.0.1).

--cameras N,...: the head at scale, over measurement logs (`benchmarks.scale`: N cameras along the
demo room's walls, the target walking an ellipse) served by `labnode replay-measurements` in 2-4
processes at --fps; per N the same latency figures, the loop thread's CPU per tick split into
selection + localization and the rest (liveliness, candidates, queries, publication: the
bookkeeping that must not grow with the cameras not asked), and the whole head process's CPU per
tick (its zenoh, monitor and clock threads included).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.scale import bench_scale, print_query_ratios, print_scale  # noqa: E402
from camnet.keys import HEAD, Lab, init_lab  # noqa: E402
from camnet.network import Security, zenoh_config  # noqa: E402
from clusterhead.live import loop as live  # noqa: E402
from clusterhead.blas import limit_blas_threads  # noqa: E402
from clusterhead.core.planning import HeadConfig  # noqa: E402
from clusterhead.offline.nodes import free_port, start_nodes, stop_nodes  # noqa: E402
from recordings.build import demo_recipe  # noqa: E402
from recordings.session import load_session  # noqa: E402
from recordings.synth import render_session, trajectory_plan  # noqa: E402

SESSION = ROOT / "recordings" / "demo"
TRACKING = ROOT / "out" / "bench-tracking"  # rendered on first use (about 20 s), then reused


def tracking_session(path: Path = TRACKING) -> Path:
    """The demo room's 16 cameras watching the target walk an ellipse (8 s, looping seamlessly)."""
    if (path / "session.toml").is_file():
        return path
    r = demo_recipe()
    fps = 15.0
    t = np.arange(0.0, 8.0, 1 / fps)
    c = r.scene.target.mean
    xy = np.column_stack([c[0] + 18 * np.cos(2 * np.pi * t / 8), c[1] + 24 * np.sin(2 * np.pi * t / 8)])
    print(f"bench_service: rendering a tracking session into {path} (once)...", file=sys.stderr)
    render_session(path, r.scene, trajectory_plan(t, xy, fps), seed=1, opts=replace(r.opts, supersample=1),
                   progress=False)
    return path


def bench(session_path: Path, seconds: float, warmup: float, localizer: str, k: int, tick: str,
          reuse_kl: float, node_nice: int = 0, keys: bool = False) -> dict:
    session = load_session(session_path)
    scene = session.scene
    ep = f"{'tls' if keys else 'tcp'}/127.0.0.1:{free_port()}"
    records = []
    t_start = time.time()
    with tempfile.TemporaryDirectory(prefix="camnet-bench-") as tmp:
        folder = None
        if keys:
            folder = Path(tmp) / "lab-keys"
            init_lab(folder, Lab(scene.room.name, tuple(session.camera_ids)))
        stop = threading.Event()
        # From this (the main) thread: the nodes get SIGKILL when the thread that started them ends;
        # they keep retrying until the head listens.
        nodes = start_nodes(session, scene.room.name, ep, session.fps, Path(tmp), nice=node_nice, keys=folder)
        try:
            config = HeadConfig(k=k, method="greedy", localizer=localizer, reuse_kl=reuse_kl)
            security = Security(folder, HEAD) if folder else None
            summary = live.main(zenoh_config(listen=[ep], security=security), scene, config, rate=session.fps,
                                duration=seconds + warmup, stop=stop, tick_mode=tick,
                                on_tick=lambda r: records.append(r))
        finally:
            stop_nodes(nodes)
    steady = [r for r in records if r.published_ts - t_start > warmup and r.capture_ts is not None]
    lat = np.array([r.published_ts - r.capture_ts for r in steady]) * 1e3
    comp = np.array([r.compute_s for r in steady]) * 1e3
    cpu = np.array([r.compute_cpu_s for r in steady]) * 1e3
    wait = np.array([r.query_ts - r.capture_ts for r in steady]) * 1e3
    rtt = np.array([r.answers_ts - r.query_ts for r in steady]) * 1e3
    after = np.array([r.published_ts - r.answers_ts for r in steady]) * 1e3
    pct = lambda a, q: float(np.percentile(a, q)) if len(a) else float("nan")  # noqa: E731
    return {"ticks": len(steady), "latency_p50": pct(lat, 50), "latency_p99": pct(lat, 99),
            "compute_p50": pct(comp, 50), "compute_p99": pct(comp, 99), "cpu_p50": pct(cpu, 50),
            "timeouts": summary.link.timeouts, "rate_hz": len(steady) / seconds,
            "reused": summary.selections_reused, "all_ticks": summary.ticks,
            "clock_exchanges": summary.clock_exchanges, "clock_cpu_ms": summary.clock_exchange_cpu_ms,
            "clock_rtt_ms": (summary.clock_round_trips_ms or {}), "nodes": len(session.camera_ids),
            "breakdown": {name: (pct(a, 50), pct(a, 99)) for name, a in
                          (("capture->query", wait), ("query->answers", rtt), ("answers->published", after))}}


def main(argv=None) -> int:
    limit_blas_threads()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--warmup", type=float, default=6.0, help="seconds ignored at the start (node start-up)")
    p.add_argument("--localizer", default="bayes", choices=("linear", "visibility", "bayes"))
    p.add_argument("--k", type=int, default=None, help="cameras asked per tick (default 3; 9 with --cameras)")
    p.add_argument("--tick", default="frame", choices=("frame", "timer"))
    p.add_argument("--reuse-kl", type=float, default=0.05, help="0: select at every tick")
    p.add_argument("--node-nice", type=int, default=0,
                   help="run the node processes at this nice value (> 0: below the head, as on their own PCs)")
    p.add_argument("--session", choices=("tracking", "demo"), default="tracking",
                   help="tracking: the target walks an ellipse (default); demo: recordings/demo's placements")
    p.add_argument("--keys", action="store_true", help="mutual TLS and access control (keys made for the run)")
    p.add_argument("--cameras", default=None, metavar="N,...",
                   help="the head at scale: N measurement-log cameras each (e.g. 16,32,64,128; k defaults to 9)")
    p.add_argument("--fps", type=float, default=30.0, help="with --cameras: the cameras' frame rate")
    p.add_argument("--processes", type=int, default=None, help="with --cameras: replay processes (default 2-4)")
    p.add_argument("--selection-thread", choices=("off", "on", "both"), default="both",
                   help="with --cameras: select in the loop (off), in a thread of its own (on), or each in turn")
    p.add_argument("--queries", choices=("queriers", "gets", "both"), default="queriers",
                   help="with --cameras: the head's queriers, the old per-tick gets (benchmarks.scale.GetPerTick), "
                        "or both, N by N in turn, with the ratios")
    args = p.parse_args(argv)
    if args.cameras:
        return scale_main(args)
    if args.session == "demo":
        if not (SESSION / "session.toml").is_file():
            print(f"bench_service: no session at {SESSION}; skipped")
            return 0
        path = SESSION
    else:
        path = tracking_session()
    args.k = args.k or 3
    r = bench(path, args.seconds, args.warmup, args.localizer, args.k, args.tick, args.reuse_kl, args.node_nice,
              args.keys)
    print(f"bench_service: 16 lab-node processes at 15 fps ({args.session} session, "
          f"{'mutual TLS' if args.keys else 'plain TCP'}), k = {args.k} greedy, "
          f"{args.localizer} localizer, {args.tick} ticks, nodes at nice {args.node_nice}, {r['ticks']} ticks in "
          f"{args.seconds:.0f} s "
          f"({r['rate_hz']:.1f} Hz)")
    print(f"  capture -> published estimate: p50 {r['latency_p50']:.1f} ms, p99 {r['latency_p99']:.1f} ms "
          f"(target p99 <= 20 ms; ratio {r['latency_p99'] / 20.0:.2f})")
    print(f"  selection + localization per tick: median {r['compute_p50']:.2f} ms, p99 {r['compute_p99']:.2f} ms "
          f"(target median <= 5 ms; ratio {r['compute_p50'] / 5.0:.2f}); the head thread's CPU time in it: "
          f"median {r['cpu_p50']:.2f} ms (the rest: preempted by the node processes)")
    breakdown = ", ".join(f"{k} {a:.1f}/{b:.1f} ms" for k, (a, b) in r["breakdown"].items())
    print(f"  latency breakdown p50/p99: {breakdown}")
    print(f"  queries that timed out: {r['timeouts']}; selections reused (priors unchanged, --reuse-kl "
          f"{args.reuse_kl}): {r['reused']} of {r['all_ticks']} ticks")
    n_ex = max(r["clock_exchanges"], 1)
    rtts = sorted(r["clock_rtt_ms"].values())
    print(f"  clock exchanges: {r['clock_exchanges']} answered, {r['clock_cpu_ms'] / n_ex:.3f} ms of the monitor "
          f"thread's CPU each (off the tick's path); per node {r['clock_exchanges'] / r['nodes']:.1f} exchanges in "
          f"{args.seconds + args.warmup:.0f} s; kept round trips median "
          f"{rtts[len(rtts) // 2] if rtts else float('nan'):.2f} ms")
    return 0


def scale_main(args) -> int:
    ns = [int(n) for n in args.cameras.split(",")]
    k = args.k or 9
    modes = {"off": (False,), "on": (True,), "both": (False, True)}[args.selection_thread]
    paths = ("gets", "queriers") if args.queries == "both" else (args.queries,)
    for thread in modes:
        rows: dict[str, list] = {q: [] for q in paths}
        for n in ns:
            for q in paths:  # N by N in turn, so the machine's load falls on both alike
                print(f"bench_service: N = {n}, selection thread {'on' if thread else 'off'}, {q} ...",
                      file=sys.stderr)
                rows[q].append(bench_scale(n, fps=args.fps, seconds=args.seconds, warmup=args.warmup, k=k,
                                           processes=args.processes, localizer=args.localizer,
                                           reuse_kl=args.reuse_kl, selection_thread=thread,
                                           node_nice=args.node_nice, queries=q))
        for q in paths:
            print_scale(rows[q], args.fps, k, args.localizer, thread, q)
        if len(paths) == 2:
            print_query_ratios(rows["queriers"], rows["gets"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
