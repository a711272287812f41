"""The tick policy on a fake clock with scripted answers: every fault the live head's e2e tests
cover (tests/faults, tests/e2e) has its decision checked here, in milliseconds, with no process,
socket or thread: a node lost, a node frozen, a late and a future answer, a clock offset, an
occluder-prior message, a second head, a head that sees nobody, ticks that keep failing."""

from __future__ import annotations

import logging

import pytest

from camnet import protocol as P
from camnet.presets import paper_fig9_scene
from clusterhead.core.clock import ClockSample
from clusterhead.core.health import CameraHealth, HealthConfig
from clusterhead.core.planning import Head, HeadConfig, TickPlan
from clusterhead.core.tick import (GIVE_UP_AFTER, HEALTH_EVERY, MIN_TICK_SPACING, NO_NODE_AFTER, RETRY_AFTER,
                                   WAKE_EARLY, AheadPlan, Asked, Clock, LinkHealth, TickConfig, TickPolicy,
                                   health_line, newer_answers)
from clusterhead.core.tolerances import SCHEDULE_FUTURE_TOLERANCE
from clusterhead.live.clocks import ClockBook

RATE = 15.0
PERIOD = 1 / RATE
T0 = 1_000_000.0  # wall clock at the start (s)
M0 = 500.0  # monotonic clock at the start (s)


class FakeClock:
    """Both clocks, moved by hand."""

    def __init__(self):
        self.t = 0.0

    def now(self) -> Clock:
        return Clock(T0 + self.t, M0 + self.t)

    def advance(self, s: float) -> Clock:
        self.t += s
        return self.now()


def plan_of(*cams: str, t: float = T0) -> TickPlan:
    """A plan naming these cameras (the policy reads only which cameras a plan asks)."""
    return TickPlan(t, None, None, None, tuple(cams))


def m(cid: str, ts: float, frame: int = 0, seen: bool = True) -> P.Measurement:
    return P.Measurement(room="lab", camera_id=cid, frame_index=frame, timestamp=ts, seen=seen,
                         center_col=320.0 if seen else None, width_px=10.0 if seen else 0.0, image_width=640)


def policy(mode: str = "frame", *, select_ahead: bool = True, endpoints=()) -> tuple[TickPolicy, FakeClock]:
    clock = FakeClock()
    return TickPolicy(TickConfig("lab", RATE, mode, endpoints=tuple(endpoints), select_ahead=select_ahead),
                      clock.now()), clock


def locked(cams=("a", "b")) -> tuple[TickPolicy, FakeClock]:
    """A frame-mode policy after one tick whose answers taught it the cameras' frame clocks
    (frames at T0 + n * PERIOD) and whose next tick was selected ahead."""
    pol, clock = policy()
    plan = plan_of(*cams)
    pol.ask(plan, clock.now(), 0.005)
    answers = {c: m(c, T0) for c in cams}
    now = clock.advance(0.006)
    wake = pol.schedule(plan, Asked(answers, (), T0 + 0.001, now.wall), now)
    pol.planned_ahead(AheadPlan(plan, set(cams), ()), wake, clock.advance(0.002))
    return pol, clock


# --- the schedule


def test_frame_mode_wakes_just_after_the_next_frames_and_selects_ahead():
    pol, clock = policy()
    plan = plan_of("a", "b")
    ask = pol.ask(plan, clock.now(), 0.005)
    assert ask.cameras == ("a", "b") and ask.send_at is None  # no frame clock yet: ask now
    now = clock.advance(0.006)
    wake = pol.schedule(plan, Asked({"a": m("a", T0), "b": m("b", T0 - 0.001)}, (), T0 + 0.001, now.wall), now)
    margin = pol.locker.margin
    assert wake.ahead_for == pytest.approx(T0 + PERIOD + margin)  # the next frame of both, plus the scan-line
    assert wake.not_before == pytest.approx(T0 + 0.001 + MIN_TICK_SPACING * PERIOD)
    now = clock.advance(0.010)  # the driver selected ahead for 10 ms
    delay = pol.planned_ahead(AheadPlan(plan, {"a", "b"}, ()), wake, now)
    assert delay == pytest.approx(T0 + PERIOD + margin - WAKE_EARLY - now.wall)  # no lead: selected already
    assert pol.query_at == pytest.approx(T0 + PERIOD + margin)


def test_a_tick_that_selects_itself_wakes_early_by_its_selection_cost():
    pol, clock = policy(select_ahead=False)  # a selector thread selects
    plan = plan_of("a")
    pol.ask(plan, clock.now(), 0.012)
    now = clock.advance(0.006)
    wake = pol.schedule(plan, Asked({"a": m("a", T0)}, (), T0 + 0.001, now.wall), now)
    assert wake.ahead_for is None
    assert wake.delay == pytest.approx(pol.query_at - 0.012 - WAKE_EARLY - now.wall)


def test_the_next_tick_asks_when_its_own_cameras_frames_are_due():
    pol, clock = locked()
    now = clock.advance(0.02)
    ask = pol.ask(plan_of("a", "b"), now, 0.0)
    assert ask.send_at == pytest.approx(T0 + PERIOD + pol.locker.margin)
    assert ask.timeout == pytest.approx(0.030) and ask.max_age == pytest.approx(0.5)


def test_timer_mode_follows_a_fixed_clock_and_skips_ticks_when_behind():
    pol, clock = policy("timer")
    delays = []
    for _ in range(3):
        now = clock.advance(0.01)
        delays.append(pol.schedule(plan_of("a"), Asked({"a": m("a", now.wall)}, (), now.wall, now.wall), now).delay)
        clock.advance(delays[-1])
    assert delays[0] == pytest.approx(PERIOD - 0.01) and delays[1] == pytest.approx(PERIOD - 0.01)
    now = clock.advance(5 * PERIOD)  # a stall: far behind
    assert pol.schedule(None, None, now).delay == 0.0  # no burst of catch-up ticks
    assert pol.schedule(None, None, now).delay == pytest.approx(PERIOD)


# --- the faults


def test_a_node_lost_is_said_its_info_dropped_and_the_plan_made_ahead_not_used():
    pol, clock = locked(("a", "b", "c"))
    begin = pol.begin(clock.now(), {"a", "b", "c"})
    assert begin.fetch_info == {"a", "b", "c"} and "candidates: a, b, c" in begin.logs[0].message
    assert pol.begin(clock.now(), {"a", "b", "c"}).logs == ()  # unchanged: nothing to say or fetch
    pol.planned_ahead(AheadPlan(plan_of("a", "b", "c"), {"a", "b", "c"}, ()), pol.schedule(
        plan_of("a", "b", "c"), Asked({c: m(c, T0 + PERIOD) for c in "abc"}, (), T0 + PERIOD, T0 + PERIOD),
        clock.advance(PERIOD)), clock.now())
    begin = pol.begin(clock.now(), {"a", "c"})  # b's token is gone
    assert "candidates: a, c" in begin.logs[0].message
    choice = pol.choose(clock.now(), {"a", "c"}, ())
    assert choice.ahead is None and choice.at == pytest.approx(pol.query_at)  # select again, for the same frames


def test_a_head_that_sees_no_node_says_so_with_its_endpoint_rate_limited():
    pol, clock = policy(endpoints=["tcp/10.0.0.1:7447"])
    said = []
    for _ in range(int(25 / PERIOD)):
        said += [line.message for line in pol.health(clock.advance(PERIOD), set()).logs]
    assert 2 <= len(said) <= 3  # after NO_NODE_AFTER s, then once per HEALTH_EVERY s
    assert said[0].startswith(f"no node has been seen for {NO_NODE_AFTER:.0f} s in room 'lab'")
    assert "tcp/10.0.0.1:7447" in said[0] and "room = 'lab'" in said[0]
    assert pol.health(clock.advance(PERIOD), {"a"}).logs == ()


def test_a_frozen_node_leaves_the_candidates_is_reselected_around_and_comes_back():
    """The link's health (`CameraHealth`) turns its timeouts into "unavailable"; the policy
    then drops the plan made ahead and the tick selects among the others."""
    pol, clock = locked()
    health = CameraHealth(HealthConfig(timeouts=5))
    alive = {"a", "b"}
    for n in range(1, 6):  # b frozen: no answer for five ticks
        now = clock.advance(PERIOD)
        candidates = health.usable(alive)
        pol.begin(now, candidates)
        choice = pol.choose(now, candidates, ())
        plan = choice.ahead.plan if choice.ahead else plan_of(*sorted(candidates))
        answers = {"a": m("a", T0 + n * PERIOD, n), "b": None}
        health.record({"a": "seen", "b": "timeout"}, now.mono)
        wake = pol.schedule(plan, Asked(answers, (), now.wall, now.wall), now)
        if wake.ahead_for is not None:
            pol.planned_ahead(AheadPlan(plan, candidates, ()), wake, now)
    assert health.unavailable() == {"b": "timeout"}
    now = clock.advance(PERIOD)
    candidates = health.usable(alive)
    assert "candidates: a" in pol.begin(now, candidates).logs[0].message
    assert pol.choose(now, candidates, ()).ahead is None  # made with b: select again
    health.probe("b", "seen", now.mono)  # the monitor's probe: b answers again
    assert "candidates: a, b" in pol.begin(clock.advance(PERIOD), health.usable(alive)).logs[0].message


def test_a_late_answer_is_asked_again_and_the_newer_frame_kept():
    pol, clock = locked()
    due = T0 + PERIOD + pol.locker.margin
    now = clock.advance(due + 0.001 - clock.now().wall)
    query_ts = now.wall
    answers = {"a": m("a", T0 + PERIOD, 1), "b": m("b", T0, 0)}  # b's node had not processed frame 1 yet
    retry = pol.retry(plan_of("a", "b"), answers, query_ts)
    assert retry.cameras == ("b",) and retry.after == RETRY_AFTER
    merged = newer_answers(answers, {"b": m("b", T0 + PERIOD, 1)})
    assert merged["b"].frame_index == 1 and merged["a"] is answers["a"]
    assert newer_answers(answers, {"b": None})["b"] is answers["b"]  # the second try timing out keeps the first
    before = pol.locker.margin
    pol.schedule(plan_of("a", "b"), Asked(merged, retry.cameras, query_ts, now.wall), clock.advance(0.004))
    assert pol.locker.margin > before  # asked too early: the scan-line margin widens


def test_an_answer_from_the_future_is_not_learnt_and_does_not_move_the_schedule():
    pol, clock = locked()
    good, bad = locked()[0], pol
    now = clock.advance(PERIOD)
    answers = {"a": m("a", T0 + PERIOD, 1), "b": m("b", T0 + PERIOD, 1)}
    future = dict(answers, b=m("b", now.wall + 10 * SCHEDULE_FUTURE_TOLERANCE, 1))  # b's clock ahead
    w_good = good.schedule(plan_of("a", "b"), Asked(answers, (), now.wall - 0.004, now.wall), now)
    w_bad = bad.schedule(plan_of("a", "b"), Asked(future, (), now.wall - 0.004, now.wall), now)
    assert bad.locker.refused["b"] == 1 and good.locker.refused["b"] == 0
    assert max(bad.locker.recent["b"]) < now.wall  # never learnt as b's frame clock
    assert w_bad.ahead_for <= w_good.ahead_for + PERIOD  # the schedule is not pushed into the future


def test_a_clock_offset_corrected_by_the_clock_book_schedules_on_the_heads_clock():
    """A node 0.5 s ahead: its answers converted (`ClockBook.to_head`) lock the ticks to its
    frames; unconverted, every one of them would be refused as from the future."""
    book = ClockBook()
    book.add("a", ClockSample(0.5, 0.004, T0))
    pol, clock = policy()
    plan = plan_of("a")
    now = clock.advance(0.006)
    raw = m("a", T0 + 0.5, 0)  # its capture time on its own clock
    wake = pol.schedule(plan, Asked({"a": book.to_head("a", raw)}, (), T0 + 0.001, now.wall), now)
    assert wake.ahead_for == pytest.approx(T0 + PERIOD + pol.locker.margin)
    assert pol.locker.observe(["a"], {"a": raw}, now=now.wall) == ["a"]  # unconverted: refused
    line = health_line(15.0, {"a"}, LinkHealth(clocks=book.table()), 0).message
    assert "clock offsets a +500.0 ms (rtt 4.0)" in line


def test_an_occluder_prior_message_voids_the_plan_made_ahead():
    pol, clock = locked()
    scene_occluders = ()
    ahead = AheadPlan(plan_of("a", "b"), {"a", "b"}, scene_occluders)
    pol.ahead = ahead
    assert pol.choose(clock.now(), {"a", "b"}, scene_occluders).ahead is ahead  # nothing new: it holds
    pol.ahead = ahead
    message = (object(),)  # a new OccluderPriors message: a new tuple of priors
    assert pol.choose(clock.now(), {"a", "b"}, message).ahead is None  # select with it


def test_a_second_head_is_named_in_the_health_line():
    pol, clock = policy()
    assert pol.health(clock.advance(HEALTH_EVERY / 2), {"a"}).ticks_per_s is None
    health = pol.health(clock.advance(HEALTH_EVERY / 2), {"a"})
    assert health.ticks_per_s == 0.0
    line = health_line(health.ticks_per_s, {"a", "b"}, LinkHealth({"b": "timeout"}, {}, frozenset({"pc2-42"})), 3)
    assert line.level == logging.INFO
    assert line.message == ("health: 0.0 ticks/s; candidates a; unavailable b (timeout); failed ticks 3; clock "
                            "offsets not measured; other heads of this room pc2-42 (stop all but one)")


def test_ticks_that_keep_failing_are_logged_rate_limited_and_the_run_gives_up():
    pol, clock = policy()
    lines = []
    while pol.failure is None:
        lines += pol.finished(clock.advance(PERIOD), ValueError("ambiguous truth value"))
    assert pol.failed_ticks == pytest.approx(GIVE_UP_AFTER / PERIOD + 1, abs=2)
    failed = [ln for ln in lines if "failed: ValueError: ambiguous truth value" in ln.message]
    assert len(failed) == 2 and failed[0].with_traceback and not failed[1].with_traceback
    assert "like it in the last 10 s" in failed[1].message
    assert lines[-1].message.startswith("giving up: every tick failed for 10 s") and lines[-1].level == logging.ERROR


def test_one_good_tick_resets_the_failing_spell():
    pol, clock = policy()
    for _ in range(int(0.9 * GIVE_UP_AFTER / PERIOD)):
        pol.finished(clock.advance(PERIOD), RuntimeError("x"))
    assert pol.finished(clock.advance(PERIOD)) == ()
    for _ in range(int(0.9 * GIVE_UP_AFTER / PERIOD)):
        pol.finished(clock.advance(PERIOD), RuntimeError("x"))
    assert pol.failure is None


def test_an_unknown_tick_mode_is_refused():
    with pytest.raises(ValueError, match="unknown tick mode 'fast'"):
        TickConfig("lab", tick_mode="fast")


# --- what is published (a real head's selection and fusion)


@pytest.fixture(scope="module")
def head():
    scene = paper_fig9_scene()
    return Head(scene, HeadConfig(k=3, localizer="linear")), scene


def test_the_estimate_is_stamped_with_the_newest_capture_and_ticks_count(head):
    h, scene = head
    pol, clock = policy()
    plan = h.plan(T0, set(scene.camera_ids))
    a, b, c = plan.camera_ids
    answers = {a: m(a, T0 - 0.002, 7, seen=False), b: m(b, T0 - 0.001, 9, seen=False), c: None}
    fix = h.finish(plan, answers)
    pub = pol.publish(plan, fix, answers, clock.now())
    assert pub.tick == 0 and pol.tick == 1
    assert pub.capture_ts == pytest.approx(T0 - 0.001) and pub.estimate.timestamp == pytest.approx(T0 - 0.001)
    assert pub.frames == ((a, 7), (b, 9))
    assert pub.estimate.cameras_asked == plan.camera_ids and pub.estimate.method == "prior"  # nobody saw it
    assert pub.estimate.room == "lab"
    nobody = pol.publish(plan, fix, {a: None, b: None, c: None}, clock.advance(0.1))
    assert nobody.tick == 1 and nobody.capture_ts is None and nobody.estimate.timestamp == pytest.approx(T0 + 0.1)


# --- many ticks on the fake clock: the frame lock follows the frames one for one


def run_ticks(pol: TickPolicy, clock: FakeClock, cams: dict[str, float], n_ticks: int, processing: float = 0.002,
              select_s: float = 0.004, late_wake: float = 0.0005) -> list[dict[str, int]]:
    """Drive the policy as `LiveLoop` does, against cameras capturing at T0 + phase + n * PERIOD
    whose answer is their newest frame processed `processing` s after capture (a sleep ends
    `late_wake` s late); returns the frame index each camera gave, per tick."""

    def newest(cid: str, at: float) -> P.Measurement:
        n = int((at - processing - T0 - cams[cid]) // PERIOD)
        return m(cid, T0 + cams[cid] + n * PERIOD, n)

    used, plan = [], plan_of(*cams)
    clock.advance(0.1)  # the cameras have been capturing for a while
    for _ in range(n_ticks):
        now = clock.now()
        pol.begin(now, set(cams))
        choice = pol.choose(now, set(cams), ())
        if choice.ahead is None:
            now = clock.advance(select_s)  # the tick selects itself
        ask = pol.ask(plan, now, select_s)
        if ask.send_at is not None:
            clock.advance(ask.send_at - clock.now().wall + late_wake)
        query_ts = clock.now().wall
        answers = {c: newest(c, query_ts) for c in ask.cameras}
        retry = pol.retry(plan, answers, query_ts)
        if retry is not None:
            clock.advance(retry.after + late_wake)
            answers = newer_answers(answers, {c: newest(c, clock.now().wall) for c in retry.cameras})
        now = clock.advance(0.002)  # fused and published
        assert pol.finished(now) == ()
        used.append({c: a.frame_index for c, a in answers.items()})
        wake = pol.schedule(plan, Asked(answers, retry.cameras if retry else (), query_ts, now.wall), now)
        delay = wake.delay
        if wake.ahead_for is not None:
            delay = pol.planned_ahead(AheadPlan(plan, set(cams), ()), wake, clock.advance(select_s))
        clock.advance(max(delay, 0.0))
    return used


@pytest.mark.parametrize("processing", [0.001, 0.002, 0.006])
def test_the_ticks_follow_the_frames_one_for_one(processing):
    """Whatever the nodes' scan-line time: asked too early, a camera gives its previous frame, is
    asked again and the margin widens; so no frame is skipped and none is used twice."""
    pol, clock = policy()
    used = run_ticks(pol, clock, {"a": 0.0, "b": 0.011}, 120, processing=processing)
    steady = used[10:]
    for before, after in zip(steady, steady[1:]):
        assert after["a"] == before["a"] + 1 and after["b"] == before["b"] + 1  # never skipped, never twice


def test_ticks_that_select_in_a_thread_follow_the_frames_too():
    pol, clock = policy(select_ahead=False)
    used = run_ticks(pol, clock, {"a": 0.0, "b": 0.02}, 120)
    steady = used[5:]
    assert all(after["a"] == before["a"] + 1 for before, after in zip(steady, steady[1:]))
