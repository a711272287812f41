"""A node clock that moves during a run (`clusterhead.core.clock.ClockFilter`): a step replaces
the offset at once, an outlier does not, a drift is fitted and followed, noise is no drift."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.clock import ClockFilter, ClockSample


def samples(offset_at, times, rtt=0.001, rng=None):
    """Exchanges at head `times` of a clock whose true offset is offset_at(t), each off by up to half its round trip."""
    rng = rng or random.Random(0)
    out = []
    for t in times:
        rt = rtt * rng.uniform(0.5, 3.0)
        out.append(ClockSample(offset_at(t) + rng.uniform(-rt / 2, rt / 2), rt, t))
    return out


def monitor_times(seconds: float) -> list[float]:
    """As the monitor asks: a burst of six when the node appears, then two every 3 s."""
    times = [0.01 * i for i in range(6)]
    t = 3.0
    while t <= seconds:
        times += [t, t + 0.01]
        t += 3.0
    return times


def feed(f: ClockFilter, smps) -> None:
    for s in smps:
        f.add(s)


@given(before=st.floats(-2.0, 2.0), jump=st.one_of(st.floats(-1.0, -0.02), st.floats(0.02, 1.0)))
@settings(max_examples=60, deadline=None)
def test_a_step_is_reported_once_with_its_size_and_the_offset_measured_again(before, jump):
    f = ClockFilter()
    feed(f, samples(lambda t: before, monitor_times(30)))
    assert not f.events
    feed(f, samples(lambda t: before + jump, [31.0, 31.01, 34.0, 34.01]))
    (ev,) = f.events
    assert ev.kind == "step" and ev.size == pytest.approx(jump, abs=0.003)
    assert f.offset_at(35.0) == pytest.approx(before + jump, abs=0.002)


def test_one_outlier_is_not_a_step():
    f = ClockFilter()
    feed(f, samples(lambda t: 0.2, monitor_times(20)))
    f.add(ClockSample(0.9, 0.001, 21.0))  # a lone wrong sample (a reply delayed on one side only)
    feed(f, samples(lambda t: 0.2, [21.01, 24.0, 24.01]))
    assert not f.events and f.offset == pytest.approx(0.2, abs=0.002)


@given(ppm=st.one_of(st.floats(-3000, -200), st.floats(200, 3000)), base=st.floats(-1.0, 1.0))
@settings(max_examples=60, deadline=None)
def test_a_drift_is_fitted_reported_once_and_followed(ppm, base):
    f = ClockFilter()
    rate = ppm * 1e-6
    feed(f, samples(lambda t: base + rate * t, monitor_times(60)))
    drifts = [e for e in f.events if e.kind == "drift"]
    assert len(drifts) == 1 and not [e for e in f.events if e.kind == "step"]
    assert f.slope == pytest.approx(rate, rel=0.15, abs=20e-6)
    # carried along the drift, the offset a few seconds after the last exchange is still right
    assert f.offset_at(64.0) == pytest.approx(base + rate * 64.0, abs=0.002)


@pytest.mark.parametrize("seed", range(20))
def test_noisy_exchanges_of_a_steady_clock_are_no_drift_and_no_step(seed):
    rng = random.Random(seed)
    f = ClockFilter()
    # round trips of a loaded machine: mostly 1 ms, now and then 10-30 ms
    for s in samples(lambda t: 0.05, monitor_times(180), rtt=0.001, rng=rng):
        if rng.random() < 0.2:
            rt = rng.uniform(0.01, 0.03)
            s = ClockSample(0.05 + rng.uniform(-rt / 2, rt / 2), rt, s.at)
        f.add(s)
    assert not f.events and f.slope == 0.0
    assert f.offset == pytest.approx(0.05, abs=0.001)


def test_a_drift_that_stops_is_no_longer_followed():
    f = ClockFilter()
    rate = 1e-3
    feed(f, samples(lambda t: rate * t, monitor_times(60)))
    assert f.slope == pytest.approx(rate, rel=0.15)
    at60 = rate * 60.0
    later = [t for t in monitor_times(300) if t > 60.0]  # chrony takes over: the offset holds still
    feed(f, samples(lambda t: at60, later))
    assert abs(f.slope) < 50e-6 and not [e for e in f.events if e.kind == "step"]
    assert f.offset_at(310.0) == pytest.approx(at60, abs=0.002)
