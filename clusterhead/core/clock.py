"""Each node's clock offset against the head's, from NTP-style exchanges (pure arithmetic).

The head sends a clock query at t0 (its clock); the node notes t1 when it arrives and t2 when its
answer leaves (the node's clock); the head receives the answer at t3. With a symmetric path the
node's clock reads offset = ((t1 - t0) + (t2 - t3)) / 2 ahead of the head's, and the exchange's
round trip is (t3 - t0) - (t2 - t1). The error of one sample is at most half its round trip, so of
the recent samples the one with the lowest round trip is kept (as ntpd's clock filter does).

A clock that is not just off but moves during a run is followed too (`ClockFilter.events` says so):

- a step (someone set the clock, chrony stepped it): two samples in a row that agree with each
  other but not with the offset expected at their time, by more than STEP_MIN_S and their round
  trips, replace the window: the offset is measured again from them at once;
- a drift (an oscillator running fast or slow, no NTP): the slope of the samples' offsets against
  time (least squares, each weighted by its round trip), once it is DRIFT_MIN_PPM or more, well
  beyond its standard error, over at least DRIFT_MIN_SPAN_S; from then on the offset at a time is
  the best sample's carried along that slope.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

DEFAULT_WINDOW = 8  # samples per node considered for the best one
HISTORY = 40  # samples per node the drift is fitted on (about a minute at the monitor's pace)
STEP_MIN_S = 0.010  # s: a jump smaller than this is no step worth the name (a sixth of a 15 fps frame)
DRIFT_MIN_PPM = 50.0  # 1e-6 s/s: slower drifts are left to chrony (a cheap crystal's is 10-50)
DRIFT_MIN_SPAN_S = 10.0  # s of samples before a drift is believed
PROVISIONAL_SPAN_S = 2.5  # s of samples before their slope is trusted to expect the next offset
DRIFT_MIN_MOVE_S = 0.002  # s: the fitted line must have moved the offset this much over its span
DRIFT_SIGMAS = 6.0  # the slope must be this many of its standard errors (a chance slope is not a drift)


@dataclass(frozen=True)
class ClockSample:
    offset: float  # s, node clock minus head clock
    round_trip: float  # s, network and scheduling time of the exchange (bounds the error by half)
    at: float  # s, head clock, when the answer arrived


@dataclass(frozen=True)
class ClockEvent:
    """A change of a node's clock seen in its exchanges."""

    kind: str  # "step" | "drift"
    size: float  # step: s the offset jumped by; drift: s/s the offset moves by (1e-6 = 1 ppm)
    offset: float  # s, the offset measured after it (node minus head)
    at: float  # s, head clock


def exchange_sample(t0: float, t1: float, t2: float, t3: float) -> ClockSample:
    """One exchange: t0 and t3 on the head's clock, t1 and t2 on the node's."""
    return ClockSample(((t1 - t0) + (t2 - t3)) / 2.0, max((t3 - t0) - (t2 - t1), 0.0), t3)


def fit_slope(samples: list[ClockSample]) -> tuple[float, float] | None:
    """The offset's slope (s/s) over `samples` and its standard error, by least squares, each sample
    weighted by 1/σ² with σ its error's spread (uniform within half its round trip); None with
    fewer than 4 samples or all at one time."""
    if len(samples) < 4:
        return None
    w = [12.0 / (s.round_trip + 5e-4) ** 2 for s in samples]  # σ² of a uniform error over ±rt/2 is rt²/12
    t0 = samples[0].at
    sw = sum(w)
    mt = sum(wi * (s.at - t0) for wi, s in zip(w, samples)) / sw
    mo = sum(wi * s.offset for wi, s in zip(w, samples)) / sw
    var = sum(wi * (s.at - t0 - mt) ** 2 for wi, s in zip(w, samples))
    if var <= 0.0:
        return None
    return sum(wi * (s.at - t0 - mt) * (s.offset - mo) for wi, s in zip(w, samples)) / var, var ** -0.5


def fit_drift(samples: list[ClockSample]) -> float | None:
    """The offset's slope (s/s) when it is believable: over DRIFT_MIN_SPAN_S or more, at least
    DRIFT_MIN_PPM and DRIFT_SIGMAS standard errors, and moving the offset by DRIFT_MIN_MOVE_S; else None."""
    fit = fit_slope(samples)
    if fit is None:
        return None
    slope, error = fit
    span = samples[-1].at - samples[0].at
    if (span < DRIFT_MIN_SPAN_S or abs(slope) < max(DRIFT_MIN_PPM * 1e-6, DRIFT_SIGMAS * error)
            or abs(slope) * span < DRIFT_MIN_MOVE_S):
        return None
    return slope


@dataclass
class _Track:
    """What the filter follows besides its window: the drift's samples and slope, a suspected step."""

    history: deque[ClockSample] = field(default_factory=lambda: deque(maxlen=HISTORY))
    slope: float = 0.0  # s/s, once a drift is believed
    drift_reported: bool = False
    suspect: ClockSample | None = None  # a sample that disagreed with the offset expected


class ClockFilter:
    """The offset of one node: the lowest-round-trip sample among its last `window` exchanges,
    carried along its drift; steps and drifts are appended to `events`."""

    def __init__(self, window: int = DEFAULT_WINDOW):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._samples: deque[ClockSample] = deque(maxlen=window)
        self._track = _Track()
        self.events: list[ClockEvent] = []  # taken by whoever reports them

    def add(self, sample: ClockSample) -> ClockSample:
        tr = self._track
        last = tr.history[-1] if tr.history else None
        # a drift not yet believed still moves the offset between exchanges: expect it along the slope so far
        slope = tr.slope or _provisional_slope(tr.history)
        if last is not None and not _agree(sample, last, slope):
            if tr.suspect is not None and _agree(sample, tr.suspect, slope):
                self._step(tr.suspect, sample, last, slope)
                return self.best
            tr.suspect = sample  # one sample: an outlier or the first after a step; the next one says which
            return self.best
        tr.suspect = None
        self._samples.append(sample)
        tr.history.append(sample)
        slope = fit_drift(list(tr.history))
        if slope is not None:
            tr.slope = slope
            if not tr.drift_reported:
                tr.drift_reported = True
                self.events.append(ClockEvent("drift", slope, self.offset_at(sample.at), sample.at))
        elif tr.drift_reported:  # a drift once believed is followed as it changes (chrony may have stopped it)
            tr.slope = _provisional_slope(tr.history)
        return self.best

    def _step(self, first: ClockSample, second: ClockSample, last: ClockSample, slope: float) -> None:
        tr = self._track
        expected = last.offset + slope * (first.at - last.at)
        self._samples.clear()
        tr.history.clear()
        tr.suspect = None
        for s in (first, second):
            self._samples.append(s)
            tr.history.append(s)
        self.events.append(ClockEvent("step", first.offset - expected, self.offset_at(second.at), second.at))

    @property
    def best(self) -> ClockSample | None:
        return min(self._samples, key=lambda s: s.round_trip) if self._samples else None

    @property
    def slope(self) -> float:
        """s/s the offset moves by (0 until a drift is believed)."""
        return self._track.slope

    @property
    def offset(self) -> float:
        """s to add to a head time to get the node's clock (0 until the first exchange), by the best sample."""
        best = self.best
        return best.offset if best is not None else 0.0

    def offset_at(self, t: float) -> float:
        """The offset at head time `t`: the best sample's, carried along the drift."""
        best = self.best
        return best.offset + self._track.slope * (t - best.at) if best is not None else 0.0

    def __len__(self) -> int:
        return len(self._samples)


def _provisional_slope(history: deque[ClockSample]) -> float:
    """The slope so far, over PROVISIONAL_SPAN_S or more of samples (a burst's alone is all noise); else 0."""
    if len(history) < 4 or history[-1].at - history[0].at < PROVISIONAL_SPAN_S:
        return 0.0
    fit = fit_slope(list(history))
    return fit[0] if fit is not None else 0.0


def _agree(a: ClockSample, b: ClockSample, slope: float) -> bool:
    """Whether two samples measure one clock (b's offset carried to a's time along `slope`), within
    their round trips (each sample's error is at most half its own) and STEP_MIN_S."""
    return abs(a.offset - (b.offset + slope * (a.at - b.at))) <= max(STEP_MIN_S, a.round_trip + b.round_trip)
