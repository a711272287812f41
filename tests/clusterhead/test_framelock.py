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
