"""The clock-offset arithmetic (NTP's four timestamps and its minimum-delay filter)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from clusterhead.core.clock import ClockFilter, exchange_sample

times = st.floats(min_value=0.0, max_value=0.05)


@given(offset=st.floats(min_value=-5.0, max_value=5.0), out=times, back=times, busy=times)
def test_a_symmetric_exchange_recovers_the_offset_and_the_round_trip(offset, out, back, busy):
    t0 = 1_000.0
    t1 = t0 + out + offset
    t2 = t1 + busy
    t3 = t2 - offset + back
    sample = exchange_sample(t0, t1, t2, t3)
    assert sample.round_trip == pytest.approx(out + back, abs=1e-9)
    assert abs(sample.offset - offset) <= sample.round_trip / 2 + 1e-9


def test_the_filter_keeps_the_lowest_round_trip_of_its_window():
    f = ClockFilter(window=3)
    assert f.offset == 0.0 and f.best is None
    f.add(exchange_sample(0.0, 0.51, 0.51, 0.02))  # rt 20 ms, offset 0.5
    f.add(exchange_sample(1.0, 1.6, 1.6, 1.2))  # rt 200 ms: a slow one is ignored
    assert f.offset == pytest.approx(0.5)
    f.add(exchange_sample(2.0, 2.5005, 2.5005, 2.001))  # rt 1 ms wins
    assert f.best.round_trip == pytest.approx(0.001)
    f.add(exchange_sample(3.0, 3.6, 3.6, 3.2))
    f.add(exchange_sample(4.0, 4.6, 4.6, 4.2))
    f.add(exchange_sample(5.0, 5.6, 5.6, 5.2))  # the good samples have left the window
    assert f.offset == pytest.approx(0.5) and len(f) == 3
