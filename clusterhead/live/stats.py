"""What the link counts and tells, shared by its parts: the drop and answer counters
(`LinkStats`, the `link` section of `--summary-json`), the node events (bounded), and the
rate-limited warnings (`LinkReporter.warn`: one per cause and WARN_EVERY seconds)."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Callable

from clusterhead.core.health import RateLimiter
from clusterhead.live.aggregate import AggregatedWarnings

log = logging.getLogger("clusterhead")

MAX_EVENTS = 512  # node events kept for the summary (flapping tokens cannot grow it)
WARN_EVERY = 10.0  # s between two warnings of one kind about one camera or peer


@dataclass
class LinkStats:
    queries: int = 0
    answers: int = 0
    seen: int = 0
    timeouts: int = 0  # no reply in time
    error_replies: int = 0  # the node answered with an ErrorReply (no frame, too far, ...)
    stale: int = 0  # older than max_age on the head's clock
    future: int = 0  # captured later than the head's "now" (a node clock ahead, uncorrected)
    malformed: int = 0  # dropped: not a valid payload, or not what was asked
    oversized: int = 0  # dropped before parsing: larger than the protocol's cap
    foreign_estimates: int = 0  # estimates on this room's key that this head did not publish
    node_events_dropped: int = 0  # node events beyond MAX_EVENTS (not kept)
    by_reason: Counter = field(default_factory=Counter)
    error_codes: Counter = field(default_factory=Counter)

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k not in ("by_reason", "error_codes")}
        d["malformed_by_reason"] = dict(self.by_reason)
        d["error_replies_by_code"] = dict(self.error_codes)
        return d


@dataclass(frozen=True)
class NodeEvent:
    time: float  # time.time()
    camera_id: str
    kind: str  # "appeared" | "lost" | "unavailable" | "available"


class LinkReporter:
    """The link's counters, its node events and its warnings (callbacks of zenoh's threads and the
    loop's thread share it: counts that several threads bump take `lock`)."""

    def __init__(self, on_event: Callable[[NodeEvent], None] | None = None):
        self.stats = LinkStats()
        self.events: deque[NodeEvent] = deque(maxlen=MAX_EVENTS)
        self.limiter = RateLimiter(WARN_EVERY)
        self.unknown = AggregatedWarnings(log, WARN_EVERY)  # ids the head does not know: said once, however many
        self.lock = threading.Lock()
        self._on_event = on_event

    def warn(self, key: object, message: str, *args) -> None:
        """One warning per `key` and WARN_EVERY seconds (with how many were held back)."""
        held = self.limiter.allow(key, time.monotonic())
        if held is None:
            return
        suffix = f" ({held} more like this in the last {WARN_EVERY:.0f} s)" if held else ""
        log.warning(message + suffix, *args)

    def warn_unknown(self, kind: str, item: str, message: str, *args, many: str, level: int = logging.WARNING) -> None:
        """A warning about an id the head does not know, said once however many come (`AggregatedWarnings`)."""
        self.unknown.warn(kind, item, message, *args, many=many, level=level)

    def drop(self, what: str, exc: Exception | str) -> None:
        """A payload dropped as malformed: counted by kind (`what` up to " from "), warned about."""
        kind = what.split(" from ")[0]
        with self.lock:
            self.stats.malformed += 1
            self.stats.by_reason[kind] += 1
            n = self.stats.malformed
        self.warn(("drop", kind), "dropped %s: %s (%d dropped so far)", what, exc, n)

    def reason(self, why: str) -> None:
        """Count a sample ignored for `why` (not malformed: e.g. a node of another room)."""
        with self.lock:
            self.stats.by_reason[why] += 1

    def event(self, camera_id: str, kind: str) -> NodeEvent:
        """Record a node event (the oldest forgotten past MAX_EVENTS) and tell the listener."""
        ev = NodeEvent(time.time(), camera_id, kind)
        if len(self.events) == self.events.maxlen:
            self.stats.node_events_dropped += 1
        self.events.append(ev)
        if self._on_event:
            self._on_event(ev)
        return ev
