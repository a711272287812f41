"""The head's zenoh link to the nodes: discovery by liveliness, parallel queries with a deadline,
the estimates' publication, the head's own liveliness, and the moving-occluder priors another
tracker may publish.

Every payload is `camnet.protocol`'s (docs/protocol.md); a node that does not answer in time, or
answers with something malformed or too large, counts as not seeing, and is counted in `LinkStats`.
A shared camera (`camnet.scene.Camera.home_room`) is another room's node: the link waits for its
token, queries it, asks its info and (`clusterhead.live.monitor`) its clock under its home room's keys,
and accepts measurements naming that room. Each asked camera's outcome feeds `CameraHealth`
(`clusterhead.core.health`): the cameras the head may select are the alive ones that answer
usefully (`NodeLink.candidates`). The head works on
its own clock: a node's measured clock offset (`clusterhead.live.monitor`) converts the head's
nearest-frame requests into the node's clock and the answers' capture times back. Every warning
about the network is rate-limited (`RateLimiter`), and what it remembers is bounded. Times are
`time.time()` seconds.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Mapping

import numpy as np

from camnet import protocol as P
from camnet.scene import GaussianPrior
from clusterhead.core.clock import ClockFilter, ClockSample
from clusterhead.core.health import REASONS, CameraHealth, HealthConfig, RateLimiter, Transition

log = logging.getLogger("clusterhead")

FUTURE_TOLERANCE = 0.05  # s: a capture time later than this past the head's "now" is impossible
MAX_EVENTS = 512  # node events kept for the summary (flapping tokens cannot grow it)
WARN_EVERY = 10.0  # s between two warnings of one kind about one camera or peer


def default_head_id() -> str:
    """This head's id on `head_key`: host and process, as a key chunk."""
    raw = f"{socket.gethostname()}-{os.getpid()}"
    return (re.sub(r"[^A-Za-z0-9_.\-]", "_", raw).lstrip("_.-") or "head")[:64]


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


class NodeLink:
    """Discovery by liveliness, parallel queries with a deadline, estimate publication."""

    def __init__(self, session, room: str, scene_ids: Iterable[str] = (),
                 on_event: Callable[[NodeEvent], None] | None = None, *, health: HealthConfig | None = None,
                 announce: bool = True, head_id: str | None = None, homes: Mapping[str, str] | None = None):
        """`announce`: this is a head serving the room (its token, other heads watched), not a tool
        looking at it; `head_id`: its id on `head_key` (default: host and process); `homes`: the
        scene's shared cameras, camera id -> the room whose node serves it (`Scene.shared_cameras`)."""
        self.session = session
        self.room = room
        self.scene_ids = set(scene_ids)
        self.homes = {c: r for c, r in (homes or {}).items() if r != room}  # one dict lookup per query
        self.stats = LinkStats()
        self.events: deque[NodeEvent] = deque(maxlen=MAX_EVENTS)
        self.health = CameraHealth(health or HealthConfig())
        self.clocks: dict[str, ClockFilter] = {}
        self.infos: dict[str, P.NodeInfo] = {}
        self.head_id = head_id or default_head_id()
        self.other_heads: set[str] = set()
        self._answerers: dict[str, dict[str, str]] = {}  # camera -> {zenoh id of an answerer: hostname}
        self._alive: set[str] = set()
        self._seen: set[str] = set()  # cameras (of the scene) that appeared at least once
        self._lock = threading.Lock()
        self._on_event = on_event
        self._changed = threading.Event()
        self._warn = RateLimiter(WARN_EVERY)
        self._estimates = session.declare_publisher(P.estimate_key(room))
        self._handles = [self._estimates]
        # Every room's tokens: a node started in the wrong room is named in the log, not just missed.
        self._handles.append(session.liveliness().declare_subscriber(P.liveliness_wildcard("*"), self._on_liveliness,
                                                                     history=True))
        if announce:  # a head serving the room (not a tool looking at it): hold the token, watch for others
            import zenoh

            self._handles.append(session.liveliness().declare_token(P.head_key(room, self.head_id)))
            self._handles.append(session.liveliness().declare_subscriber(P.head_wildcard(room), self._on_head,
                                                                         history=True))
            self._handles.append(session.declare_subscriber(P.estimate_key(room), self._on_foreign_estimate,
                                                            allowed_origin=zenoh.Locality.REMOTE))

    # --- rate-limited warnings
    def warn(self, key: object, message: str, *args) -> None:
        """One warning per `key` and WARN_EVERY seconds (with how many were held back)."""
        held = self._warn.allow(key, time.monotonic())
        if held is None:
            return
        suffix = f" ({held} more like this in the last {WARN_EVERY:.0f} s)" if held else ""
        log.warning(message + suffix, *args)

    def room_of(self, cid: str) -> str:
        """The room whose keys camera `cid` answers under: its home room when shared, else this one."""
        return self.homes.get(cid, self.room)

    # --- discovery
    def _on_liveliness(self, sample) -> None:
        import zenoh

        try:
            room, cam = P.parse_key(sample.key_expr)
        except P.ProtocolError as exc:
            self._drop("bad liveliness key", exc)
            return
        home = self.homes.get(cam, self.room)
        if room != home:
            self._elsewhere(room, cam, home)
            return
        if self.scene_ids and cam not in self.scene_ids:
            with self._lock:
                self.stats.by_reason["node not in scene"] += 1
            self.warn(("phantom", cam), "node %s is alive but not in the scene: ignored (add it to the scene, or "
                      "fix the node's camera id)", cam)
            return
        kind = "appeared" if sample.kind == zenoh.SampleKind.PUT else "lost"
        with self._lock:
            before = cam in self._alive
            if kind == "appeared":
                self._alive.add(cam)
            else:
                self._alive.discard(cam)
                self.infos.pop(cam, None)
                self._answerers.pop(cam, None)
            changed = before != (kind == "appeared")
        if changed:
            if kind == "appeared" and cam not in self._seen:
                self._seen.add(cam)
                log.info("node %s appeared", cam)
            elif kind == "appeared":
                self.warn(("appeared", cam), "node %s appeared again", cam)
            else:
                self.warn(("lost", cam), "node %s lost (its liveliness token is gone)", cam)
            self._event(cam, kind)

    def _elsewhere(self, room: str, cam: str, home: str) -> None:
        """A token under a room the scene does not serve this camera in: named, ignored."""
        with self._lock:
            self.stats.by_reason["node in another room"] += 1
        if home != self.room:
            self.warn(("room", room, cam), "node %s is alive in room %r, but the scene shares it from room %r (its "
                      "cameras entry's room): ignored; start the node with --room %s, or fix the scene", cam, room,
                      home, home)
        elif cam in self.scene_ids or not self.scene_ids:
            self.warn(("room", room, cam), "node %s is alive in room %r, but this head serves room %r (the scene's "
                      "[room] name): ignored; start the node with --room %s, or give its cameras entry room = %r "
                      "(a shared camera)", cam, room, self.room, self.room, room)

    def _event(self, cam: str, kind: str) -> None:
        ev = NodeEvent(time.time(), cam, kind)
        if len(self.events) == self.events.maxlen:
            self.stats.node_events_dropped += 1
        self.events.append(ev)
        self._changed.set()
        if self._on_event:
            self._on_event(ev)

    def _on_head(self, sample) -> None:
        import zenoh

        other = str(sample.key_expr).rsplit("/", 1)[-1]
        if other == self.head_id:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            if len(self.other_heads) < 64:
                self.other_heads.add(other)
            self.warn(("head", other), "another cluster head serves room %r: %s (this one is %s); two heads "
                      "publish interleaved estimates: stop one of them", self.room, other, self.head_id)
        else:
            self.other_heads.discard(other)
            log.info("the other cluster head %s of room %r is gone", other, self.room)

    def _on_foreign_estimate(self, sample) -> None:
        with self._lock:
            self.stats.foreign_estimates += 1
        try:
            est = P.Estimate.from_bytes(sample.payload)
            what = f"tick {est.tick}, asking {', '.join(est.cameras_asked) or 'nobody'}"
        except P.ProtocolError as exc:
            what = f"malformed: {exc}"
        self.warn("foreign estimate", "an estimate on %s that this head did not publish (%s): another head or a "
                  "forger publishes in room %r; observers see both", P.estimate_key(self.room), what, self.room)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def candidates(self) -> set[str]:
        """The alive cameras the head may select: alive, and not unavailable for their answers."""
        with self._lock:
            self.health.forget(self._alive)
            for t in self.health.rest_over(time.monotonic()):
                self._transition(t)
            return self.health.usable(self._alive)

    def unavailable(self) -> dict[str, str]:
        with self._lock:
            return {c: r for c, r in self.health.unavailable().items() if c in self._alive}

    def wait_for(self, ids: Iterable[str], timeout: float) -> set[str]:
        """Block until all `ids` are alive or `timeout` passes; returns the alive set."""
        want = set(ids)
        deadline = time.monotonic() + timeout
        while True:
            alive = self.alive()
            if want <= alive or time.monotonic() >= deadline:
                return alive
            self._changed.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self._changed.clear()

    def fetch_info(self, ids: Iterable[str], timeout: float = 1.0, *, refresh: bool = False) -> None:
        """Ask nodes for their NodeInfo without waiting (answers land in `self.infos`); every
        answerer is heard, so two nodes claiming one camera id are named."""
        import zenoh

        for cid in ids:
            if cid in self.infos and not refresh:
                continue
            self.session.get(P.info_key(self.room_of(cid), cid), lambda reply, cid=cid: self._on_info(cid, reply),
                             target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                             timeout=timeout)

    def _on_info(self, cid: str, reply) -> None:
        if reply.ok is None:
            return
        try:
            info = P.NodeInfo.from_bytes(reply.ok.payload)
        except P.ProtocolError as exc:
            self._drop(f"info from {cid}", exc)
            return
        if info.camera_id != cid:
            self._drop(f"unexpected info from {cid}", f"it is for {info.camera_id}")
            return
        self.infos[cid] = info
        with self._lock:
            answerers = self._answerers.setdefault(cid, {})
            if len(answerers) < 8:
                answerers[str(reply.replier_id)] = info.hostname
            claims = dict(answerers)
        if len(claims) > 1:
            hosts = ", ".join(f"{h} (zenoh id {z[:8]})" for z, h in sorted(claims.items(), key=lambda kv: kv[1]))
            self.warn(("duplicate", cid), "%d nodes claim camera %s: %s; give each camera its own id in its "
                      "node.toml", len(claims), cid, hosts)

    def duplicates(self) -> dict[str, list[str]]:
        """Camera id -> the hostnames of its answerers, for the cameras more than one node claims."""
        with self._lock:
            return {c: sorted(a.values()) for c, a in self._answerers.items() if len(a) > 1}

    # --- clocks
    def add_clock_sample(self, cid: str, sample: ClockSample) -> ClockSample:
        """Another exchange with `cid`'s node; returns the filtered best."""
        with self._lock:
            if cid not in self.clocks and len(self.clocks) >= 4 * max(len(self.scene_ids), 16):
                self.clocks.clear()
            return self.clocks.setdefault(cid, ClockFilter()).add(sample)

    def offset(self, cid: str) -> float:
        """s the node's clock is ahead of the head's (0 until measured)."""
        f = self.clocks.get(cid)
        return f.offset if f is not None else 0.0

    def clock_table(self) -> dict[str, ClockSample]:
        with self._lock:
            return {c: f.best for c, f in self.clocks.items() if f.best is not None}

    # --- queries
    def image_sizes(self) -> dict[str, tuple[int, int]]:
        """Camera id -> (width, height) from the nodes' info replies."""
        return {cid: tuple(info.resolution) for cid, info in self.infos.items()}

    def _drop(self, what: str, exc: Exception | str) -> None:
        with self._lock:
            self.stats.malformed += 1
            self.stats.by_reason[what.split(" from ")[0]] += 1
            n = self.stats.malformed
        self.warn(("drop", what.split(" from ")[0]), "dropped %s: %s (%d dropped so far)", what, exc, n)

    def query(self, requests: Mapping[str, P.MeasurementRequest], timeout: float,
              max_age: float | None = None, *, record: bool | str = True) -> dict[str, P.Measurement | None]:
        """Ask each camera at once; wait at most `timeout` in total. Missing/bad answers are None.
        Request and answer times are on the head's clock. `record`: feed the outcomes to the
        cameras' health (True: a tick's queries; "probe": asking unavailable cameras on the side)."""
        handles = {}
        for cid, req in requests.items():
            self.stats.queries += 1
            off = self.offset(cid)
            if off and req.timestamp is not None:
                req = P.MeasurementRequest(timestamp=max(req.timestamp + off, 0.0), max_dt=req.max_dt)
            key = P.query_key(self.homes.get(cid, self.room), cid)  # a shared camera: its home room's key
            handles[cid] = self.session.get(key, payload=req.to_bytes(), timeout=timeout)
        out: dict[str, P.Measurement | None] = {}
        outcomes: dict[str, str] = {}
        for cid, replies in handles.items():
            # Every get carries the same zenoh timeout, issued together: iterating ends by the deadline.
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
            m = self._parse_measurement(cid, reply.ok.payload)
            if m is None:
                continue
            off = self.offset(cid)
            if off:
                m = replace(m, timestamp=max(m.timestamp - off, 0.0))
            now = time.time()
            if m.timestamp > now + FUTURE_TOLERANCE:
                self.stats.future += 1
                self.warn(("future", cid), "camera %s answered with a capture time %.3f s in this head's future: "
                          "its clock is ahead (synchronise it with chrony, docs/deployment.md)", cid,
                          m.timestamp - now)
                continue
            if max_age is not None and now - m.timestamp > max_age:
                self.stats.stale += 1
                continue
            m_out = m
        if m_out is not None:
            self.stats.answers += 1
            self.stats.seen += int(m_out.seen)
            outcome = "blind" if m_out.blind else ("seen" if m_out.seen else "unseen")
        elif outcome == "timeout":
            self.stats.timeouts += 1
        return m_out, outcome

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

    def _transition(self, t: Transition) -> None:
        if t.available:
            log.warning("camera %s is available for selection again", t.camera_id)
        else:
            log.warning("camera %s is unavailable for selection: %s", t.camera_id, REASONS[t.reason])
        ev = NodeEvent(time.time(), t.camera_id, "available" if t.available else "unavailable")
        if len(self.events) == self.events.maxlen:
            self.stats.node_events_dropped += 1
        self.events.append(ev)
        if self._on_event:
            self._on_event(ev)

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
            self._drop(f"error reply from {cid}", text)
        return True

    def _parse_measurement(self, cid: str, payload) -> P.Measurement | None:
        size = len(payload)
        if size > P.MAX_MEASUREMENT_BYTES:  # before copying or parsing it
            with self._lock:
                self.stats.oversized += 1
            self.warn(("oversized", cid), "dropped an answer of %d bytes from camera %s (a measurement may carry "
                      "at most %d bytes; %d dropped so far)", size, cid, P.MAX_MEASUREMENT_BYTES,
                      self.stats.oversized)
            return None
        try:
            m = P.Measurement.from_bytes(payload)
        except P.ProtocolError as exc:
            self._drop(f"malformed measurement from {cid}", exc)
            return None
        if m.camera_id != cid or m.room != self.homes.get(cid, self.room):
            self._drop(f"unexpected measurement from {cid}", f"it is for {m.room}/{m.camera_id}")
            return None
        return m

    def publish(self, estimate: P.Estimate) -> None:
        self._estimates.put(estimate.to_bytes())

    def close(self) -> None:
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - session already closed
                pass


class OccluderPriorFeed:
    """Moving-occluder priors published by another tracker on `occluders_key(room)` (optional): a
    `camnet.protocol.OccluderPriors` (means, covs in scene units); a malformed one is dropped and counted."""

    def __init__(self, session, room: str, link: NodeLink):
        self.priors: tuple[GaussianPrior, ...] | None = None
        self.received = 0
        self.link = link
        self._sub = session.declare_subscriber(P.occluders_key(room), self._on_sample)

    def _on_sample(self, sample) -> None:
        try:
            msg = P.OccluderPriors.from_bytes(sample.payload)
        except P.ProtocolError as exc:
            self.link._drop("malformed occluder priors", exc)
            return
        self.received += 1
        self.priors = tuple(GaussianPrior(np.array(m, float), np.array(c, float)) for m, c in zip(msg.means, msg.covs))

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - session already closed
            pass
