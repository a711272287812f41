"""The per-camera query path and its health: one `CameraQuerier` per camera (its key, its home
room's for a shared camera), asked all at once with one deadline; each answer checked (size
before parsing, payload, camera and room, capture time neither in the future nor too old, on the
head's clock through the `ClockBook`) and its outcome fed to `CameraHealth`
(`clusterhead.core.health`), which says which alive cameras the head may select. A camera that
does not answer in time, or answers with something it cannot use, counts as not seeing."""

from __future__ import annotations

import logging
import threading
import time
from typing import Iterable, Mapping

from camnet import protocol as P
from clusterhead.core.health import REASONS, CameraHealth, HealthConfig, Transition
from clusterhead.core.tolerances import ANSWER_FUTURE_TOLERANCE
from clusterhead.live.clocks import ClockBook
from clusterhead.live.stats import LinkReporter

log = logging.getLogger("clusterhead")

MAX_QUERIERS = 1024  # cameras with a querier kept (junk ids cannot grow the book)


class CameraQuerier:
    """One camera's zenoh querier, declared once on the camera's exact query key (its home room's
    for a shared camera) and reused by every tick: a `Session.get` per camera per tick parsed and
    checked the key and set up the query's options anew each time, a querier does it once
    (docs/performance.md, "One querier per camera": 0.6 of the gets' time to issue). The key names
    one camera of one room, so access control stays exact: a query never reaches another camera.
    zenoh fixes a querier's timeout when it is declared, so the path keeps one per (camera, timeout)."""

    def __init__(self, session, room: str, camera_id: str, timeout: float):
        self.camera_id = camera_id
        self.key = P.query_key(room, camera_id)
        self.timeout = timeout
        self._querier = session.declare_querier(self.key, timeout=timeout)

    def get(self, request: P.MeasurementRequest):
        """Send the request; the replies come through the returned handle, by the querier's timeout."""
        return self._querier.get(payload=request.to_bytes())

    def close(self) -> None:
        try:
            self._querier.undeclare()
        except Exception:  # noqa: BLE001 - session already closed
            pass


class QueryPath:
    """Queries with a deadline, the answers' checks and counts, and the cameras' health."""

    def __init__(self, session, room: str, homes: Mapping[str, str], clocks: ClockBook, reporter: LinkReporter,
                 health: HealthConfig | None = None):
        self.session, self.room, self.homes = session, room, dict(homes)
        self.clocks, self.reporter, self.stats = clocks, reporter, reporter.stats
        self.health = CameraHealth(health or HealthConfig())
        self._queriers: dict[tuple[str, float], CameraQuerier] = {}
        self._lock = threading.Lock()  # the health and the queriers: the loop's queries and the monitor's probes

    def querier(self, cid: str, timeout: float) -> CameraQuerier:
        """Camera `cid`'s querier with this `timeout` (s), declared on first use."""
        q = self._queriers.get((cid, timeout))
        if q is None:
            with self._lock:  # the loop's queries and the monitor's probes
                q = self._queriers.get((cid, timeout))
                if q is None:
                    if len(self._queriers) >= MAX_QUERIERS:
                        # Dropped, not undeclared: a query another thread is making through one of
                        # them finishes; zenoh undeclares each querier when its last reference goes.
                        self._queriers.clear()
                    q = CameraQuerier(self.session, self.homes.get(cid, self.room), cid, timeout)
                    self._queriers[(cid, timeout)] = q
        return q

    def close(self) -> None:
        """Undeclare every querier (before the session closes)."""
        with self._lock:
            for q in self._queriers.values():
                q.close()
            self._queriers.clear()

    def query(self, requests: Mapping[str, P.MeasurementRequest], timeout: float,
              max_age: float | None = None, *, record: bool | str = True) -> dict[str, P.Measurement | None]:
        """Ask each camera at once; wait at most `timeout` in total. Missing/bad answers are None.
        Request and answer times are on the head's clock. `record`: feed the outcomes to the
        cameras' health (True: a tick's queries; "probe": asking unavailable cameras on the side)."""
        handles = {}
        for cid, req in requests.items():
            self.stats.queries += 1
            handles[cid] = self.querier(cid, timeout).get(self.clocks.to_node(cid, req))
        out: dict[str, P.Measurement | None] = {}
        outcomes: dict[str, str] = {}
        for cid, replies in handles.items():
            # Every querier of the call has the same zenoh timeout, issued together: iterating ends by the deadline.
            out[cid], outcomes[cid] = self._collect(cid, replies, max_age)
        if record:
            self.record(outcomes, probe=record == "probe")
        return out

    def _collect(self, cid: str, replies, max_age: float | None) -> tuple[P.Measurement | None, str]:
        """The camera's answer (head clock) and its outcome (`clusterhead.core.health.OUTCOMES`)."""
        m_out, outcome = None, "timeout"
        for reply in replies:
            if reply.ok is None:
                if self._error_reply(cid, reply):
                    outcome = "unusable"
                continue
            outcome = "unusable"
            m = self._parse(cid, reply.ok.payload)
            if m is not None and self._in_time(cid, m, time.time(), max_age):
                m_out = m
        if m_out is not None:
            self.stats.answers += 1
            self.stats.seen += int(m_out.seen)
            outcome = "blind" if m_out.blind else ("seen" if m_out.seen else "unseen")
        elif outcome == "timeout":
            self.stats.timeouts += 1
        return m_out, outcome

    def _in_time(self, cid: str, m: P.Measurement, now: float, max_age: float | None) -> bool:
        """Neither captured in the head's future (a node clock ahead) nor older than `max_age`."""
        if m.timestamp > now + ANSWER_FUTURE_TOLERANCE:
            self.stats.future += 1
            self.reporter.warn(("future", cid), "camera %s answered with a capture time %.3f s in this head's "
                               "future: its clock is ahead (synchronise it with chrony, docs/deployment.md)", cid,
                               m.timestamp - now)
            return False
        if max_age is not None and now - m.timestamp > max_age:
            self.stats.stale += 1
            return False
        return True

    def _error_reply(self, cid: str, reply) -> bool:
        """Count an error reply; False when it is zenoh's own timeout (no node answered)."""
        raw = reply.err.payload
        try:
            err = P.ErrorReply.from_bytes(raw)
            self.stats.error_replies += 1
            self.stats.error_codes[err.code] += 1
            log.debug("node %s: %s: %s", cid, err.code, err.message)
        except P.ProtocolError:
            text = raw.to_bytes()[:40]
            if text.lower() == b"timeout":  # zenoh's own timeout reply
                return False
            self.reporter.drop(f"error reply from {cid}", text)
        return True

    def _parse(self, cid: str, payload) -> P.Measurement | None:
        """The answer on the head's clock; None (counted) when too large, malformed or not what was asked."""
        size = len(payload)
        if size > P.MAX_MEASUREMENT_BYTES:  # before copying or parsing it
            with self.reporter.lock:
                self.stats.oversized += 1
            self.reporter.warn(("oversized", cid), "dropped an answer of %d bytes from camera %s (a measurement may "
                               "carry at most %d bytes; %d dropped so far)", size, cid, P.MAX_MEASUREMENT_BYTES,
                               self.stats.oversized)
            return None
        try:
            m = P.Measurement.from_bytes(payload)
        except P.ProtocolError as exc:
            self.reporter.drop(f"malformed measurement from {cid}", exc)
            return None
        if m.camera_id != cid or m.room != self.homes.get(cid, self.room):
            self.reporter.drop(f"unexpected measurement from {cid}", f"it is for {m.room}/{m.camera_id}")
            return None
        return self.clocks.to_head(cid, m)

    # --- health
    def record(self, outcomes: Mapping[str, str], probe: bool = False) -> None:
        """Feed asked cameras' outcomes to their health; log and record who became (un)available."""
        now = time.monotonic()
        with self._lock:
            if probe:
                changes = [t for c, o in outcomes.items() if (t := self.health.probe(c, o, now)) is not None]
            else:
                changes = self.health.record(outcomes, now)
            for t in changes:
                self._transition(t)

    def candidates(self, alive: Iterable[str]) -> set[str]:
        """Of the alive cameras, those the head may select (not unavailable for their answers)."""
        alive = set(alive)
        with self._lock:
            self.health.forget(alive)
            for t in self.health.rest_over(time.monotonic()):
                self._transition(t)
            return self.health.usable(alive)

    def unavailable(self, alive: Iterable[str]) -> dict[str, str]:
        """Of the alive cameras, those that may not be selected now -> why."""
        alive = set(alive)
        with self._lock:
            return {c: r for c, r in self.health.unavailable().items() if c in alive}

    def view_report(self, cid: str, info: P.NodeInfo) -> None:
        """A node's info says how far its camera turned since calibration: a moved camera is not selected."""
        with self._lock:
            t = self.health.view(cid, info.pan_change_deg, info.tilt_change_deg)
            if t is not None:
                self._transition(t)

    def _transition(self, t: Transition) -> None:
        if t.reason == "moved":
            if t.available:
                log.warning("camera %s is back at its calibrated view: available for selection again", t.camera_id)
            else:
                log.warning("camera %s %s since calibration: not used; run `calibrate repose %s SESSION` with a "
                            "short recording of it (docs/calibration.md, \"A bumped camera\")", t.camera_id, t.detail,
                            t.camera_id)
        elif t.available:
            log.warning("camera %s is available for selection again", t.camera_id)
        else:
            log.warning("camera %s is unavailable for selection: %s", t.camera_id, REASONS[t.reason])
        self.reporter.event(t.camera_id, "available" if t.available else "unavailable")
