"""What a live run reports: each published tick's timings (`TickRecord`, what `on_tick` gets) and
the run's summary (`LiveSummary`, whose `as_dict()` is `clusterhead run --summary-json`: its keys
are a contract). Times are seconds (timestamps `time.time()`), the summary's figures ms."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from clusterhead.live.stats import LinkStats, NodeEvent

MAX_RECORDS = 256  # whole tick records kept, the latest (about 1.5 KB each: a week's would be gigabytes)
TIMES_KEPT = 100_000  # ticks the summary's percentiles are over, the latest (about 2 h at 15 Hz; 16 bytes each)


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
    clock_drift_ppm: Mapping[str, float] | None = None  # camera -> its node clock's drift, when believed, 1e-6 s/s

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
            "clock_drift_ppm": dict(self.clock_drift_ppm or {}),
        }


class TickTimes:
    """The latest `size` ticks' capture->published latency and compute time (s), in a ring of two
    preallocated arrays: a long run's memory stays flat (a soak measures it, benchmarks/bench_soak.py)."""

    def __init__(self, size: int = TIMES_KEPT):
        self._latency = np.full(size, np.nan)  # NaN: the tick used no capture
        self._compute = np.zeros(size)
        self._n = 0

    def add(self, rec: TickRecord) -> None:
        i = self._n % len(self._compute)
        self._latency[i] = rec.published_ts - rec.capture_ts if rec.capture_ts is not None else np.nan
        self._compute[i] = rec.compute_s
        self._n += 1

    def latencies(self) -> np.ndarray:
        lat = self._latency[:min(self._n, len(self._latency))]
        return lat[~np.isnan(lat)]

    def computes(self) -> np.ndarray:
        return self._compute[:min(self._n, len(self._compute))].copy()


def summarize(records: Sequence[TickRecord], stats: LinkStats, events: Sequence[NodeEvent],
              failed_ticks: int = 0, selections_reused: int = 0, ticks: int | None = None,
              times: TickTimes | None = None, **extra) -> LiveSummary:
    """The summary; `ticks` (default: the records') counts every published tick, the percentiles
    are over `times` (the last TIMES_KEPT ticks) or, without it, over `records`."""
    if times is not None:
        lat, comp = times.latencies(), times.computes()
    else:
        lat = np.array([r.published_ts - r.capture_ts for r in records if r.capture_ts is not None])
        comp = np.array([r.compute_s for r in records])
    return LiveSummary(len(records) if ticks is None else ticks, Percentiles.of_seconds(lat),
                       Percentiles.of_seconds(comp), stats, tuple(events), failed_ticks, selections_reused, **extra)


def link_summary(loop, monitor=None) -> LiveSummary:
    """The summary of a live loop (`clusterhead.live.loop.LiveLoop`), its link (clock offsets,
    unavailable cameras, other heads) and its monitor (`clusterhead.live.monitor.Monitor`: the
    clock exchanges' count and cost)."""
    link, policy = loop.link, loop.policy
    clocks = link.clock_table()
    return summarize(list(loop.records), link.stats, list(link.events), policy.failed_ticks, loop.head.reused,
                     ticks=policy.tick, times=getattr(loop, "times", None),
                     clock_offsets_ms={c: round(link.clocks.offset(c) * 1e3, 3) for c in sorted(clocks)},
                     clock_drift_ppm={c: round(d * 1e6, 1) for c, d in sorted(link.clocks.drifts().items())},
                     clock_round_trips_ms={c: round(s.round_trip * 1e3, 3) for c, s in sorted(clocks.items())},
                     unavailable=link.unavailable(), other_heads=tuple(sorted(link.other_heads)),
                     duplicates=link.duplicates(), failure=policy.failure,
                     clock_exchanges=monitor.exchanges if monitor else 0,
                     clock_exchange_cpu_ms=monitor.exchange_cpu_s * 1e3 if monitor else 0.0,
                     selections_from_thread=loop.selector.used if loop.selector is not None else 0)
