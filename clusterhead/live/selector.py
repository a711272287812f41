"""Selection in a thread of its own, off the tick's path (`clusterhead run --selection-thread`).

With a hundred cameras the greedy selection over all of them takes most of a 30 fps frame period
(about 19 ms for 128 cameras and k = 9 on one core of the 2-core VM), while everything else a
tick does (the queries, the fix, the publication) costs the same whatever the number of cameras.
Here the selection runs beside the ticks: a tick takes the newest finished selection (made for the
tracker's prior of a tick or two before) and asks for the next one, which is computed while this
tick's answers are awaited and fused. The compiled kernels release the interpreter's lock, so on
a second core the two overlap. What it costs: at 128 cameras, a selection one tick old has a
predicted MSE under the current prior 0.04 % above a fresh one's (median; p99 3.2 %), measured
over the scale benchmark's walk (docs/performance.md).

A tick falls back to selecting itself when no selection was made for its candidates and occluder
priors (the first tick, a node that appeared or went), so a selection never names a camera that
is gone. The tracker is shared: its update (the loop thread) and its prior (this thread) hold
`tracker_lock`.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

from clusterhead.core.planning import Head, TickPlan, same_priors

log = logging.getLogger("clusterhead")

MAX_AGE_PERIODS = 3.0  # a selection made for a time more than this many frame periods before the tick is not used


@dataclass(frozen=True)
class Request:
    """Select for the target's prior at `time_s` among `alive`, with these occluder priors."""

    time_s: float
    alive: frozenset
    occluders: tuple


@dataclass(frozen=True)
class Made:
    """A finished selection and what it cost (s)."""

    request: Request
    plan: TickPlan | None
    wall_s: float
    cpu_s: float


class BackgroundSelector:
    """Selects for the newest request in a daemon thread; `latest` gives the newest result."""

    def __init__(self, head: Head, period: float):
        self.head = head
        self.period = period  # s: the frame period (how old a selection may be)
        self.tracker_lock = threading.Lock()
        self.made = 0  # selections finished
        self.used = 0  # ... taken by a tick
        self._cv = threading.Condition()
        self._request: Request | None = None
        self._result: Made | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="clusterhead-selector", daemon=True)
        self._thread.start()

    def ask(self, time_s: float, alive: frozenset, occluders: tuple) -> None:
        """Select for `time_s` next (an older request not started yet is dropped)."""
        with self._cv:
            self._request = Request(time_s, alive, occluders)
            self._cv.notify()

    def latest(self, time_s: float, alive: frozenset, occluders: tuple) -> Made | None:
        """The newest selection made for these candidates and occluder priors, not too old for `time_s`."""
        with self._cv:
            made = self._result
        if made is None or made.plan is None or made.request.alive != alive:
            return None
        if not same_priors(made.request.occluders, occluders):
            return None
        if not -self.period <= time_s - made.request.time_s <= MAX_AGE_PERIODS * self.period:
            return None
        self.used += 1
        return made

    def prior(self, time_s: float):
        with self.tracker_lock:
            return self.head.prior(time_s)

    def _run(self) -> None:
        head = self.head
        while True:
            with self._cv:
                while self._request is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                req, self._request = self._request, None
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                plan = head.select_for(req.time_s, req.alive, self.prior(req.time_s), req.occluders)
            except Exception as exc:  # noqa: BLE001 - the tick selects itself then, and logs its own errors
                log.debug("background selection failed: %s", exc)
                plan = None
            made = Made(req, plan, time.perf_counter() - t0, time.thread_time() - c0)
            with self._cv:
                self._result = made
                self.made += 1

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(2.0)
