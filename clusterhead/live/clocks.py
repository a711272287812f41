"""The clock book: each node's clock offset against the head's (the exchanges are
`clusterhead.live.monitor`'s, the arithmetic `clusterhead.core.clock`'s), the conversions of
requests and answers between the two clocks (at the time of each, along a node's drift), and when
an offset, a step or a drift is worth a warning. Bounded: past `max_cameras` nodes it starts again
(junk camera ids cannot grow it)."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

from camnet import protocol as P
from clusterhead.core.clock import ClockEvent, ClockFilter, ClockSample


class ClockBook:
    """Per camera, its node's clock offset (s, node minus head; 0 until measured)."""

    def __init__(self, max_cameras: int = 64):
        self.max_cameras = max_cameras
        self._filters: dict[str, ClockFilter] = {}
        self._warned: dict[str, float] = {}  # camera -> the offset last warned about
        self._lock = threading.Lock()

    def add(self, cid: str, sample: ClockSample) -> ClockSample:
        """Another exchange with `cid`'s node; returns the filtered best."""
        with self._lock:
            if cid not in self._filters and len(self._filters) >= self.max_cameras:
                self._filters.clear()
            return self._filters.setdefault(cid, ClockFilter()).add(sample)

    def offset(self, cid: str, at: float | None = None) -> float:
        """s the node's clock is ahead of the head's at head time `at` (default now; 0 until measured)."""
        f = self._filters.get(cid)
        return f.offset_at(time.time() if at is None else at) if f is not None else 0.0

    def drifts(self) -> dict[str, float]:
        """Camera -> s/s its node's clock drifts by, for the cameras whose drift is believed."""
        with self._lock:
            return {c: f.slope for c, f in self._filters.items() if f.slope}

    def changes(self, cid: str) -> list[ClockEvent]:
        """The steps and drifts seen in `cid`'s exchanges since last asked (each said once)."""
        with self._lock:
            f = self._filters.get(cid)
            if f is None or not f.events:
                return []
            out, f.events = f.events, []
        if any(e.kind == "step" for e in out):
            self._warned[cid] = out[-1].offset  # the step's line says the new offset: no second warning
        return out

    def table(self) -> dict[str, ClockSample]:
        """Camera -> its best exchange, for the cameras measured."""
        with self._lock:
            return {c: f.best for c, f in self._filters.items() if f.best is not None}

    def to_node(self, cid: str, request: P.MeasurementRequest) -> P.MeasurementRequest:
        """A nearest-frame request on the head's clock, on the node's."""
        off = self.offset(cid)
        if off and request.timestamp is not None:
            return P.MeasurementRequest(timestamp=max(request.timestamp + off, 0.0), max_dt=request.max_dt)
        return request

    def to_head(self, cid: str, m: P.Measurement) -> P.Measurement:
        """An answer's capture time, on the head's clock."""
        off = self.offset(cid)
        return replace(m, timestamp=max(m.timestamp - off, 0.0)) if off else m

    def off_by(self, cid: str, frame_period: float) -> ClockSample | None:
        """The camera's best exchange when its offset is worth a warning: beyond half a frame
        period, and not warned about before (again once it moved by a frame period); else None."""
        best = self.table().get(cid)
        if best is None or abs(best.offset) <= frame_period / 2:
            return None
        last = self._warned.get(cid)
        if last is not None and abs(best.offset - last) < frame_period:
            return None
        self._warned[cid] = best.offset
        return best
