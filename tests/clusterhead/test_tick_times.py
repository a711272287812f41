"""The live summary's tick times (`clusterhead.live.summary.TickTimes`): the latest ticks'
latencies and compute times in a fixed ring, the same percentiles as the records gave."""

from __future__ import annotations

import numpy as np

from clusterhead.live.stats import LinkStats
from clusterhead.live.summary import TickRecord, TickTimes, summarize


def record(i: int, capture: bool = True) -> TickRecord:
    t = 1.7e9 + i / 15
    return TickRecord(i, t - 0.001 * (i % 7) if capture else None, t, 0.002 + 1e-4 * (i % 5), ("cam01",), ())


def test_the_ring_keeps_the_latest_ticks_and_skips_ticks_without_a_capture():
    times = TickTimes(size=10)
    for i in range(25):
        times.add(record(i, capture=i % 4 != 0))
    kept = [record(i, capture=i % 4 != 0) for i in range(15, 25)]
    assert sorted(times.computes()) == sorted(r.compute_s for r in kept)
    assert sorted(times.latencies()) == sorted(r.published_ts - r.capture_ts for r in kept if r.capture_ts)


def test_the_summary_from_the_ring_is_the_summary_from_the_records():
    recs = [record(i, capture=i % 3 != 0) for i in range(500)]
    times = TickTimes()
    for r in recs:
        times.add(r)
    a = summarize(recs, LinkStats(), [])
    b = summarize(recs[-10:], LinkStats(), [], ticks=500, times=times)
    assert b.ticks == 500
    assert np.isclose(a.latency_ms.p50, b.latency_ms.p50) and np.isclose(a.latency_ms.p99, b.latency_ms.p99)
    assert np.isclose(a.compute_ms.p50, b.compute_ms.p50) and np.isclose(a.compute_ms.p99, b.compute_ms.p99)
