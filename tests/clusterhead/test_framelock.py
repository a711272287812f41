"""The frame lock recovers by itself from one bad capture timestamp."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import protocol as P
from clusterhead.core.framelock import FrameLock

PERIOD = 1 / 15
T0 = 1_000_000.0


def m(ts):
    return P.Measurement(room="r", camera_id="c", frame_index=1, timestamp=ts, seen=False, center_col=None,
                         width_px=0.0, image_width=640)


def run(lock, n0, n1, bad_at=None, bad=0.0):
    for n in range(n0, n1):
        ts = T0 + n * PERIOD
        answer = ts + bad if n == bad_at else ts
        lock.observe(["c"], {"c": m(answer)}, now=ts + 0.004)


@given(st.floats(0.01, 100.0))
@settings(max_examples=50, deadline=None)
def test_a_future_timestamp_is_refused_and_the_schedule_kept(ahead):
    good, hit = FrameLock(PERIOD, margin=0.002), FrameLock(PERIOD, margin=0.002)
    run(good, 0, 10)
    run(hit, 0, 10, bad_at=5, bad=ahead)
    now = T0 + 9 * PERIOD + 0.01
    assert hit.due(["c"], now) == pytest.approx(good.due(["c"], now), abs=1e-9)
    assert hit.refused["c"] == 1


@given(st.floats(-1.9, -0.001))
@settings(max_examples=50, deadline=None)
def test_a_past_timestamp_ages_out_within_the_horizon(behind):
    good, hit = FrameLock(PERIOD, margin=0.002), FrameLock(PERIOD, margin=0.002)
    run(good, 0, 5)
    run(hit, 0, 5, bad_at=4, bad=behind)
    later = int((FrameLock.HORIZON + 0.5) / PERIOD)
    run(good, 5, 5 + later)
    run(hit, 5, 5 + later)
    now = T0 + (4 + later) * PERIOD + 0.01
    assert hit.due(["c"], now) == pytest.approx(good.due(["c"], now), abs=1e-9)


@given(phases=st.lists(st.floats(0.0, 0.999), min_size=2, max_size=9), busy=st.floats(0.0, 0.9))
@settings(max_examples=60, deadline=None)
def test_ticks_follow_the_frames_one_for_one_however_long_the_head_was_busy(phases, busy):
    """A head that spends part of a period publishing and selecting still asks for the very next
    frames: each camera's first frame after the one it gave (at 30 fps, 30 ticks a second)."""
    period = 1 / 30
    lock = FrameLock(period)
    cams = [f"c{i}" for i in range(len(phases))]
    for n in range(4):  # the lock learns every camera's clock
        for cam, ph in zip(cams, phases):
            ts = T0 + (n + ph) * period
            lock.observe([cam], {cam: m(ts)}, now=ts + 0.004)
    used = {cam: T0 + (3 + ph) * period for cam, ph in zip(cams, phases)}  # the frames the last tick got
    now = max(used.values()) + 0.002 + busy * period  # answers, fusion, publication, the next selection
    due = lock.due(cams, now, after=used)
    latest_next = max(used.values()) + period
    assert due == pytest.approx(min(latest_next + lock.margin, now + 1.5 * period), abs=1e-9)
    # A camera new to the selection imposes nothing: its latest frame is new to this tick.
    assert lock.due([*cams, "fresh"], now, after=used) is None  # ... once its clock is known
    lock.observe(["fresh"], {"fresh": m(now - 0.01)}, now=now)
    assert lock.due([*cams, "fresh"], now, after=used) == pytest.approx(lock.due(cams, now, after=used), abs=1e-9)


def test_a_camera_new_to_the_selection_gives_a_frame_captured_after_the_last_tick_asked():
    period = 1 / 15
    lock = FrameLock(period)
    for n in range(4):
        lock.observe(["old"], {"old": m(T0 + n * period)}, now=T0 + n * period + 0.004)
        lock.observe(["new"], {"new": m(T0 + (n + 0.5) * period)}, now=T0 + (n + 0.5) * period + 0.004)
    asked_at = T0 + 3 * period + 0.006  # the last tick asked "old" for its frame 3
    used = {"old": T0 + 3 * period}
    now = asked_at + 0.010
    due = lock.due(["old", "new"], now, after=used, since=asked_at)
    # "new"'s frame 3.5 came after the last tick asked; "old"'s next is frame 4: the later of the two.
    assert due == pytest.approx(T0 + 4 * period + lock.margin, abs=1e-9)
    # Had "new"'s frame come before the last tick asked, the tick waits for its next one.
    late_ask = T0 + 3.6 * period
    assert lock.due(["new"], late_ask + 0.001, after=used, since=late_ask) == pytest.approx(
        T0 + 4.5 * period + lock.margin, abs=1e-9)
