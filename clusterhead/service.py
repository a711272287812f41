"""The cluster head service: discover nodes, select, query only the selected, localize, track, publish.

`clusterhead run --scene SCENE.toml` runs it live. One tick:

1. the target prior comes from the tracker (scene `[target]` prior before the first fix);
   the moving-occluder priors from the scene, or from `camnet/<room>/occluders` when another
   tracker publishes them there (a JSON list of {"mean", "cov"});
2. the candidates are the cameras that are alive (liveliness tokens) and in the scene;
3. select k of them (greedy / optimal / closest / uniform) with the occlusion-aware metric;
4. query only those nodes, all at once, with a timeout: a node that does not answer in time, or
   answers with something malformed, counts as not seeing; a tick never waits longer than the timeout;
5. localize (linear / visibility / bayes), update the tracker, publish the Estimate, log to Rerun.

The brain (`Head`) is free of I/O; `NodeLink` is the zenoh edge; `run_live` is the loop.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from camnet.errors import UserError
from clusterhead.core.fusion import LOCALIZERS
from camnet.scene import Scene, load_scene
from clusterhead.core.selection import METHODS
from camnet import protocol as P
from camnet.network import zenoh_config

from clusterhead.core.planning import (  # noqa: F401 - re-exported while users move to the new modules
    Candidates, Head, HeadConfig, PreparedFusion, TickPlan, fuse, make_estimate, plan_tick, prepare_fusion, symmetric_kl,
)
from clusterhead.link import LinkStats, NodeEvent, NodeLink, OccluderPriorFeed  # noqa: F401

Plan = TickPlan  # the old name, until replay moves to clusterhead.core.planning

log = logging.getLogger("clusterhead")

DEFAULT_QUERY_TIMEOUT = 0.030  # s: a tick never waits longer for its answers
DEFAULT_MAX_AGE = 0.5  # s: an answer older than this (stale frame) counts as not seen


# ============================================================================ the live loop


@dataclass(frozen=True)
class _AheadPlan:
    """The next tick's plan, made right after publishing, and what it was made with."""

    plan: Plan | None
    wall_s: float
    cpu_s: float
    alive: set
    occluders: tuple


RETRY_AFTER = 0.003  # s: a camera that answered with its previous frame is asked again this much later


class FrameLock:
    """Schedules ticks just after the asked nodes' frames are captured (and processed).

    From the answers it learns each camera's frame clock: frames at t + n·period. A capture
    timestamp can only be late (a node busy when its frame came), never early, so the schedule is
    the earliest that the camera's recent answers (up to `HISTORY`, within `HORIZON` s) agree
    with; one late frame then does not delay the following ticks. The tick waits for the latest
    of the asked cameras' next frames plus a margin for the node's scan-line, which adapts: an
    answer that turns out to be the previous frame (we asked too early) widens it, answers on
    time narrow it slowly.
    """

    HISTORY = 8
    HORIZON = 2.0

    def __init__(self, period: float, margin: float = 0.004, max_margin: float = 0.025):
        self.period = period
        self.margin = margin
        self.max_margin = max_margin
        self.recent: dict[str, deque] = {}  # per camera, its newest capture timestamps (last is newest)

    def stale(self, asked: Sequence[str], answers: Mapping[str, P.Measurement | None], asked_at: float) -> list[str]:
        """The asked cameras that answered with an older frame than the one due by `asked_at`
        (its new one was not ready yet; a camera whose clock is unknown is never stale)."""
        out = []
        for cid in asked:
            m = answers.get(cid)
            if m is None:
                continue
            expected = self.next_frame(cid, asked_at - self.period)  # the latest frame due by asked_at
            if expected is not None and m.timestamp < expected - self.period / 2:
                out.append(cid)
        return out

    def widen(self) -> None:
        self.margin = min(self.max_margin, self.margin * 1.5 + 0.001)

    def observe(self, asked: Sequence[str], answers: Mapping[str, P.Measurement | None], late: bool = False) -> None:
        """Learn the cameras' clocks from the answers; `late`: some answer was an older frame
        than the one due when asked (see `stale`), so the margin widens."""
        for cid in asked:
            m = answers.get(cid)
            stamps = self.recent.setdefault(cid, deque(maxlen=self.HISTORY))
            if m is not None and (not stamps or m.timestamp > stamps[-1] + 1e-6):
                stamps.append(m.timestamp)
        if late:
            self.widen()
        else:
            self.margin = max(0.002, self.margin * 0.97)

    def next_frame(self, cid: str, now: float) -> float | None:
        """When camera `cid`'s first frame after `now - margin` is captured; None if unknown."""
        stamps = self.recent.get(cid)
        if not stamps:
            return None
        best = None
        for t in stamps:
            if t < stamps[-1] - self.HORIZON:
                continue
            nxt = t + max(1, math.ceil((now - self.margin - t) / self.period)) * self.period
            best = nxt if best is None else min(best, nxt)
        return best

    def due(self, cams: Sequence[str], now: float) -> float | None:
        """When every camera in `cams` will have a frame newer than `now` ready; None if one's
        clock is unknown (never answered)."""
        due = []
        for cid in cams:
            nxt = self.next_frame(cid, now)
            if nxt is None:
                return None
            due.append(nxt)
        if not due:
            return None
        return min(max(due) + self.margin, now + 1.5 * self.period)

    def next_tick(self, asked: Sequence[str], answers: Mapping[str, P.Measurement | None],
                  late: bool = False) -> float | None:
        self.observe(asked, answers, late)
        return self.due(asked, time.time())


@dataclass
class TickRecord:
    tick: int
    capture_ts: float | None  # newest capture timestamp used
    published_ts: float
    compute_s: float  # selection + localization
    asked: tuple[str, ...]
    seen: tuple[str, ...]
    query_ts: float = 0.0  # time.time() when the queries went out
    answers_ts: float = 0.0  # ... when the last answer was in
    compute_cpu_s: float = 0.0  # the head thread's CPU time in compute_s (less: preempted by other processes)



def run_live(scene: Scene, config: HeadConfig, connect: Sequence[str], listen: Sequence[str], *,
             rate: float = 15.0, query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
             rerun: str | None = None, duration: float | None = None, max_ticks: int | None = None,
             multicast_scouting: bool = False, stop: threading.Event | None = None,
             on_tick: Callable[[TickRecord], None] | None = None, tick_mode: str = "frame") -> dict:
    """Run the head until `stop`, Ctrl-C, `duration` seconds or `max_ticks`; returns a summary.

    tick_mode "frame": each tick is scheduled just after the asked nodes' next frames are due
    (phase-locked to their capture clocks, learned from the answers), so an estimate follows its
    frames by milliseconds; "timer": a fixed-rate clock at `rate`.
    """
    import zenoh

    from clusterhead.viz import RoomViz

    room_name = scene.room.name
    stop = stop or threading.Event()
    head = Head(scene, config)
    viz = RoomViz(scene, rerun) if rerun else None
    if viz is not None and viz.url:
        log.info("Rerun: serving at %s (view with: rerun --connect %s)", viz.url, viz.url)
    records: list[TickRecord] = []

    def on_event(ev: NodeEvent):
        if viz is not None:
            viz.log_event(f"node {ev.camera_id} {ev.kind}", level="INFO" if ev.kind == "appeared" else "WARN")

    try:
        conf = zenoh_config(list(connect), list(listen), multicast_scouting)
    except P.ProtocolError as exc:
        raise UserError(str(exc), field="--connect/--listen") from None
    period = 1.0 / rate
    locker = FrameLock(period)
    t_start = time.monotonic()
    with zenoh.open(conf) as session:
        link = NodeLink(session, room_name, scene.camera_ids, on_event)
        feed = OccluderPriorFeed(session, room_name, link)
        tick = 0
        next_t = time.monotonic()
        query_at: float | None = None  # frame mode: when the next frames will be there (time.time())
        plan_costs: deque = deque(maxlen=60)  # s, recent selection times: select this far ahead
        failed_ticks = 0
        last_alive: set[str] = set()
        # Frame mode selects the next tick's cameras right after publishing (the tracker already
        # holds this tick's fix, and the head's caches are still warm), then sleeps until the
        # frames are due.
        ahead: _AheadPlan | None = None
        try:
            while not stop.is_set():
                if duration is not None and time.monotonic() - t_start >= duration:
                    break
                if max_ticks is not None and tick >= max_ticks:
                    break
                now = time.time()
                alive = link.alive()
                if alive != last_alive:
                    log.info("candidates: %s", ", ".join(sorted(alive)) or "none")
                    last_alive = alive
                    link.fetch_info(alive)
                if feed.priors is not None:
                    head.occluder_priors = feed.priors
                try:
                    if ahead is not None and ahead.alive == alive and ahead.occluders is head.occluder_priors:
                        plan, t_plan, c_plan = ahead.plan, ahead.wall_s, ahead.cpu_s
                    else:
                        t0, c0 = time.perf_counter(), time.thread_time()
                        plan = head.plan(query_at if query_at is not None else now, alive, link.image_sizes())
                        t_plan, c_plan = time.perf_counter() - t0, time.thread_time() - c0
                    ahead = None
                    plan_costs.append(t_plan)
                    if query_at is not None and plan is not None:
                        # The cameras just chosen may differ from the last tick's: wait for theirs.
                        query_at = locker.due(plan.camera_ids, time.time() - locker.period / 2) or query_at
                    if query_at is not None and query_at > time.time():
                        stop.wait(query_at - time.time())  # selected ahead of the frames: now ask
                    if plan is not None:
                        reqs = {cid: P.MeasurementRequest() for cid in plan.camera_ids}
                        t_query = time.time()
                        answers = link.query(reqs, query_timeout, max_age)
                        stale = locker.stale(plan.camera_ids, answers, t_query) if query_at is not None else []
                        if stale:  # their new frames were not ready yet: ask those cameras once more
                            stop.wait(RETRY_AFTER)
                            again = link.query({cid: P.MeasurementRequest() for cid in stale}, query_timeout, max_age)
                            for cid, m in again.items():
                                if m is not None and (answers.get(cid) is None or m.timestamp > answers[cid].timestamp):
                                    answers[cid] = m
                        t_answers = time.time()
                        t1, c1 = time.perf_counter(), time.thread_time()
                        fix = head.finish(plan, answers, link.image_sizes())
                        compute = t_plan + time.perf_counter() - t1
                        compute_cpu = c_plan + time.thread_time() - c1
                        stamps = [m.timestamp for m in answers.values() if m is not None]
                        capture = max(stamps) if stamps else None
                        est = make_estimate(room_name, tick, plan, fix, capture or now)
                        link.publish(est)
                        rec = TickRecord(tick, capture, time.time(), compute, plan.camera_ids, est.cameras_seen,
                                         t_query, t_answers, compute_cpu)
                        records.append(rec)
                        if on_tick:
                            on_tick(rec)
                        if viz is not None:
                            viz.set_time(tick, now)
                            viz.log_priors(plan.prior, head.occluder_priors)
                            viz.log_selection(plan.camera_ids, plan.visibility(), seen=est.cameras_seen)
                            viz.log_estimate(fix.mean, fix.cov, est.method)
                            viz.log_errors(plan.predicted_mse, None)
                            viz.log_series("error/estimate_rms", math.sqrt(max(float(np.trace(fix.cov)), 0.0)))
                        tick += 1
                        if tick == 1:
                            # Everything loaded so far (numpy, numba, zenoh, Rerun: ~150 000 objects)
                            # lives for the whole run: move it out of the cyclic collector's way, or
                            # its full collections pause a tick for tens of milliseconds.
                            gc.collect()
                            gc.freeze()
                except Exception:  # noqa: BLE001 - one bad tick must not stop the service
                    failed_ticks += 1
                    plan = None
                    if failed_ticks & (failed_ticks - 1) == 0:
                        log.exception("tick %d failed (%d so far); carrying on", tick, failed_ticks)
                if tick_mode == "frame" and plan is not None:
                    wake = locker.next_tick(plan.camera_ids, answers, late=bool(stale))
                else:
                    wake = None
                if wake is None:
                    query_at = None
                    next_t += period
                    delay = next_t - time.monotonic()
                    if delay < -period:  # fell behind (overload): skip ticks rather than burst
                        next_t = time.monotonic()
                        delay = 0.0
                else:
                    # Select now, for the frames due at `wake`, so the query goes out the moment
                    # they are there.
                    query_at = wake
                    try:
                        t0, c0 = time.perf_counter(), time.thread_time()
                        alive_now = link.alive()
                        nxt = head.plan(wake, alive_now, link.image_sizes())
                        ahead = _AheadPlan(nxt, time.perf_counter() - t0, time.thread_time() - c0, alive_now,
                                           head.occluder_priors)
                        if nxt is not None:  # wake for the cameras just chosen, not this tick's
                            wake = locker.due(nxt.camera_ids, time.time()) or wake
                            query_at = wake
                    except Exception:  # noqa: BLE001 - planned again at the tick, where errors are logged
                        ahead = None
                    lead = 0.0 if ahead is not None else (min(float(np.max(plan_costs)), 0.6 * period)
                                                          if plan_costs else 0.02)
                    delay = wake - lead - 0.003 - time.time()
                    next_t = time.monotonic() + max(delay, 0.0)
                if delay > 0:
                    stop.wait(delay)
        finally:
            link.close()
            if viz is not None:
                viz.close()
    summary = summarize(records, link.stats, link.events)
    summary["failed_ticks"] = failed_ticks
    summary["selections_reused"] = head.reused
    return summary


def summarize(records: Sequence[TickRecord], stats: LinkStats, events: Sequence[NodeEvent]) -> dict:
    lat = np.array([r.published_ts - r.capture_ts for r in records if r.capture_ts is not None])
    comp = np.array([r.compute_s for r in records])

    def pct(a, q):
        return float(np.percentile(a, q) * 1e3) if len(a) else None

    return {
        "ticks": len(records),
        "latency_ms": {"p50": pct(lat, 50), "p99": pct(lat, 99)},
        "compute_ms": {"p50": pct(comp, 50), "p99": pct(comp, 99)},
        "link": stats.as_dict(),
        "node_events": [{"time": e.time, "camera": e.camera_id, "event": e.kind} for e in events],
    }


# ============================================================================ command line


def add_head_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--k", type=int, default=None, help="cameras to ask per tick (default: the scene's [selection] k, else 3)")
    p.add_argument("--method", choices=METHODS, default=None, help="selection method (default: the scene's, else greedy)")
    p.add_argument("--localizer", choices=LOCALIZERS, default="bayes", help="localizer (default bayes)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to listen on")
    p.add_argument("--multicast-scouting", action="store_true", help="let zenoh discover peers by multicast (off by default)")


def head_config_from_args(scene: Scene, args, **extra) -> HeadConfig:
    sel = scene.selection
    k = args.k if args.k is not None else (sel.k or 3)
    if k > len(scene.cameras):
        raise UserError(f"k = {k} is larger than the number of cameras ({len(scene.cameras)})", field="--k")
    from clusterhead.core.planning import HeadConfigError

    try:
        return HeadConfig(k=k, method=args.method or sel.method, localizer=args.localizer,
                          occlusion_model=sel.occlusion_model, quadrature_points=sel.quadrature_points, **extra)
    except HeadConfigError as exc:
        raise UserError(str(exc), field=f"--{exc.setting}") from None


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run the cluster head live: discover nodes, select, query, localize, publish",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", required=True, help="scene file (TOML)")
    add_head_options(p)
    p.add_argument("--rate", type=float, default=15.0, help="ticks per second: the nodes' frame rate (default 15)")
    p.add_argument("--tick", choices=("frame", "timer"), default="frame",
                   help="frame: tick just after the asked nodes' frames are captured (default); timer: fixed rate")
    p.add_argument("--timeout-ms", type=float, default=DEFAULT_QUERY_TIMEOUT * 1e3, help="query timeout per tick (default 30 ms)")
    p.add_argument("--rerun", default=None, metavar="SINK", help="save:FILE.rrd | serve[:PORT] | connect[:URL]")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--no-track", action="store_true", help="use the scene's target prior every tick (no tracker)")
    p.add_argument("--reuse-kl", type=float, default=0.05, metavar="NATS",
                   help="keep the last selection while the target prior stays within this KL divergence of "
                        "the one it was made for, up to 1 s (default 0.05; 0 selects every tick)")
    p.add_argument("--summary-json", default=None, help="write a run summary (latency, counters, node events) here")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    from camnet.files import atomic_write_text
    from clusterhead.viz import parse_sink

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    scene = load_scene(args.scene)
    if not args.connect and not args.listen and not args.multicast_scouting:
        raise UserError("no zenoh endpoint: give --listen (e.g. tcp/0.0.0.0:7447) for the nodes to connect to, "
                        "and/or --connect tcp/<node>:PORT", field="--listen")
    if args.reuse_kl < 0:
        raise UserError(f"must be >= 0, got {args.reuse_kl}", field="--reuse-kl")
    config = head_config_from_args(scene, args, track=not args.no_track, reuse_kl=args.reuse_kl)
    if args.rate <= 0:
        raise UserError(f"must be > 0, got {args.rate}", field="--rate")
    if not args.timeout_ms > 0:  # zenoh refuses a negative timeout: every tick would fail
        raise UserError(f"must be > 0, got {args.timeout_ms}", field="--timeout-ms")
    if args.rerun:
        parse_sink(args.rerun)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):  # finish the tick, close zenoh and Rerun, print the summary
        signal.signal(sig, lambda *_: stop.set())
    try:
        summary = run_live(scene, config, args.connect, args.listen, rate=args.rate, query_timeout=args.timeout_ms / 1e3,
                           rerun=args.rerun, duration=args.duration, multicast_scouting=args.multicast_scouting,
                           stop=stop, tick_mode=args.tick)
    except KeyboardInterrupt:
        return 130
    if args.summary_json:
        atomic_write_text(args.summary_json, json.dumps(summary, indent=2) + "\n")
    lat = summary["latency_ms"]
    print(f"{summary['ticks']} ticks; capture->estimate latency p50 {_ms(lat['p50'])}, p99 {_ms(lat['p99'])}; "
          f"dropped {summary['link']['malformed']} malformed, {summary['link']['timeouts']} timeouts")
    return 0


def _ms(v) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.1f} ms"
