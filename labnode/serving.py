"""One camera's face on zenoh, shared by the live node and the measurement-log replay: the
measurement publisher, the liveliness token, and the three queryables (``query``, ``info``,
``clock``), answered from a ring buffer of the last measurements.

Both `labnode run` and `labnode replay-measurements` serve through :class:`CameraEndpoint`, so a
head cannot tell them apart: the same keys, the same payload bytes, the same `ErrorReply` codes.
Handlers run on zenoh's threads and never touch the camera loop.
"""

from __future__ import annotations

import bisect
import logging
import threading
import time
from collections import deque
from typing import Any, Callable

import zenoh

from camnet import protocol as P

log = logging.getLogger("labnode.serving")


class MeasurementRing:
    """The last N measurements of one camera as (timestamp s, wire payload), for "latest" and
    "nearest to t" lookups (thread-safe). The payload is kept so an answer is the published bytes."""

    def __init__(self, size: int):
        self._stamps: deque[float] = deque(maxlen=size)
        self._payloads: deque[bytes] = deque(maxlen=size)
        self._lock = threading.Lock()

    def append(self, m: P.Measurement, payload: bytes | None = None) -> None:
        self.append_raw(m.timestamp, m.to_bytes() if payload is None else payload)

    def append_raw(self, timestamp: float, payload: bytes) -> None:
        with self._lock:
            if self._stamps and timestamp < self._stamps[-1]:
                self._stamps.clear()  # clock stepped back: the old entries no longer sort
                self._payloads.clear()
            self._stamps.append(timestamp)
            self._payloads.append(payload)

    def latest_raw(self) -> tuple[float, bytes] | None:
        with self._lock:
            return (self._stamps[-1], self._payloads[-1]) if self._stamps else None

    def nearest_raw(self, timestamp: float) -> tuple[float, bytes] | None:
        with self._lock:
            if not self._stamps:
                return None
            stamps = list(self._stamps)
            i = bisect.bisect_left(stamps, timestamp)
            candidates = [j for j in (i - 1, i) if 0 <= j < len(stamps)]
            best = min(candidates, key=lambda j: abs(stamps[j] - timestamp))
            return stamps[best], self._payloads[best]

    def latest(self) -> P.Measurement | None:
        got = self.latest_raw()
        return None if got is None else P.Measurement.from_bytes(got[1])

    def nearest(self, timestamp: float) -> P.Measurement | None:
        got = self.nearest_raw(timestamp)
        return None if got is None else P.Measurement.from_bytes(got[1])

    def __len__(self) -> int:
        with self._lock:
            return len(self._stamps)


class RateLimitedLog:
    """Log the 1st, 2nd, 4th, 8th, ... then every 1000th occurrence: a flood must not flood the log."""

    def __init__(self, logger: logging.Logger = log):
        self.count = 0
        self._log = logger

    def __call__(self, msg: str, *args: Any) -> None:
        self.count += 1
        n = self.count
        if n & (n - 1) == 0 or n % 1000 == 0:
            self._log.warning(msg + " (%d so far)", *args, n)


class WindowedLog:
    """Log the first occurrence at once, then at most one line per `every` s with how many came
    since: a storm of bad or excess queries is said once, not once per query (nor once per doubling)."""

    def __init__(self, logger: logging.Logger = log, every: float = 10.0):
        self.count = 0
        self._log, self._every = logger, every
        self._told_at: float | None = None
        self._since = 0
        self._lock = threading.Lock()

    def __call__(self, msg: str, *args: Any) -> None:
        now = time.monotonic()
        with self._lock:
            self.count += 1
            self._since += 1
            if self._told_at is not None and now - self._told_at < self._every:
                return
            since, self._since, self._told_at = self._since, 0, now
        if self.count == 1:
            self._log.warning(msg, *args)
        else:
            self._log.warning(msg + " (%d like this in the last %.0f s, %d in all)", *args, since, self._every,
                              self.count)


MAX_QUERIES_PER_S = 2000.0  # one camera's answers (all three kinds); a head asks once a tick, at most 1000 ticks/s


class QueryBudget:
    """A token bucket: at most `rate` answers a second (bursts of one second's worth), so a query
    storm from a local process costs the node a counter per query, not a lookup and a reply, and
    the camera loop keeps its frame rate."""

    def __init__(self, rate: float = MAX_QUERIES_PER_S):
        self.rate = float(rate)
        self._tokens = self.rate
        self._at = time.monotonic()
        self._lock = threading.Lock()

    def take(self) -> bool:
        with self._lock:
            now = time.monotonic()
            self._tokens = min(self.rate, self._tokens + (now - self._at) * self.rate)
            self._at = now
            if self._tokens < 1.0:
                return False
            self._tokens -= 1.0
            return True


class EndpointStats:
    """What one camera's endpoint counted (fields shared with the node's CameraStats)."""

    published = 0
    queries = 0
    info_queries = 0
    clock_queries = 0
    malformed_queries = 0
    refused_queries = 0  # past the endpoint's query budget: not answered


class CameraEndpoint:
    """Publisher, liveliness token and queryables of camera `camera_id` in `room`.

    `info()` gives the camera's NodeInfo (None until known: then the info query gets a ``no_frame``
    error, as before the source opens). `clock` is the clock the clock exchange reports, s
    (``time.time``: under libfaketime it is the skewed clock, which is what the head must measure).
    """

    def __init__(self, room: str, camera_id: str, ring: MeasurementRing, info: Callable[[], P.NodeInfo | None],
                 stats: Any = None, clock: Callable[[], float] = time.time,
                 max_queries_per_s: float = MAX_QUERIES_PER_S):
        self.room, self.camera_id = room, camera_id
        self.ring = ring
        self.info = info
        self.stats = stats if stats is not None else EndpointStats()
        self.clock = clock
        self.stopping = False
        self._session = None
        self._publisher = None
        self._queryables: list = []
        self._token = None
        self._token_lock = threading.Lock()
        self._bad_query_log = WindowedLog(log)
        self._refused_log = WindowedLog(log)
        self.budget = QueryBudget(max_queries_per_s)

    def declare(self, session) -> None:
        room, cam = self.room, self.camera_id
        self._session = session
        self._publisher = session.declare_publisher(
            P.measurement_key(room, cam), congestion_control=zenoh.CongestionControl.DROP, express=True)
        self._queryables = [
            session.declare_queryable(P.query_key(room, cam), self._on_measurement_query),
            session.declare_queryable(P.info_key(room, cam), self._on_info_query),
            session.declare_queryable(P.clock_key(room, cam), self._on_clock_query),
        ]

    # --- publishing
    def publish(self, timestamp: float, payload: bytes) -> None:
        """Keep `payload` for queries and put it on the measurement key (a closing session is not an error)."""
        self.ring.append_raw(timestamp, payload)
        try:
            self._publisher.put(payload)
            self.stats.published += 1
        except Exception as exc:  # noqa: BLE001 - session closing under us
            if not self.stopping:
                log.warning("camera %s: publish failed: %s", self.camera_id, exc)

    def set_alive(self, alive: bool) -> None:
        """Hold the liveliness token while the camera delivers frames (idempotent, thread-safe)."""
        with self._token_lock:
            if alive and self._token is None and not self.stopping and self._session is not None:
                self._token = self._session.liveliness().declare_token(P.liveliness_key(self.room, self.camera_id))
            elif not alive and self._token is not None:
                try:
                    self._token.undeclare()
                except Exception:  # noqa: BLE001 - session already closed
                    pass
                self._token = None

    @property
    def alive(self) -> bool:
        return self._token is not None

    # --- queryables (zenoh threads)
    @staticmethod
    def _reply(query, key: str, payload: bytes) -> None:
        try:
            query.reply(key, payload)
        except Exception as exc:  # noqa: BLE001 - querier gone
            log.debug("reply failed: %s", exc)

    @staticmethod
    def _reply_error(query, code: str, message: str) -> None:
        try:
            query.reply_err(P.ErrorReply(code=code, message=message).to_bytes())
        except Exception as exc:  # noqa: BLE001 - querier gone
            log.debug("reply_err failed: %s", exc)

    def _malformed(self, query, what: str, reason: str) -> None:
        self.stats.malformed_queries += 1
        self._bad_query_log("camera %s: dropped malformed %s query: %s", self.camera_id, what, reason)
        self._reply_error(query, "bad_request", reason)

    def _within_budget(self) -> bool:
        """Whether this query may be answered; past the budget it is counted, told once, left unanswered."""
        if self.budget.take():
            return True
        self.stats.refused_queries += 1
        self._refused_log("camera %s: more than %.0f queries/s: the excess is not answered (a local process "
                          "flooding this node's queries?)", self.camera_id, self.budget.rate)
        return False

    def _on_measurement_query(self, query) -> None:
        self.stats.queries += 1
        if not self._within_budget():
            return
        try:
            req = P.parse_request(query.payload, query.parameters)
        except P.ProtocolError as exc:
            self._malformed(query, "measurement", str(exc))
            return
        got = self.ring.latest_raw() if req.timestamp is None else self.ring.nearest_raw(req.timestamp)
        if got is None:
            self._reply_error(query, "no_frame", f"camera {self.camera_id} has no measurement yet")
            return
        stamp, payload = got
        if req.timestamp is not None and req.max_dt is not None and abs(stamp - req.timestamp) > req.max_dt:
            self._reply_error(query, "too_far", f"nearest frame is {stamp - req.timestamp:+.3f} s from the request")
            return
        self._reply(query, P.query_key(self.room, self.camera_id), payload)

    @staticmethod
    def _has_payload(query) -> bool:
        payload = query.payload
        return payload is not None and bool(payload.to_bytes().strip())

    def _on_info_query(self, query) -> None:
        self.stats.info_queries += 1
        if not self._within_budget():
            return
        if self._has_payload(query):
            self._malformed(query, "info", "info queries take no payload")
            return
        info = self.info()
        if info is None:
            self._reply_error(query, "no_frame", f"camera {self.camera_id} has not opened its source yet")
            return
        self._reply(query, P.info_key(self.room, self.camera_id), info.to_bytes())

    def _on_clock_query(self, query) -> None:
        """The clock exchange: the node's receive and send times, on its own time.time() clock."""
        received = self.clock()
        self.stats.clock_queries += 1
        if not self._within_budget():
            return
        if self._has_payload(query):
            self._malformed(query, "clock", "clock queries take no payload")
            return
        reply = P.ClockReply(receive_time=received, send_time=max(received, self.clock()))
        self._reply(query, P.clock_key(self.room, self.camera_id), reply.to_bytes())

    def undeclare(self) -> None:
        self.stopping = True
        self.set_alive(False)
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:  # noqa: BLE001 - session already closed
                pass
        self._queryables = []
        if self._publisher is not None:
            try:
                self._publisher.undeclare()
            except Exception:  # noqa: BLE001
                pass
            self._publisher = None
