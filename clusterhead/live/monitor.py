"""The head's background watch over its nodes, off the tick's path (its own thread):

- each node's clock offset, by the NTP-style exchange on `clock_key(room, cam)` (a shared camera's
  under its home room, `NodeLink.room_of`; a burst when the node appears, then a few samples every
  `clock_every` s; arithmetic and filter in `clusterhead.core.clock`), kept in the link, which
  converts requests and answers with it; an offset beyond half a frame period is a warning naming
  the node;
- the cameras the link holds unavailable (a frozen node, unusable answers, a blind camera) are
  asked for their latest measurement every `probe_every` s, so they come back when they answer;
- the alive nodes' info is asked again every `info_every` s from every answerer (two nodes
  claiming one camera id are then named, whenever the second one starts).

Both periodic jobs go in turns, a share of the nodes at each look (every LOOK_EVERY s), so a lab
of a hundred nodes costs the same per second but never a burst that holds up a tick. A node that
does not answer the clock exchange (an older labnode) keeps offset 0 and is named once. Times are `time.time()` seconds.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import zenoh

from camnet import protocol as P
from clusterhead.core.clock import ClockEvent, exchange_sample
from clusterhead.live.link import NodeLink

log = logging.getLogger("clusterhead")

LOOK_EVERY = 0.2  # s between two looks at what is due
CHRONY = "synchronise the PCs' clocks with chrony, the head as the server (docs/deployment.md)"


class Monitor:
    """Clock exchanges, probes of unavailable cameras and info refreshes, in a daemon thread."""

    def __init__(self, link: NodeLink, frame_period: float, *, clock_every: float = 3.0, burst: int = 6,
                 samples: int = 2, probe_every: float = 1.0, info_every: float = 5.0, timeout: float = 0.5,
                 max_age: float | None = 0.5):
        self.link = link
        self.frame_period = frame_period  # s: offsets beyond half of it are warned about
        self.clock_every, self.burst, self.samples = clock_every, burst, samples
        self.probe_every, self.info_every, self.timeout = probe_every, info_every, timeout
        self.max_age = max_age  # s: what the live loop accepts (a probe answer older is still unusable)
        self.exchanges = 0  # clock exchanges answered
        self.exchange_cpu_s = 0.0  # this thread's CPU time spent in clock exchanges
        self._measured: dict[str, float] = {}  # camera -> time.monotonic() of its last round
        self._info_at: dict[str, float] = {}  # camera -> time.monotonic() its info was last asked
        self._silent: set[str] = set()  # cameras whose node never answered a clock exchange
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="clusterhead-monitor", daemon=True)

    def start(self) -> Monitor:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2 * self.timeout + 1.0)

    def _run(self) -> None:
        last_probe = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                alive = self.link.alive()
                fresh = [c for c in alive if c not in self._measured]
                if fresh:  # a node that just appeared is measured at once
                    self.exchange(fresh, self.burst)
                # The others in turns, the longest unmeasured first, a share each look: with a hundred
                # nodes the exchanges (and their replies' callbacks) spread over the period instead of
                # arriving together and competing with a tick for the interpreter.
                due = self._oldest(self._measured, alive, self.clock_every, now)
                if due:
                    self.exchange(due, self.samples)
                if now - last_probe >= self.probe_every:
                    last_probe = now
                    self.probe()
                stale_info = self._oldest(self._info_at, alive, self.info_every, now, fresh_too=True)
                if stale_info:
                    self.link.fetch_info(stale_info, refresh=True)
                    self._info_at.update((c, now) for c in stale_info)
                for book in (self._measured, self._info_at):
                    for gone in [c for c in book if c not in alive]:
                        del book[gone]
            except Exception as exc:  # noqa: BLE001 - the watch must outlive a closing session
                if self._stop.is_set():
                    return
                log.warning("node monitor: %s", exc)
            self._stop.wait(LOOK_EVERY)

    @staticmethod
    def _oldest(book: dict[str, float], alive: set[str], every: float, now: float,
                fresh_too: bool = False) -> list[str]:
        """The cameras due (last done `every` s ago or more), oldest first, at most the share of one
        look (all of them once per `every` s)."""
        due = [c for c in alive if (c in book or fresh_too) and now - book.get(c, -1e9) >= every]
        due.sort(key=lambda c: book.get(c, -1e9))
        return due[:max(1, math.ceil(len(alive) * LOOK_EVERY / every))]

    def exchange(self, cams: list[str], rounds: int) -> None:
        """`rounds` clock exchanges with each camera's node, all cameras at once per round."""
        c0 = time.thread_time()
        answered: set[str] = set()
        for _ in range(rounds):
            answered |= self._round(cams)
            if self._stop.is_set():
                break
        self.exchange_cpu_s += time.thread_time() - c0
        now = time.monotonic()
        for cid in cams:
            self._measured[cid] = now
            if cid not in answered and cid not in self._silent:
                self._silent.add(cid)
                log.warning("node %s does not answer the clock exchange (%s): its capture times are taken as "
                            "on this head's clock", cid, P.clock_key(self.link.room_of(cid), cid))
            elif cid in answered:
                self._silent.discard(cid)
                self._check(cid)

    def _round(self, cams: list[str]) -> set[str]:
        done = threading.Event()
        pending = {"n": len(cams)}
        answered: set[str] = set()
        lock = threading.Lock()

        def on_reply(reply, cid: str, t0: float) -> None:
            t3 = time.time()
            if reply.ok is None:
                return
            try:
                r = P.ClockReply.from_bytes(reply.ok.payload)
            except P.ProtocolError as exc:
                self.link.reporter.drop(f"clock reply from {cid}", exc)
                return
            self.link.add_clock_sample(cid, exchange_sample(t0, r.receive_time, r.send_time, t3))
            with lock:
                answered.add(cid)
                self.exchanges += 1

        def on_done() -> None:
            with lock:
                pending["n"] -= 1
                if pending["n"] <= 0:
                    done.set()

        for cid in cams:
            t0 = time.time()
            handler = zenoh.handlers.Callback(lambda reply, cid=cid, t0=t0: on_reply(reply, cid, t0), on_done)
            self.link.session.get(P.clock_key(self.link.room_of(cid), cid), handler, timeout=self.timeout)
        done.wait(self.timeout + 0.5)
        return answered

    def _check(self, cid: str) -> None:
        """Warn about a step or a drift of the node's clock (once each; a step is measured again at
        once, by a burst), and (once per camera, again if it moves by a frame period) about an
        offset beyond half a frame."""
        for ev in self.link.clocks.changes(cid):
            log.warning(clock_change_line(cid, ev, self.frame_period))
            if ev.kind == "step":
                self._measured.pop(cid, None)  # the next look measures it afresh
        best = self.link.clocks.off_by(cid, self.frame_period)
        if best is not None:
            log.warning("node %s's clock is %+.1f ms off this head's (more than half a frame period, %.1f ms): the "
                        "head corrects its requests, but %s", cid, best.offset * 1e3, self.frame_period * 500, CHRONY)

    def probe(self) -> None:
        """Ask each unavailable camera for its latest measurement: a useful answer makes it available."""
        down = self.link.unavailable()
        if not down:
            return
        self.link.query({c: P.MeasurementRequest() for c in down}, self.timeout, self.max_age, record="probe")


def clock_change_line(cid: str, ev: ClockEvent, frame_period: float) -> str:
    """The one line a person reads about a node's clock that stepped or drifts."""
    if ev.kind == "step":
        return (f"node {cid}'s clock stepped {ev.size * 1e3:+.1f} ms (now {ev.offset * 1e3:+.1f} ms off this head's): "
                f"measured again and corrected; {CHRONY}")
    ppm = ev.size * 1e6
    frame = frame_period / abs(ev.size) if ev.size else math.inf
    return (f"node {cid}'s clock drifts {ppm:+.0f} ppm ({ev.size * 1e3:+.2f} ms/s, a frame period every "
            f"{frame:.0f} s) against this head's: corrected along the drift; {CHRONY}")
