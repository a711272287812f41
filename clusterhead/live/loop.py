"""The head's live loop: each tick selects, asks only the selected nodes, localizes, publishes.

`main(conf, scene, config, ...)` runs it on a zenoh configuration until `stop`, `duration` or
`max_ticks` (the `clusterhead run` command, `clusterhead.commands.run`, turns flags into these
plain values). One tick:

1. the target prior comes from the tracker, the moving-occluder priors from the scene or from
   `camnet/<room>/occluders` when another tracker publishes them there (`clusterhead.live.occluders`);
2. the candidates are the cameras alive (liveliness tokens), in the scene and answering usefully
   (`clusterhead.live.link`);
3. the head selects k of them (`clusterhead.core.planning`);
4. only those nodes are queried, all at once, with a timeout: a node that does not answer in
   time, or answers with something malformed, counts as not seeing;
5. the fix is published as an Estimate and logged to Rerun.

What to do at each step, and when the next tick comes, is the tick policy's
(`clusterhead.core.tick`, pure): `LiveLoop` is its driver. It reads the clocks, calls the policy,
carries out the answer through the link, the head's selection and fusion, and the sinks (the
estimate's publication, the log, Rerun, `on_tick`), and feeds back what came of it. Times are
seconds: `time.time()` for timestamps, `time.monotonic()` for the schedule.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Callable, Iterable, Sequence

import numpy as np

from camnet import protocol as P
from camnet.scene import Scene
from clusterhead.core.crowd_head import CrowdHead
from clusterhead.core.fusion import Fix
from clusterhead.core.planning import Head, HeadConfig, TickPlan, adopt_plan
from clusterhead.core.tick import (DEFAULT_MAX_AGE, DEFAULT_QUERY_TIMEOUT, AheadPlan, Ask, Asked, Choice, Clock,
                                   LinkHealth, LogLine, TickConfig, TickPolicy, health_line, newer_answers)
from clusterhead.live.link import NodeEvent, NodeLink, OccluderPriorFeed
from clusterhead.live.monitor import Monitor
from clusterhead.live.people import PeopleOutput
from clusterhead.live.selector import BackgroundSelector
from clusterhead.live.session import ZenohSessionError, open_session
from clusterhead.live.summary import MAX_RECORDS, LiveSummary, TickRecord, TickTimes, link_summary

__all__ = ["DEFAULT_MAX_AGE", "DEFAULT_QUERY_TIMEOUT", "LiveLoop", "LiveSummary", "ZenohSessionError", "TickRecord",
           "main"]

log = logging.getLogger("clusterhead")


def read_clock() -> Clock:
    return Clock(time.time(), time.monotonic())


class LiveLoop:
    """The live ticks on an open link, as the policy decides them: plan (or take the one made
    ahead), ask, fuse, publish, schedule."""

    def __init__(self, head: Head, link: NodeLink, feed: OccluderPriorFeed, *, rate: float = 15.0,
                 query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
                 viz=None, stop: threading.Event | None = None,
                 on_tick: Callable[[TickRecord], None] | None = None, tick_mode: str = "frame",
                 endpoints: Sequence[str] = (), selector: BackgroundSelector | None = None,
                 people: PeopleOutput | None = None):
        """`selector`: select in that thread, off the tick's path (`clusterhead.live.selector`);
        `people`: everyone's tracks in the estimates and as occluder priors (`clusterhead.live.people`)."""
        config = TickConfig(head.scene.room.name, rate, tick_mode, query_timeout, max_age, tuple(endpoints),
                            select_ahead=selector is None, k=head.config.k)
        self.policy = TickPolicy(config, read_clock())
        self.head, self.link, self.feed, self.viz, self.selector = head, link, feed, viz, selector
        self.people = people
        self.stop = stop or threading.Event()
        self.on_tick = on_tick
        self.records: deque[TickRecord] = deque(maxlen=MAX_RECORDS)  # the latest ticks (bounded memory)
        self.times = TickTimes()  # the summary's latencies and compute times, flat in memory
        self.deadline: float | None = None  # time.monotonic() when the run ends (waits never pass it)
        self._tracker_lock = selector.tracker_lock if selector is not None else contextlib.nullcontext()
        self._tick_cpu0 = 0.0  # the loop thread's CPU clock when the tick began
        self._ahead_cpu = 0.0  # CPU of this tick's plan when it was made ahead (in the step before)

    def run(self, duration: float | None = None, max_ticks: int | None = None, started: float | None = None) -> None:
        """Tick until `stop`, `duration` seconds after `started` (time.monotonic(); default now) or `max_ticks`."""
        t_start = time.monotonic() if started is None else started
        self.deadline = None if duration is None else t_start + duration
        while not self.stop.is_set() and self.policy.failure is None:
            if self.deadline is not None and time.monotonic() >= self.deadline:
                break
            if max_ticks is not None and self.policy.tick >= max_ticks:
                break
            self.step()

    def step(self) -> None:
        """One tick and the wait until the next."""
        now = read_clock()
        self._tick_cpu0 = time.thread_time()
        candidates = self._refresh(now)
        plan, asked, error = None, None, None
        try:
            plan, asked = self._tick(now, candidates)
        except Exception as exc:  # noqa: BLE001 - one bad tick must not stop the service
            plan, error = None, exc
        self._log(self.policy.finished(read_clock(), error), error)
        health = self.policy.health(read_clock(), candidates)
        self._log(health.logs)
        if health.ticks_per_s is not None:
            self._report(health.ticks_per_s, candidates)
        self._wait(self._schedule(plan, asked))

    def _log(self, lines: Iterable[LogLine], error: Exception | None = None) -> None:
        for line in lines:
            log.log(line.level, "%s", line.message, exc_info=error if line.with_traceback else None)

    def _wait(self, delay: float) -> None:
        """Sleep `delay` s, never past the run's end."""
        if self.deadline is not None:
            delay = min(delay, self.deadline - time.monotonic())
        if delay > 0:
            self.stop.wait(delay)

    def _report(self, ticks_per_s: float, candidates: set[str]) -> None:
        """The periodic health line; the clocks' offsets to Rerun."""
        link = self.link
        health = LinkHealth(link.unavailable(), link.clock_table(), frozenset(link.other_heads))
        self._log((health_line(ticks_per_s, candidates, health, self.policy.failed_ticks),))
        if self.viz is not None:
            for c, smp in health.clocks.items():
                self.viz.log_series(f"clock/offset_ms/{c}", smp.offset * 1e3)
                self.viz.log_series(f"clock/round_trip_ms/{c}", smp.round_trip * 1e3)

    def _refresh(self, now: Clock) -> set[str]:
        """The candidates (new ones are asked for their info), and the occluder priors' latest."""
        candidates = self.link.candidates()
        begin = self.policy.begin(now, candidates)
        self._log(begin.logs)
        if begin.fetch_info:
            self.link.fetch_info(begin.fetch_info)
        if self.feed.priors is not None:
            self.head.occluder_priors = self.feed.priors
        return candidates

    def _plan(self, now: Clock, candidates: set[str]) -> tuple[TickPlan | None, float, float]:
        """This tick's plan (the one made ahead when it still holds), its wall and CPU time, s."""
        choice = self.policy.choose(now, candidates, self.head.occluder_priors)
        self._ahead_cpu = 0.0
        if self.selector is not None:
            return self._plan_beside(choice, candidates)
        if choice.ahead is not None:
            self._ahead_cpu = choice.ahead.cpu_s  # spent in the previous step, after its publication
            return choice.ahead.plan, choice.ahead.wall_s, choice.ahead.cpu_s
        t0, c0 = time.perf_counter(), time.thread_time()
        plan = self.head.plan(choice.at, candidates, self.link.image_sizes())
        return plan, time.perf_counter() - t0, time.thread_time() - c0

    def _plan_beside(self, choice: Choice, alive: set[str]) -> tuple[TickPlan | None, float, float]:
        """The newest selection of the selector's thread, for this tick's prior (the tick selects
        itself when there is none for its candidates); and the next one asked for."""
        candidates = frozenset(alive) & frozenset(self.head.scene.camera_ids)
        occluders = self.head.occluder_priors
        t0, c0 = time.perf_counter(), time.thread_time()
        made = self.selector.latest(choice.at, candidates, occluders)
        if made is None:
            plan = self.head.plan(choice.at, alive, self.link.image_sizes())
        else:
            plan = adopt_plan(made.plan, choice.at, self.selector.prior(choice.at), self.head.config.localizer,
                              self.link.image_sizes())
        self.selector.ask(choice.next_at, candidates, occluders)  # made while this tick is asked and fused
        return plan, time.perf_counter() - t0, time.thread_time() - c0

    def _tick(self, now: Clock, candidates: set[str]) -> tuple[TickPlan | None, Asked | None]:
        plan, t_plan, c_plan = self._plan(now, candidates)
        ask = self.policy.ask(plan, read_clock(), t_plan)
        if ask.send_at is not None:  # selected ahead of the frames: ask when they are there
            self.stop.wait(max(ask.send_at - time.time(), 0.0))
        if plan is None:
            return None, None
        asked = self._ask(plan, ask)
        t1, c1 = time.perf_counter(), time.thread_time()
        with self._tracker_lock:
            fix = self.head.finish(plan, asked.answers, self.link.image_sizes())
        for note in fix.notes:  # once per cause and WARN_EVERY s, not once a tick
            self.link.reporter.warn(("fix-note", plan.camera_ids), "%s", note)
        self._publish(now, plan, fix, asked, t_plan + time.perf_counter() - t1, c_plan + time.thread_time() - c1)
        return plan, asked

    def _ask(self, plan: TickPlan, ask: Ask) -> Asked:
        """Query the selected nodes; ask once more those the policy says gave their previous frame."""
        t_query = time.time()
        answers = self.link.query({cid: P.MeasurementRequest() for cid in ask.cameras}, ask.timeout, ask.max_age)
        retry = self.policy.retry(plan, answers, t_query)
        if retry is not None:  # their new frames were not ready yet
            self.stop.wait(retry.after)
            again = self.link.query({cid: P.MeasurementRequest() for cid in retry.cameras}, ask.timeout, ask.max_age)
            answers = newer_answers(answers, again)
        return Asked(answers, retry.cameras if retry is not None else (), t_query, time.time())

    def _publish(self, now: Clock, plan: TickPlan, fix: Fix, asked: Asked, compute: float, compute_cpu: float) -> None:
        """Publish the Estimate, record the tick, log it to Rerun."""
        pub = self.policy.publish(plan, fix, asked.answers, now)
        if self.people is not None:
            pub = replace(pub, estimate=self.people.estimate(pub.estimate))
            self.people.publish(time.time())
        self.link.publish(pub.estimate)
        tick_cpu = time.thread_time() - self._tick_cpu0 + self._ahead_cpu
        rec = TickRecord(pub.tick, pub.capture_ts, time.time(), compute, plan.camera_ids, pub.estimate.cameras_seen,
                         asked.query_ts, asked.answers_ts, compute_cpu, tick_cpu, pub.frames,
                         (float(fix.mean[0]), float(fix.mean[1])))
        self.records.append(rec)
        self.times.add(rec)
        if self.on_tick:
            self.on_tick(rec)
        if self.viz is not None:
            self._log_viz(pub.tick, now, plan, fix, pub.estimate)
        if pub.tick == 0:
            # Everything loaded so far (numpy, numba, zenoh, Rerun: ~150 000 objects) lives for
            # the whole run: move it out of the cyclic collector's way, or its full collections
            # pause a tick for tens of milliseconds.
            gc.collect()
            gc.freeze()

    def _log_viz(self, tick: int, now: Clock, plan: TickPlan, fix: Fix, est: P.Estimate) -> None:
        viz = self.viz
        viz.set_time(tick, now.wall)
        viz.log_priors(plan.prior, self.head.occluder_priors)
        viz.log_selection(plan.camera_ids, plan.visibility(), seen=est.cameras_seen)
        viz.log_estimate(fix.mean, fix.cov, est.method)
        viz.log_errors(plan.predicted_mse, None)
        viz.log_series("error/estimate_rms", math.sqrt(max(float(np.trace(fix.cov)), 0.0)))

    def _schedule(self, plan: TickPlan | None, asked: Asked | None) -> float:
        """Seconds to wait before the next tick; in frame mode the next tick is selected now, for
        the frames due when it wakes (with a selector thread, it is selecting already)."""
        wake = self.policy.schedule(plan, asked, read_clock())
        if wake.ahead_for is None:
            return wake.delay
        return self.policy.planned_ahead(self._plan_ahead(wake.ahead_for), wake, read_clock())

    def _plan_ahead(self, at: float) -> AheadPlan | None:
        """The next tick's plan, for the frames due at `at` (None when it fails: planned again at
        the tick, where errors are logged)."""
        try:
            t0, c0 = time.perf_counter(), time.thread_time()
            alive_now = self.link.candidates()
            nxt = self.head.plan(at, alive_now, self.link.image_sizes())
            return AheadPlan(nxt, alive_now, self.head.occluder_priors, time.perf_counter() - t0,
                             time.thread_time() - c0)
        except Exception:  # noqa: BLE001 - planned again at the tick, where errors are logged
            return None


def main(conf, scene: Scene, config: HeadConfig, *, rate: float = 15.0,
         query_timeout: float = DEFAULT_QUERY_TIMEOUT, max_age: float = DEFAULT_MAX_AGE,
         rerun: str | None = None, duration: float | None = None, max_ticks: int | None = None,
         stop: threading.Event | None = None, on_tick: Callable[[TickRecord], None] | None = None,
         tick_mode: str = "frame", endpoints: Sequence[str] = (), monitor: bool = True,
         viz=None, selection_thread: bool = False, people: bool = False) -> LiveSummary:
    """Run the head on zenoh configuration `conf` until `stop`, `duration` seconds or `max_ticks`
    (or until its ticks keep failing: then the summary's `failure` says why).

    rate: ticks per second (the nodes' frame rate); query_timeout, max_age: s; rerun: a Rerun
    sink (`clusterhead.views.viz.parse_sink`) or None. tick_mode "frame": each tick is scheduled
    just after the asked nodes' next frames are due (phase-locked to their capture clocks, learned
    from the answers), so an estimate follows its frames by milliseconds; "timer": a fixed-rate
    clock. endpoints: what `conf` listens on (named when no node shows up); monitor: measure the
    nodes' clocks and probe unavailable cameras in the background (`clusterhead.live.monitor`);
    viz: a view made by the caller (`clusterhead.views.viz.RoomViz`'s methods; instead of
    `rerun`), closed here; selection_thread: select in a thread of its own, off the tick's path
    (`clusterhead.live.selector`); people: track everyone in the room and select for all of them
    (`clusterhead.core.crowd_head`). Raises ZenohSessionError when the session cannot be opened.
    """
    head = CrowdHead(scene, config) if people else Head(scene, config)
    if viz is None and rerun:
        from clusterhead.views.viz import RoomViz  # imports rerun (~0.5 s): only when a view is asked for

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
        crowd = PeopleOutput(session, scene.room.name, head, feed) if people else None
        loop = LiveLoop(head, link, feed, rate=rate, query_timeout=query_timeout, max_age=max_age, viz=viz,
                        stop=stop, on_tick=on_tick, tick_mode=tick_mode, endpoints=endpoints, selector=selector,
                        people=crowd)
        watch = Monitor(link, 1.0 / rate, max_age=max_age).start() if monitor else None
        try:
            loop.run(duration, max_ticks, t_start)
        finally:
            if selector is not None:
                selector.close()
            if watch is not None:
                watch.close()
            if crowd is not None:
                crowd.close()
            feed.close()
            link.close()
            if viz is not None:
                viz.close()
    return link_summary(loop, watch)
