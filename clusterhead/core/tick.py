"""The live head's tick policy: what each tick does, decided from data alone.

Pure: no zenoh, no threads, no clock, no I/O. The driver (`clusterhead.live.loop.LiveLoop`) reads
its clocks, asks the policy, carries out the answer through the link and feeds back what came of
it. One tick, in the driver's order:

    begin(now, candidates)              -> Begin: whose info to ask for, what to log
    choose(now, candidates, occluders)  -> Choice: the plan made ahead if it still holds, else the
                                           time to select for (the driver selects: `Head.plan`)
    ask(plan, now, plan_cost_s)         -> Ask: which cameras, not before when, with which deadline
    retry(plan, answers, query_ts)      -> Retry | None: who gave its previous frame, asked again
    publish(plan, fix, answers, now)    -> Publish: the Estimate, its capture time, the frames used
    finished(now, error)                -> lines to log; `failure` once the ticks keep failing
    health(now, candidates)             -> Health: lines to log, whether the health line is due
                                           (`health_line` writes it from the link's `LinkHealth`)
    schedule(plan, asked, now)          -> Wake: how long to sleep, or the time to select ahead for
    planned_ahead(ahead, wake, now)     -> the sleep, once the driver selected ahead

In frame mode a tick is scheduled just after the asked cameras' next frames are due (the
`FrameLock`, learnt from the answers), and the next tick's cameras are selected right after
publishing; in timer mode the ticks follow a fixed clock. `Clock.wall` is `time.time()`
(timestamps, frame times, on the head's clock: the link has corrected the nodes' offsets),
`Clock.mono` is `time.monotonic()` (the schedule's sleeps, the health intervals); seconds.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from camnet import protocol as P
from clusterhead.core.clock import ClockSample
from clusterhead.core.framelock import FrameLock, used_frames
from clusterhead.core.fusion import Fix
from clusterhead.core.health import RateLimiter
from clusterhead.core.planning import TickPlan, make_estimate

DEFAULT_QUERY_TIMEOUT = 0.030  # s: a tick never waits longer for its answers
DEFAULT_MAX_AGE = 0.5  # s: an answer older than this (stale frame) counts as not seen
RETRY_AFTER = 0.003  # s: a camera that answered with its previous frame is asked again this much later
TICK_MODES = ("frame", "timer")
HEALTH_EVERY = 10.0  # s between two health lines (and two lines about one kind of failed tick)
NO_NODE_AFTER = 5.0  # s without any node before the head says so
GIVE_UP_AFTER = 10.0  # s of ticks failing without one success: the run ends, non-zero
MIN_TICK_SPACING = 0.95  # frame periods between two ticks' queries at least (frame mode: at most ~the frame rate)
WAKE_EARLY = 0.003  # s: a tick wakes this much before its frames are due, plus its selection's cost
PLAN_COSTS_KEPT = 60  # recent selection times: a tick that selects wakes early by the longest of them
UNKNOWN_PLAN_COST = 0.02  # s: the lead before any selection was timed


@dataclass(frozen=True)
class Clock:
    """One reading of the driver's clocks, s."""

    wall: float  # time.time()
    mono: float  # time.monotonic()


@dataclass(frozen=True)
class LogLine:
    """A line for the head's log: `level` a `logging` level, `message` formatted."""

    level: int
    message: str
    with_traceback: bool = False  # the first failed tick's line carries the exception's traceback


@dataclass(frozen=True)
class TickConfig:
    """What the policy decides with."""

    room: str
    rate: float = 15.0  # ticks per second (the nodes' frame rate)
    tick_mode: str = "frame"
    query_timeout: float = DEFAULT_QUERY_TIMEOUT  # s
    max_age: float = DEFAULT_MAX_AGE  # s
    endpoints: tuple[str, ...] = ()  # what the head listens on (named when no node shows up)
    select_ahead: bool = True  # select the next tick right after publishing (False: a selector thread does)
    k: int | None = None  # cameras asked per tick (named when fewer candidates than k are left: all are asked)

    def __post_init__(self) -> None:
        if self.tick_mode not in TICK_MODES:
            raise ValueError(f"unknown tick mode {self.tick_mode!r} (expected one of {', '.join(TICK_MODES)})")

    @property
    def period(self) -> float:
        return 1.0 / self.rate


@dataclass(frozen=True)
class AheadPlan:
    """The next tick's plan, made right after publishing, what it was made with, and its cost (s)."""

    plan: TickPlan | None
    alive: frozenset | set
    occluders: tuple
    wall_s: float = 0.0
    cpu_s: float = 0.0


@dataclass(frozen=True)
class Begin:
    fetch_info: frozenset = frozenset()  # the candidates changed: ask these for their info
    logs: tuple[LogLine, ...] = ()


@dataclass(frozen=True)
class Choice:
    """Select for `at` (s, wall), unless `ahead` holds the plan made for this tick; a selector
    thread is asked for `next_at` meanwhile."""

    at: float
    next_at: float
    ahead: AheadPlan | None = None


@dataclass(frozen=True)
class Ask:
    """Ask `cameras`, not before `send_at` (s, wall; None: now), with these limits (s)."""

    cameras: tuple[str, ...]
    send_at: float | None
    timeout: float
    max_age: float


@dataclass(frozen=True)
class Retry:
    """Ask `cameras` once more, `after` s from now: their new frames were not ready."""

    cameras: tuple[str, ...]
    after: float = RETRY_AFTER


@dataclass(frozen=True)
class Asked:
    """A tick's answers, who was asked again, and when they were asked for and in (s, wall)."""

    answers: Mapping[str, P.Measurement | None]
    stale: Sequence[str] = ()
    query_ts: float = 0.0
    answers_ts: float = 0.0


@dataclass(frozen=True)
class Publish:
    """What a tick publishes: the Estimate of tick `tick`, the newest capture time used, the frames."""

    tick: int
    estimate: P.Estimate
    capture_ts: float | None
    frames: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class Health:
    logs: tuple[LogLine, ...] = ()
    ticks_per_s: float | None = None  # the health line is due: over the last interval


@dataclass(frozen=True)
class LinkHealth:
    """What the health line reports about the link."""

    unavailable: Mapping[str, str] = field(default_factory=dict)  # camera -> why
    clocks: Mapping[str, ClockSample] = field(default_factory=dict)
    other_heads: frozenset = frozenset()


@dataclass(frozen=True)
class Wake:
    """Sleep `delay` s; or, with `ahead_for` (s, wall), select the next tick for the frames due then
    and call `TickPolicy.planned_ahead` (never waking before `not_before`)."""

    delay: float = 0.0
    ahead_for: float | None = None
    not_before: float = 0.0


def newer_answers(answers: Mapping[str, P.Measurement | None],
                  again: Mapping[str, P.Measurement | None]) -> dict[str, P.Measurement | None]:
    """The answers, each replaced by the one asked again when that one is newer."""
    out = dict(answers)
    for cid, m in again.items():
        if m is not None and (out.get(cid) is None or m.timestamp > out[cid].timestamp):
            out[cid] = m
    return out


def health_line(ticks_per_s: float, candidates: set[str], link: LinkHealth, failed_ticks: int) -> LogLine:
    """The periodic health line: rate, candidates, unavailable cameras, failures, clock offsets."""
    down = link.unavailable
    text = (f"health: {ticks_per_s:.1f} ticks/s; candidates {', '.join(sorted(set(candidates) - set(down))) or 'none'}"
            f"; unavailable {', '.join(f'{c} ({r})' for c, r in sorted(down.items())) or 'none'}"
            f"; failed ticks {failed_ticks}; clock offsets "
            + (", ".join(f"{c} {s.offset * 1e3:+.1f} ms (rtt {s.round_trip * 1e3:.1f})"
                         for c, s in sorted(link.clocks.items())) or "not measured"))
    if link.other_heads:
        heads = sorted(link.other_heads)
        more = f" and {len(heads) - 4} more" if len(heads) > 4 else ""  # junk head tokens must not make it a page
        text += f"; other heads of this room {', '.join(heads[:4])}{more} (stop all but one)"
    return LogLine(logging.INFO, text)


class TickPolicy:
    """The decisions of the live ticks, and what they remember from one tick to the next."""

    def __init__(self, config: TickConfig, start: Clock):
        self.config = config
        self.locker = FrameLock(config.period)
        self.tick = 0  # ticks published
        self.failed_ticks = 0
        self.failing_since: float | None = None  # mono: the first of the failing ticks in a row
        self.failure: str | None = None  # set when the ticks kept failing: the run ends with it
        self.last_candidates: set[str] = set()
        self.query_at: float | None = None  # frame mode: when the next frames will be there (wall)
        self.next_t = start.mono  # timer mode: the next tick (mono)
        self.ahead: AheadPlan | None = None
        self.plan_costs: deque[float] = deque(maxlen=PLAN_COSTS_KEPT)  # s: select this far ahead
        self.used: dict[str, float] = {}  # camera -> capture time of the last frame it gave (never used twice)
        self.asked_at: float | None = None  # wall: the last tick's queries went out
        self._limit = RateLimiter(HEALTH_EVERY)
        self._health_at, self._health_ticks = start.mono, 0
        self._nobody_since: float | None = start.mono

    def begin(self, now: Clock, candidates: set[str]) -> Begin:
        """The candidates changed: say so, and ask the new set for their info."""
        if candidates == self.last_candidates:
            return Begin()
        self.last_candidates = set(candidates)
        k = self.config.k
        fewer = f" (fewer than k = {k}: every one is asked)" if k and 0 < len(candidates) < k else ""
        return Begin(frozenset(candidates),
                     (LogLine(logging.INFO, f"candidates: {', '.join(sorted(candidates)) or 'none'}{fewer}"),))

    def choose(self, now: Clock, candidates: set[str], occluders: tuple) -> Choice:
        """The plan made ahead holds while the candidates and the occluder priors are those it was
        made with (a node lost or back, a new occluder-prior message: select again)."""
        at = self.query_at if self.query_at is not None else now.wall
        ahead, self.ahead = self.ahead, None
        if ahead is not None and ahead.alive == candidates and ahead.occluders is occluders:
            return Choice(at, at + self.config.period, ahead)
        return Choice(at, at + self.config.period)

    def ask(self, plan: TickPlan | None, now: Clock, plan_cost_s: float) -> Ask:
        """Whom to ask and when: in frame mode, once the chosen cameras' next frames are due (they
        may differ from the last tick's)."""
        self.plan_costs.append(plan_cost_s)
        if self.query_at is not None and plan is not None:
            self.query_at = self.locker.due(plan.camera_ids, now.wall, self.used, self.asked_at) or self.query_at
        send_at = self.query_at if self.query_at is not None and self.query_at > now.wall else None
        cfg = self.config
        return Ask(plan.camera_ids if plan is not None else (), send_at, cfg.query_timeout, cfg.max_age)

    def retry(self, plan: TickPlan, answers: Mapping[str, P.Measurement | None], query_ts: float) -> Retry | None:
        """In frame mode, the cameras that answered with an older frame than the one due when asked."""
        if self.query_at is None:
            return None
        stale = self.locker.stale(plan.camera_ids, answers, query_ts)
        return Retry(tuple(stale)) if stale else None

    def publish(self, plan: TickPlan, fix: Fix, answers: Mapping[str, P.Measurement | None], now: Clock) -> Publish:
        """The tick's Estimate, stamped with the newest capture time used (the tick's start when none)."""
        stamps = [m.timestamp for m in answers.values() if m is not None]
        capture = max(stamps) if stamps else None
        est = make_estimate(self.config.room, self.tick, plan, fix, capture or now.wall)
        frames = tuple((cid, m.frame_index) for cid, m in answers.items() if m is not None)
        out = Publish(self.tick, est, capture, frames)
        self.tick += 1
        return out

    def finished(self, now: Clock, error: Exception | None = None) -> tuple[LogLine, ...]:
        """A tick ended (`error`: how it failed). Failed ticks are counted and logged rate-limited
        with their reason; after GIVE_UP_AFTER s of nothing but failures, `failure` says why."""
        if error is None:
            self.failing_since = None
            return ()
        self.failed_ticks += 1
        t = now.mono
        if self.failing_since is None:
            self.failing_since = t
        kind, text = type(error).__name__, str(error)
        logs = []
        held = self._limit.allow(("tick failed", kind, text[:200]), t)
        if held is not None:
            like = f", {held} like it in the last {HEALTH_EVERY:.0f} s" if held else ""
            logs.append(LogLine(logging.ERROR, f"tick {self.tick} failed: {kind}: {text} ({self.failed_ticks} failed "
                                f"so far{like}); carrying on", with_traceback=self.failed_ticks == 1))
        if t - self.failing_since >= GIVE_UP_AFTER:
            self.failure = (f"every tick failed for {t - self.failing_since:.0f} s ({self.failed_ticks} failed "
                            f"ticks), the last with {kind}: {error}")
            logs.append(LogLine(logging.ERROR, f"giving up: {self.failure}"))
        return tuple(logs)

    def health(self, now: Clock, candidates: set[str]) -> Health:
        """A head that sees no node says so, with where it listens; every HEALTH_EVERY s the health
        line is due (`ticks_per_s`)."""
        t, logs = now.mono, []
        if candidates:
            self._nobody_since = None
        elif self._nobody_since is None:
            self._nobody_since = t
        elif t - self._nobody_since >= NO_NODE_AFTER and self._limit.allow("no node", t) is not None:
            room = self.config.room
            where = ", ".join(self.config.endpoints) or "no endpoint (connect only)"
            logs.append(LogLine(logging.WARNING, f"no node has been seen for {t - self._nobody_since:.0f} s in room "
                                f"{room!r}; this head listens on {where}: start the nodes with room = {room!r} and "
                                f"connect = that endpoint (with this machine's address)"))
        if t - self._health_at < HEALTH_EVERY:
            return Health(tuple(logs))
        rate = (self.tick - self._health_ticks) / (t - self._health_at)
        self._health_at, self._health_ticks = t, self.tick
        return Health(tuple(logs), rate)

    def schedule(self, plan: TickPlan | None, asked: Asked | None, now: Clock) -> Wake:
        """When the next tick asks: just after its cameras' next frames (frame mode, once their
        frame clocks are known), else the fixed clock (falling behind skips ticks, never bursts)."""
        period = self.config.period
        wake = None
        if self.config.tick_mode == "frame" and plan is not None:
            self.locker.observe(plan.camera_ids, asked.answers, late=bool(asked.stale), now=now.wall)
            wake = self.locker.due(plan.camera_ids, now.wall, used_frames(asked.answers), asked.query_ts)
            self.asked_at = asked.query_ts
            self.used.update(used_frames(asked.answers))
        if wake is None:
            self.query_at = None
            self.next_t += period
            delay = self.next_t - now.mono
            if delay < -period:  # fell behind (overload): skip ticks rather than burst
                self.next_t, delay = now.mono, 0.0
            return Wake(delay)
        not_before = asked.query_ts + MIN_TICK_SPACING * period
        wake = max(wake, not_before)
        if self.config.select_ahead:  # select now, so the query goes out the moment the frames are there
            self.query_at = wake
            return Wake(ahead_for=wake, not_before=not_before)
        return Wake(self._sleep_until(wake, now))  # the selector thread is selecting already

    def planned_ahead(self, ahead: AheadPlan | None, wake: Wake, now: Clock) -> float:
        """The sleep once the next tick was selected ahead (`ahead` None: that failed; the tick
        selects again, where errors are logged): until the frames of the cameras it chose."""
        self.ahead = ahead
        at = wake.ahead_for
        if ahead is not None and ahead.plan is not None:
            at = max(self.locker.due(ahead.plan.camera_ids, now.wall, self.used, self.asked_at) or at,
                     wake.not_before)
        return self._sleep_until(at, now)

    def _sleep_until(self, at: float, now: Clock) -> float:
        """Wake before `at` by the selection's cost (none when it was made ahead)."""
        self.query_at = at
        if self.ahead is not None:
            lead = 0.0
        else:
            lead = min(max(self.plan_costs), 0.6 * self.config.period) if self.plan_costs else UNKNOWN_PLAN_COST
        delay = at - lead - WAKE_EARLY - now.wall
        self.next_t = now.mono + max(delay, 0.0)
        return delay
