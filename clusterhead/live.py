"""The head's live loop: each tick selects, asks only the selected nodes, localizes, publishes.

`main(conf, scene, config, ...)` runs it on a zenoh configuration until `stop`, `duration` or
`max_ticks` (the `clusterhead run` command, `clusterhead.commands.run`, turns flags into these
plain values). One tick:

1. the target prior comes from the tracker, the moving-occluder priors from the scene or from
   `camnet/<room>/occluders` when another tracker publishes them there (`clusterhead.link`);
2. the candidates are the cameras alive (liveliness tokens) and in the scene;
3. the head selects k of them (`clusterhead.core.planning`);
4. only those nodes are queried, all at once, with a timeout: a node that does not answer in
   time, or answers with something malformed, counts as not seeing;
5. the fix is published as an Estimate and logged to Rerun.

In frame mode a tick is scheduled just after the asked nodes' next frames are due (`FrameLock`,
phase-locked to their capture clocks), and the next tick's cameras are selected right after
publishing. Times are seconds: `time.time()` for timestamps, `time.monotonic()` for the schedule.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from camnet import protocol as P
from camnet.scene import Scene
from clusterhead.core.fusion import Fix
from clusterhead.core.planning import Head, HeadConfig, TickPlan, make_estimate
from clusterhead.link import LinkStats, NodeEvent, NodeLink, OccluderPriorFeed

log = logging.getLogger("clusterhead")

DEFAULT_QUERY_TIMEOUT = 0.030  # s: a tick never waits longer for its answers
DEFAULT_MAX_AGE = 0.5  # s: an answer older than this (stale frame) counts as not seen
RETRY_AFTER = 0.003  # s: a camera that answered with its previous frame is asked again this much later
TICK_MODES = ("frame", "timer")


class FrameLock:
    """Schedules ticks just after the asked nodes' frames are captured (and processed).

    From the answers it learns each camera's frame clock: frames at t + n·period. A capture
    timestamp can only be late (a node busy when its frame came), never early, so the schedule is
    the earliest that the camera's recent answers (up to `HISTORY`, within `HORIZON` s) agree
    with; one late frame then does not delay the following ticks. The tick waits for the latest
    of the asked cameras' next frames plus a margin for the node's scan-line, which adapts: an
    answer that turns out to be the previous frame (we asked too early) widens it, answers on
    time narrow it slowly. All times in seconds (`time.time()`).
    """

    HISTORY = 8
    HORIZON = 2.0  # s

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
    """One published tick's timings (s; timestamps are time.time())."""

    tick: int
    capture_ts: float | None  # newest capture timestamp used
    published_ts: float
    compute_s: float  # selection + localization
    asked: tuple[str, ...]
    seen: tuple[str, ...]
    query_ts: float = 0.0  # time.time() when the queries went out
    answers_ts: float = 0.0  # ... when the last answer was in
    compute_cpu_s: float = 0.0  # the head thread's CPU time in compute_s (less: preempted by other processes)


@dataclass(frozen=True)
class Percentiles:
    """p50 and p99 of a series, ms (None when it is empty)."""

    p50: float | None
    p99: float | None

    @classmethod
    def of_seconds(cls, values: np.ndarray) -> Percentiles:
        if not len(values):
            return cls(None, None)
        return cls(float(np.percentile(values, 50) * 1e3), float(np.percentile(values, 99) * 1e3))

    def as_dict(self) -> dict:
        return {"p50": self.p50, "p99": self.p99}


@dataclass(frozen=True)
class LiveSummary:
    """What a live run did; `as_dict()` is the `--summary-json` report (its keys are a contract)."""

    ticks: int
    latency_ms: Percentiles  # capture -> published
    compute_ms: Percentiles  # selection + localization per tick
    link: LinkStats
    node_events: tuple[NodeEvent, ...]
    failed_ticks: int = 0
    selections_reused: int = 0

    def as_dict(self) -> dict:
        return {
            "ticks": self.ticks,
            "latency_ms": self.latency_ms.as_dict(),
            "compute_ms": self.compute_ms.as_dict(),
            "link": self.link.as_dict(),
            "node_events": [{"time": e.time, "camera": e.camera_id, "event": e.kind} for e in self.node_events],
            "failed_ticks": self.failed_ticks,
            "selections_reused": self.selections_reused,
        }


def summarize(records: Sequence[TickRecord], stats: LinkStats, events: Sequence[NodeEvent],
              failed_ticks: int = 0, selections_reused: int = 0) -> LiveSummary:
    lat = np.array([r.published_ts - r.capture_ts for r in records if r.capture_ts is not None])
    comp = np.array([r.compute_s for r in records])
    return LiveSummary(len(records), Percentiles.of_seconds(lat), Percentiles.of_seconds(comp), stats,
                       tuple(events), failed_ticks, selections_reused)


@dataclass(frozen=True)
class _AheadPlan:
    """The next tick's plan, made right after publishing, and what it was made with."""

    plan: TickPlan | None
    wall_s: float
    cpu_s: float
    alive: set
    occluders: tuple


@dataclass(frozen=True)
class _Asked:
    """A tick's answers and when they were asked for and in (time.time())."""

    answers: dict[str, P.Measurement | None]
    stale: list[str]  # cameras that answered with their previous frame (asked once more)
    query_ts: float
    answers_ts: float


class LiveLoop:
    """The live ticks on an open link: plan (or take the one made ahead), ask, fuse, publish, schedule."""

    def __init__(self, head: Head, link: NodeLink, feed: OccluderPriorFeed, *, rate: float = 15.0,
                 query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
                 viz=None, stop: threading.Event | None = None,
                 on_tick: Callable[[TickRecord], None] | None = None, tick_mode: str = "frame"):
        if tick_mode not in TICK_MODES:
            raise ValueError(f"unknown tick mode {tick_mode!r} (expected one of {', '.join(TICK_MODES)})")
        self.head, self.link, self.feed, self.viz = head, link, feed, viz
        self.room = head.scene.room.name
        self.query_timeout, self.max_age = query_timeout, max_age
        self.stop = stop or threading.Event()
        self.on_tick, self.tick_mode = on_tick, tick_mode
        self.period = 1.0 / rate  # s
        self.locker = FrameLock(self.period)
        self.records: list[TickRecord] = []
        self.tick = 0
        self.failed_ticks = 0
        self.next_t = time.monotonic()
        self.query_at: float | None = None  # frame mode: when the next frames will be there (time.time())
        self.plan_costs: deque = deque(maxlen=60)  # s, recent selection times: select this far ahead
        self.last_alive: set[str] = set()
        # Frame mode selects the next tick's cameras right after publishing (the tracker already
        # holds this tick's fix, and the head's caches are still warm), then sleeps until the
        # frames are due.
        self.ahead: _AheadPlan | None = None

    def run(self, duration: float | None = None, max_ticks: int | None = None, started: float | None = None) -> None:
        """Tick until `stop`, `duration` seconds after `started` (time.monotonic(); default now) or `max_ticks`."""
        t_start = time.monotonic() if started is None else started
        while not self.stop.is_set():
            if duration is not None and time.monotonic() - t_start >= duration:
                break
            if max_ticks is not None and self.tick >= max_ticks:
                break
            self.step()

    def step(self) -> None:
        """One tick and the wait until the next."""
        now = time.time()
        alive = self._refresh()
        plan, asked = None, None
        try:
            plan, asked = self._tick(now, alive)
        except Exception:  # noqa: BLE001 - one bad tick must not stop the service
            self.failed_ticks += 1
            plan = None
            if self.failed_ticks & (self.failed_ticks - 1) == 0:
                log.exception("tick %d failed (%d so far); carrying on", self.tick, self.failed_ticks)
        delay = self._schedule(plan, asked)
        if delay > 0:
            self.stop.wait(delay)

    def _refresh(self) -> set[str]:
        """The alive nodes (new ones are asked for their info), and the occluder priors' latest."""
        alive = self.link.alive()
        if alive != self.last_alive:
            log.info("candidates: %s", ", ".join(sorted(alive)) or "none")
            self.last_alive = alive
            self.link.fetch_info(alive)
        if self.feed.priors is not None:
            self.head.occluder_priors = self.feed.priors
        return alive

    def _plan(self, now: float, alive: set[str]) -> tuple[TickPlan | None, float, float]:
        """This tick's plan (the one made ahead when it still holds), its wall and CPU time, s."""
        ahead, self.ahead = self.ahead, None
        if ahead is not None and ahead.alive == alive and ahead.occluders is self.head.occluder_priors:
            return ahead.plan, ahead.wall_s, ahead.cpu_s
        t0, c0 = time.perf_counter(), time.thread_time()
        plan = self.head.plan(self.query_at if self.query_at is not None else now, alive, self.link.image_sizes())
        return plan, time.perf_counter() - t0, time.thread_time() - c0

    def _tick(self, now: float, alive: set[str]) -> tuple[TickPlan | None, _Asked | None]:
        plan, t_plan, c_plan = self._plan(now, alive)
        self.plan_costs.append(t_plan)
        if self.query_at is not None and plan is not None:
            # The cameras just chosen may differ from the last tick's: wait for theirs.
            self.query_at = self.locker.due(plan.camera_ids, time.time() - self.locker.period / 2) or self.query_at
        if self.query_at is not None and self.query_at > time.time():
            self.stop.wait(self.query_at - time.time())  # selected ahead of the frames: now ask
        if plan is None:
            return None, None
        asked = self._ask(plan)
        t1, c1 = time.perf_counter(), time.thread_time()
        fix = self.head.finish(plan, asked.answers, self.link.image_sizes())
        self._publish(now, plan, fix, asked, t_plan + time.perf_counter() - t1, c_plan + time.thread_time() - c1)
        return plan, asked

    def _ask(self, plan: TickPlan) -> _Asked:
        """Query the selected nodes; in frame mode, ask once more those that gave their previous frame."""
        t_query = time.time()
        answers = self.link.query({cid: P.MeasurementRequest() for cid in plan.camera_ids}, self.query_timeout,
                                  self.max_age)
        stale = self.locker.stale(plan.camera_ids, answers, t_query) if self.query_at is not None else []
        if stale:  # their new frames were not ready yet: ask those cameras once more
            self.stop.wait(RETRY_AFTER)
            again = self.link.query({cid: P.MeasurementRequest() for cid in stale}, self.query_timeout, self.max_age)
            for cid, m in again.items():
                if m is not None and (answers.get(cid) is None or m.timestamp > answers[cid].timestamp):
                    answers[cid] = m
        return _Asked(answers, stale, t_query, time.time())

    def _publish(self, now: float, plan: TickPlan, fix: Fix, asked: _Asked, compute: float, compute_cpu: float) -> None:
        """Publish the Estimate, record the tick, log it to Rerun."""
        stamps = [m.timestamp for m in asked.answers.values() if m is not None]
        capture = max(stamps) if stamps else None
        est = make_estimate(self.room, self.tick, plan, fix, capture or now)
        self.link.publish(est)
        rec = TickRecord(self.tick, capture, time.time(), compute, plan.camera_ids, est.cameras_seen,
                         asked.query_ts, asked.answers_ts, compute_cpu)
        self.records.append(rec)
        if self.on_tick:
            self.on_tick(rec)
        if self.viz is not None:
            self._log_viz(now, plan, fix, est)
        self.tick += 1
        if self.tick == 1:
            # Everything loaded so far (numpy, numba, zenoh, Rerun: ~150 000 objects) lives for
            # the whole run: move it out of the cyclic collector's way, or its full collections
            # pause a tick for tens of milliseconds.
            gc.collect()
            gc.freeze()

    def _log_viz(self, now: float, plan: TickPlan, fix: Fix, est: P.Estimate) -> None:
        viz = self.viz
        viz.set_time(self.tick, now)
        viz.log_priors(plan.prior, self.head.occluder_priors)
        viz.log_selection(plan.camera_ids, plan.visibility(), seen=est.cameras_seen)
        viz.log_estimate(fix.mean, fix.cov, est.method)
        viz.log_errors(plan.predicted_mse, None)
        viz.log_series("error/estimate_rms", math.sqrt(max(float(np.trace(fix.cov)), 0.0)))

    def _schedule(self, plan: TickPlan | None, asked: _Asked | None) -> float:
        """Seconds to wait before the next tick: a fixed clock, or until the next frames are due."""
        wake = None
        if self.tick_mode == "frame" and plan is not None:
            wake = self.locker.next_tick(plan.camera_ids, asked.answers, late=bool(asked.stale))
        if wake is None:
            self.query_at = None
            self.next_t += self.period
            delay = self.next_t - time.monotonic()
            if delay < -self.period:  # fell behind (overload): skip ticks rather than burst
                self.next_t = time.monotonic()
                delay = 0.0
            return delay
        # Select now, for the frames due at `wake`, so the query goes out the moment they are there.
        wake = self._plan_ahead(wake)
        if self.ahead is not None:
            lead = 0.0
        else:
            lead = min(float(np.max(self.plan_costs)), 0.6 * self.period) if self.plan_costs else 0.02
        delay = wake - lead - 0.003 - time.time()
        self.next_t = time.monotonic() + max(delay, 0.0)
        return delay

    def _plan_ahead(self, wake: float) -> float:
        """Plan the next tick now; returns when to wake (for the cameras just chosen, not this tick's)."""
        self.query_at = wake
        try:
            t0, c0 = time.perf_counter(), time.thread_time()
            alive_now = self.link.alive()
            nxt = self.head.plan(wake, alive_now, self.link.image_sizes())
            self.ahead = _AheadPlan(nxt, time.perf_counter() - t0, time.thread_time() - c0, alive_now,
                                    self.head.occluder_priors)
            if nxt is not None:
                wake = self.locker.due(nxt.camera_ids, time.time()) or wake
                self.query_at = wake
        except Exception:  # noqa: BLE001 - planned again at the tick, where errors are logged
            self.ahead = None
        return wake


def main(conf, scene: Scene, config: HeadConfig, *, rate: float = 15.0,
         query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
         rerun: str | None = None, duration: float | None = None, max_ticks: int | None = None,
         stop: threading.Event | None = None, on_tick: Callable[[TickRecord], None] | None = None,
         tick_mode: str = "frame") -> LiveSummary:
    """Run the head on zenoh configuration `conf` until `stop`, `duration` seconds or `max_ticks`.

    rate: ticks per second (the nodes' frame rate); query_timeout, max_age: s; rerun: a Rerun
    sink (`clusterhead.viz.parse_sink`) or None. tick_mode "frame": each tick is scheduled just
    after the asked nodes' next frames are due (phase-locked to their capture clocks, learned from
    the answers), so an estimate follows its frames by milliseconds; "timer": a fixed-rate clock.
    """
    import zenoh

    from clusterhead.viz import RoomViz

    head = Head(scene, config)
    viz = RoomViz(scene, rerun) if rerun else None
    if viz is not None and viz.url:
        log.info("Rerun: serving at %s (view with: rerun --connect %s)", viz.url, viz.url)

    def on_event(ev: NodeEvent) -> None:
        if viz is not None:
            viz.log_event(f"node {ev.camera_id} {ev.kind}", level="INFO" if ev.kind == "appeared" else "WARN")

    t_start = time.monotonic()
    with zenoh.open(conf) as session:
        link = NodeLink(session, scene.room.name, scene.camera_ids, on_event)
        feed = OccluderPriorFeed(session, scene.room.name, link)
        loop = LiveLoop(head, link, feed, rate=rate, query_timeout=query_timeout, max_age=max_age, viz=viz,
                        stop=stop, on_tick=on_tick, tick_mode=tick_mode)
        try:
            loop.run(duration, max_ticks, t_start)
        finally:
            link.close()
            if viz is not None:
                viz.close()
    return summarize(loop.records, link.stats, link.events, loop.failed_ticks, head.reused)
