"""Each node's clock offset against the head's, from NTP-style exchanges (pure arithmetic).

The head sends a clock query at t0 (its clock); the node notes t1 when it arrives and t2 when its
answer leaves (the node's clock); the head receives the answer at t3. With a symmetric path the
node's clock reads offset = ((t1 - t0) + (t2 - t3)) / 2 ahead of the head's, and the exchange's
round trip is (t3 - t0) - (t2 - t1). The error of one sample is at most half its round trip, so of
the recent samples the one with the lowest round trip is kept (as ntpd's clock filter does).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

DEFAULT_WINDOW = 8  # samples per node considered for the best one


@dataclass(frozen=True)
class ClockSample:
    offset: float  # s, node clock minus head clock
    round_trip: float  # s, network and scheduling time of the exchange (bounds the error by half)
    at: float  # s, head clock, when the answer arrived


def exchange_sample(t0: float, t1: float, t2: float, t3: float) -> ClockSample:
    """One exchange: t0 and t3 on the head's clock, t1 and t2 on the node's."""
    return ClockSample(((t1 - t0) + (t2 - t3)) / 2.0, max((t3 - t0) - (t2 - t1), 0.0), t3)


class ClockFilter:
    """The offset of one node: the lowest-round-trip sample among its last `window` exchanges."""

    def __init__(self, window: int = DEFAULT_WINDOW):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._samples: deque[ClockSample] = deque(maxlen=window)

    def add(self, sample: ClockSample) -> ClockSample:
        self._samples.append(sample)
        return self.best

    @property
    def best(self) -> ClockSample | None:
        return min(self._samples, key=lambda s: s.round_trip) if self._samples else None

    @property
    def offset(self) -> float:
        """s to add to a head time to get the node's clock (0 until the first exchange)."""
        best = self.best
        return best.offset if best is not None else 0.0

    def __len__(self) -> int:
        return len(self._samples)
