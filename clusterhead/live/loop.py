"""The head's live loop: each tick selects, asks only the selected nodes, localizes, publishes.

`main(conf, scene, config, ...)` runs it on a zenoh configuration until `stop`, `duration` or
`max_ticks` (the `clusterhead run` command, `clusterhead.commands.run`, turns flags into these
plain values). One tick:

1. the target prior comes from the tracker, the moving-occluder priors from the scene or from
   `camnet/<room>/occluders` when another tracker publishes them there (`clusterhead.live.link`);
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

import contextlib
import gc
import logging
import math
import re
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from camnet import protocol as P
from camnet.scene import Scene
from clusterhead.core.framelock import FrameLock, used_frames
from clusterhead.core.fusion import Fix
from clusterhead.core.health import RateLimiter
from clusterhead.core.planning import Head, HeadConfig, TickPlan, adopt_plan, make_estimate
from clusterhead.live.link import LinkStats, NodeEvent, NodeLink, OccluderPriorFeed
from clusterhead.live.selector import BackgroundSelector

__all__ = ["FrameLock", "LiveLoop", "LiveSummary", "main"]

log = logging.getLogger("clusterhead")

DEFAULT_QUERY_TIMEOUT = 0.030  # s: a tick never waits longer for its answers
DEFAULT_MAX_AGE = 0.5  # s: an answer older than this (stale frame) counts as not seen
RETRY_AFTER = 0.003  # s: a camera that answered with its previous frame is asked again this much later
TICK_MODES = ("frame", "timer")
HEALTH_EVERY = 10.0  # s between two health lines (and two lines about one kind of failed tick)
NO_NODE_AFTER = 5.0  # s without any node before the head says so
MAX_RECORDS = 100_000  # ticks kept for the summary's percentiles (about 2 h at 15 Hz)
GIVE_UP_AFTER = 10.0  # s of ticks failing without one success: the run ends, non-zero
MIN_TICK_SPACING = 0.95  # frame periods between two ticks' queries at least (frame mode: at most ~the frame rate)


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
    tick_cpu_s: float = 0.0  # the loop thread's CPU time for the whole tick (bookkeeping, plan, queries, fix)
    frames: tuple[tuple[str, int], ...] = ()  # (camera, frame index) of each answer used
    mean: tuple[float, float] | None = None  # the published fix (scene units)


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
    clock_offsets_ms: Mapping[str, float] | None = None  # camera -> node clock minus head clock, ms
    clock_round_trips_ms: Mapping[str, float] | None = None  # camera -> round trip of the kept exchange, ms
    unavailable: Mapping[str, str] | None = None  # camera -> why it was not selectable at the end
    other_heads: tuple[str, ...] = ()  # other heads of this room seen during the run
    duplicates: Mapping[str, list] | None = None  # camera id -> hostnames of the nodes claiming it
    failure: str | None = None  # why the run gave up (its ticks kept failing), None when it did not
    clock_exchanges: int = 0  # clock exchanges answered (all nodes)
    clock_exchange_cpu_ms: float = 0.0  # the monitor thread's CPU time in them, ms
    selections_from_thread: int = 0  # ticks that took the selector thread's selection (--selection-thread)

    def as_dict(self) -> dict:
        return {
            "ticks": self.ticks,
            "latency_ms": self.latency_ms.as_dict(),
            "compute_ms": self.compute_ms.as_dict(),
            "link": self.link.as_dict(),
            "node_events": [{"time": e.time, "camera": e.camera_id, "event": e.kind} for e in self.node_events],
            "failed_ticks": self.failed_ticks,
            "selections_reused": self.selections_reused,
            "clock_offsets_ms": dict(self.clock_offsets_ms or {}),
            "clock_round_trips_ms": dict(self.clock_round_trips_ms or {}),
            "unavailable": dict(self.unavailable or {}),
            "other_heads": list(self.other_heads),
            "duplicate_camera_ids": dict(self.duplicates or {}),
            "failure": self.failure,
            "clock_exchanges": self.clock_exchanges,
            "clock_exchange_cpu_ms": round(self.clock_exchange_cpu_ms, 3),
            "selections_from_thread": self.selections_from_thread,
        }


def summarize(records: Sequence[TickRecord], stats: LinkStats, events: Sequence[NodeEvent],
              failed_ticks: int = 0, selections_reused: int = 0, ticks: int | None = None, **extra) -> LiveSummary:
    """The summary; `ticks` (default: the records') counts every published tick, the percentiles
    are over the records kept (the last MAX_RECORDS)."""
    lat = np.array([r.published_ts - r.capture_ts for r in records if r.capture_ts is not None])
    comp = np.array([r.compute_s for r in records])
    return LiveSummary(len(records) if ticks is None else ticks, Percentiles.of_seconds(lat),
                       Percentiles.of_seconds(comp), stats, tuple(events), failed_ticks, selections_reused, **extra)


def link_summary(loop: LiveLoop, monitor=None) -> LiveSummary:
    """The summary of a live loop, its link (clock offsets, unavailable cameras, other heads) and
    its monitor (`clusterhead.live.monitor.Monitor`: the clock exchanges' count and cost)."""
    link = loop.link
    clocks = link.clock_table()
    return summarize(list(loop.records), link.stats, list(link.events), loop.failed_ticks, loop.head.reused,
                     ticks=loop.tick,
                     clock_offsets_ms={c: round(s.offset * 1e3, 3) for c, s in sorted(clocks.items())},
                     clock_round_trips_ms={c: round(s.round_trip * 1e3, 3) for c, s in sorted(clocks.items())},
                     unavailable=link.unavailable(), other_heads=tuple(sorted(link.other_heads)),
                     duplicates=link.duplicates(), failure=loop.failure,
                     clock_exchanges=monitor.exchanges if monitor else 0,
                     clock_exchange_cpu_ms=monitor.exchange_cpu_s * 1e3 if monitor else 0.0,
                     selections_from_thread=loop.selector.used if loop.selector is not None else 0)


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
                 on_tick: Callable[[TickRecord], None] | None = None, tick_mode: str = "frame",
                 endpoints: Sequence[str] = (), selector: BackgroundSelector | None = None):
        """`selector`: select in that thread, off the tick's path (`clusterhead.live.selector`)."""
        if tick_mode not in TICK_MODES:
            raise ValueError(f"unknown tick mode {tick_mode!r} (expected one of {', '.join(TICK_MODES)})")
        self.head, self.link, self.feed, self.viz = head, link, feed, viz
        self.selector = selector
        self._tracker_lock = selector.tracker_lock if selector is not None else contextlib.nullcontext()
        self.room = head.scene.room.name
        self.query_timeout, self.max_age = query_timeout, max_age
        self.stop = stop or threading.Event()
        self.on_tick, self.tick_mode = on_tick, tick_mode
        self.period = 1.0 / rate  # s
        self.locker = FrameLock(self.period)
        self.records: deque[TickRecord] = deque(maxlen=MAX_RECORDS)  # the latest ticks (bounded memory)
        self.tick = 0
        self.failed_ticks = 0
        self.failing_since: float | None = None  # time.monotonic() of the first of the failing ticks in a row
        self.failure: str | None = None  # set when the ticks kept failing: the run ends with it
        self.endpoints = tuple(endpoints)  # what this head listens on (named when no node shows up)
        self._limit = RateLimiter(HEALTH_EVERY)
        self._health_at = time.monotonic()
        self._health_ticks = 0
        self._nobody_since: float | None = time.monotonic()
        self.deadline: float | None = None  # time.monotonic() when the run ends (waits never pass it)
        self.next_t = time.monotonic()
        self.query_at: float | None = None  # frame mode: when the next frames will be there (time.time())
        self.plan_costs: deque = deque(maxlen=60)  # s, recent selection times: select this far ahead
        self.last_alive: set[str] = set()
        # Frame mode selects the next tick's cameras right after publishing (the tracker already
        # holds this tick's fix, and the head's caches are still warm), then sleeps until the
        # frames are due.
        self.ahead: _AheadPlan | None = None
        self._tick_cpu0 = 0.0  # the loop thread's CPU clock when the tick began
        self._ahead_cpu = 0.0  # CPU of this tick's plan when it was made ahead (in the step before)
        self._used: dict[str, float] = {}  # camera -> capture time of the last frame it gave (never used twice)
        self._asked_at: float | None = None  # time.time() the last tick's queries went out

    def run(self, duration: float | None = None, max_ticks: int | None = None, started: float | None = None) -> None:
        """Tick until `stop`, `duration` seconds after `started` (time.monotonic(); default now) or `max_ticks`."""
        t_start = time.monotonic() if started is None else started
        self.deadline = None if duration is None else t_start + duration
        while not self.stop.is_set() and self.failure is None:
            if self.deadline is not None and time.monotonic() >= self.deadline:
                break
            if max_ticks is not None and self.tick >= max_ticks:
                break
            self.step()

    def step(self) -> None:
        """One tick and the wait until the next."""
        now = time.time()
        self._tick_cpu0 = time.thread_time()
        alive = self._refresh()
        plan, asked = None, None
        try:
            plan, asked = self._tick(now, alive)
            self.failing_since = None
        except Exception as exc:  # noqa: BLE001 - one bad tick must not stop the service
            plan = None
            self._failed(exc)
        self._health(alive)
        self._wait(self._schedule(plan, asked))

    def _wait(self, delay: float) -> None:
        """Sleep `delay` s, never past the run's end."""
        if self.deadline is not None:
            delay = min(delay, self.deadline - time.monotonic())
        if delay > 0:
            self.stop.wait(delay)

    def _failed(self, exc: Exception) -> None:
        """Count a failed tick; log it (rate-limited, with the reason); give up when they keep failing."""
        self.failed_ticks += 1
        t = time.monotonic()
        if self.failing_since is None:
            self.failing_since = t
        held = self._limit.allow(("tick failed", type(exc).__name__, str(exc)[:200]), t)
        if held is not None:
            log.error("tick %d failed: %s: %s (%d failed so far%s); carrying on", self.tick, type(exc).__name__, exc,
                      self.failed_ticks, f", {held} like it in the last {HEALTH_EVERY:.0f} s" if held else "",
                      exc_info=self.failed_ticks == 1)
        if t - self.failing_since >= GIVE_UP_AFTER:
            self.failure = (f"every tick failed for {t - self.failing_since:.0f} s ({self.failed_ticks} failed "
                            f"ticks), the last with {type(exc).__name__}: {exc}")
            log.error("giving up: %s", self.failure)

    def _health(self, alive: set[str]) -> None:
        """The periodic health line; a head that sees no node says so, with where it listens."""
        t = time.monotonic()
        if alive:
            self._nobody_since = None
        elif self._nobody_since is None:
            self._nobody_since = t
        elif t - self._nobody_since >= NO_NODE_AFTER and self._limit.allow("no node", t) is not None:
            where = ", ".join(self.endpoints) or "no endpoint (connect only)"
            log.warning("no node has been seen for %.0f s in room %r; this head listens on %s: start the nodes "
                        "with room = %r and connect = that endpoint (with this machine's address)",
                        t - self._nobody_since, self.room, where, self.room)
        if t - self._health_at < HEALTH_EVERY:
            return
        span, ticks = t - self._health_at, self.tick - self._health_ticks
        self._health_at, self._health_ticks = t, self.tick
        down = self.link.unavailable()
        clocks = self.link.clock_table()
        log.info("health: %.1f ticks/s; candidates %s; unavailable %s; failed ticks %d; clock offsets %s",
                 ticks / span, ", ".join(sorted(alive - set(down))) or "none",
                 ", ".join(f"{c} ({r})" for c, r in sorted(down.items())) or "none", self.failed_ticks,
                 ", ".join(f"{c} {s.offset * 1e3:+.1f} ms (rtt {s.round_trip * 1e3:.1f})"
                           for c, s in sorted(clocks.items())) or "not measured")
        if self.viz is not None:
            for c, smp in clocks.items():
                self.viz.log_series(f"clock/offset_ms/{c}", smp.offset * 1e3)
                self.viz.log_series(f"clock/round_trip_ms/{c}", smp.round_trip * 1e3)

    def _refresh(self) -> set[str]:
        """The alive nodes (new ones are asked for their info), and the occluder priors' latest."""
        alive = self.link.candidates()
        if alive != self.last_alive:
            log.info("candidates: %s", ", ".join(sorted(alive)) or "none")
            self.last_alive = alive
            self.link.fetch_info(alive)
        if self.feed.priors is not None:
            self.head.occluder_priors = self.feed.priors
        return alive

    def _plan(self, now: float, alive: set[str]) -> tuple[TickPlan | None, float, float]:
        """This tick's plan (the one made ahead when it still holds), its wall and CPU time, s."""
        if self.selector is not None:
            return self._plan_beside(now, alive)
        ahead, self.ahead = self.ahead, None
        self._ahead_cpu = 0.0
        if ahead is not None and ahead.alive == alive and ahead.occluders is self.head.occluder_priors:
            self._ahead_cpu = ahead.cpu_s  # spent in the previous step, after its publication
            return ahead.plan, ahead.wall_s, ahead.cpu_s
        t0, c0 = time.perf_counter(), time.thread_time()
        plan = self.head.plan(self.query_at if self.query_at is not None else now, alive, self.link.image_sizes())
        return plan, time.perf_counter() - t0, time.thread_time() - c0

    def _plan_beside(self, now: float, alive: set[str]) -> tuple[TickPlan | None, float, float]:
        """The newest selection of the selector's thread, for this tick's prior (the tick selects
        itself when there is none for its candidates); and the next one asked for."""
        self._ahead_cpu = 0.0
        t = self.query_at if self.query_at is not None else now
        candidates = frozenset(alive) & frozenset(self.head.scene.camera_ids)
        occluders = self.head.occluder_priors
        t0, c0 = time.perf_counter(), time.thread_time()
        made = self.selector.latest(t, candidates, occluders)
        if made is None:
            plan = self.head.plan(t, alive, self.link.image_sizes())
        else:
            plan = adopt_plan(made.plan, t, self.selector.prior(t), self.head.config.localizer,
                              self.link.image_sizes())
        self.selector.ask(t + self.period, candidates, occluders)  # made while this tick is asked and fused
        return plan, time.perf_counter() - t0, time.thread_time() - c0

    def _tick(self, now: float, alive: set[str]) -> tuple[TickPlan | None, _Asked | None]:
        plan, t_plan, c_plan = self._plan(now, alive)
        self.plan_costs.append(t_plan)
        if self.query_at is not None and plan is not None:
            # The cameras just chosen may differ from the last tick's: wait for theirs.
            self.query_at = self.locker.due(plan.camera_ids, time.time(), self._used, self._asked_at) or self.query_at
        if self.query_at is not None and self.query_at > time.time():
            self.stop.wait(self.query_at - time.time())  # selected ahead of the frames: now ask
        if plan is None:
            return None, None
        asked = self._ask(plan)
        t1, c1 = time.perf_counter(), time.thread_time()
        with self._tracker_lock:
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
        tick_cpu = time.thread_time() - self._tick_cpu0 + self._ahead_cpu
        frames = tuple((cid, m.frame_index) for cid, m in asked.answers.items() if m is not None)
        rec = TickRecord(self.tick, capture, time.time(), compute, plan.camera_ids, est.cameras_seen,
                         asked.query_ts, asked.answers_ts, compute_cpu, tick_cpu, frames,
                         (float(fix.mean[0]), float(fix.mean[1])))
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
            wake = self.locker.next_tick(plan.camera_ids, asked.answers, late=bool(asked.stale), since=asked.query_ts)
            self._asked_at = asked.query_ts
            self._used.update(used_frames(asked.answers))
            wake = None if wake is None else max(wake, asked.query_ts + MIN_TICK_SPACING * self.period)
        if wake is None:
            self.query_at = None
            self.next_t += self.period
            delay = self.next_t - time.monotonic()
            if delay < -self.period:  # fell behind (overload): skip ticks rather than burst
                self.next_t = time.monotonic()
                delay = 0.0
            return delay
        # Select now, for the frames due at `wake`, so the query goes out the moment they are there
        # (with a selector thread, it is selecting already).
        not_before = asked.query_ts + MIN_TICK_SPACING * self.period
        wake = self._plan_ahead(wake, not_before) if self.selector is None else max(wake, not_before)
        self.query_at = wake
        if self.ahead is not None:
            lead = 0.0
        else:
            lead = min(float(np.max(self.plan_costs)), 0.6 * self.period) if self.plan_costs else 0.02
        delay = wake - lead - 0.003 - time.time()
        self.next_t = time.monotonic() + max(delay, 0.0)
        return delay

    def _plan_ahead(self, wake: float, not_before: float) -> float:
        """Plan the next tick now; returns when to wake (for the cameras just chosen, not this tick's;
        never before `not_before`)."""
        self.query_at = wake
        try:
            t0, c0 = time.perf_counter(), time.thread_time()
            alive_now = self.link.candidates()
            nxt = self.head.plan(wake, alive_now, self.link.image_sizes())
            self.ahead = _AheadPlan(nxt, time.perf_counter() - t0, time.thread_time() - c0, alive_now,
                                    self.head.occluder_priors)
            if nxt is not None:
                wake = max(self.locker.due(nxt.camera_ids, time.time(), self._used, self._asked_at) or wake,
                           not_before)
                self.query_at = wake
        except Exception:  # noqa: BLE001 - planned again at the tick, where errors are logged
            self.ahead = None
        return wake


class SessionError(RuntimeError):
    """The zenoh session could not be opened (a port in use, an address this machine does not
    have, unusable TLS files): `reason` is one line for the user."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def session_error(exc: Exception) -> SessionError:
    """zenoh's error (with its Rust source locations) as one line: which endpoint, and why."""
    text = str(exc)
    m = re.search(r"bound to (\S+?):? \[[^\]]*?: ([^\]]*?) \(os error \d+\)", text)
    if m:
        return SessionError(f"cannot listen on {m[1]}: {m[2]}")
    return SessionError("cannot open the zenoh session: " + re.sub(r" at /\S+", "", text).strip()[:300])


def open_session(conf):
    """`zenoh.open(conf)`, its failure a SessionError."""
    import zenoh

    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise session_error(exc) from None


def main(conf, scene: Scene, config: HeadConfig, *, rate: float = 15.0,
         query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
         rerun: str | None = None, duration: float | None = None, max_ticks: int | None = None,
         stop: threading.Event | None = None, on_tick: Callable[[TickRecord], None] | None = None,
         tick_mode: str = "frame", endpoints: Sequence[str] = (), monitor: bool = True,
         viz=None, selection_thread: bool = False) -> LiveSummary:
    """Run the head on zenoh configuration `conf` until `stop`, `duration` seconds or `max_ticks`
    (or until its ticks keep failing: then the summary's `failure` says why).

    rate: ticks per second (the nodes' frame rate); query_timeout, max_age: s; rerun: a Rerun
    sink (`clusterhead.views.viz.parse_sink`) or None. tick_mode "frame": each tick is scheduled just
    after the asked nodes' next frames are due (phase-locked to their capture clocks, learned from
    the answers), so an estimate follows its frames by milliseconds; "timer": a fixed-rate clock.
    endpoints: what `conf` listens on (named when no node shows up); monitor: measure the nodes'
    clocks and probe unavailable cameras in the background (`clusterhead.live.monitor`); viz: a
    view made by the caller (`clusterhead.views.viz.RoomViz`'s methods; instead of `rerun`), closed here;
    selection_thread: select in a thread of its own, off the tick's path (`clusterhead.live.selector`).
    Raises SessionError when the session cannot be opened.
    """
    from clusterhead.live.monitor import Monitor
    from clusterhead.views.viz import RoomViz

    head = Head(scene, config)
    if viz is None and rerun:
        viz = RoomViz(scene, rerun)
    if viz is not None and getattr(viz, "url", None):
        log.info("Rerun: serving at %s (view with: rerun --connect %s)", viz.url, viz.url)

    def on_event(ev: NodeEvent) -> None:
        if viz is not None:
            viz.log_event(f"node {ev.camera_id} {ev.kind}", level="INFO" if ev.kind in ("appeared", "available")
                          else "WARN")

    t_start = time.monotonic()
    with open_session(conf) as session:
        link = NodeLink(session, scene.room.name, scene.camera_ids, on_event, homes=scene.shared_cameras)
        feed = OccluderPriorFeed(session, scene.room.name, link.reporter)
        selector = BackgroundSelector(head, 1.0 / rate) if selection_thread else None
        loop = LiveLoop(head, link, feed, rate=rate, query_timeout=query_timeout, max_age=max_age, viz=viz,
                        stop=stop, on_tick=on_tick, tick_mode=tick_mode, endpoints=endpoints, selector=selector)
        watch = Monitor(link, 1.0 / rate, max_age=max_age).start() if monitor else None
        try:
            loop.run(duration, max_ticks, t_start)
        finally:
            if selector is not None:
                selector.close()
            if watch is not None:
                watch.close()
            feed.close()
            link.close()
            if viz is not None:
                viz.close()
    return link_summary(loop, watch)
