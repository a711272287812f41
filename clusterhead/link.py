"""The head's zenoh link to the nodes: discovery by liveliness, parallel queries with a deadline,
the estimates' publication, and the moving-occluder priors another tracker may publish.

Every payload is `camnet.protocol`'s (docs/protocol.md); a node that does not answer in time, or
answers with something malformed, counts as not seeing, and is counted in `LinkStats`. Times are
`time.time()` seconds.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping

import numpy as np

from camnet import protocol as P
from camnet.scene import GaussianPrior

log = logging.getLogger("clusterhead")


@dataclass
class LinkStats:
    queries: int = 0
    answers: int = 0
    seen: int = 0
    timeouts: int = 0  # no reply in time
    error_replies: int = 0  # the node answered with an ErrorReply (no frame, too far, ...)
    stale: int = 0
    malformed: int = 0  # dropped: not a valid payload, or not what was asked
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
    kind: str  # "appeared" | "lost"


class NodeLink:
    """Discovery by liveliness, parallel queries with a deadline, estimate publication."""

    def __init__(self, session, room: str, scene_ids: Iterable[str] = (),
                 on_event: Callable[[NodeEvent], None] | None = None):
        self.session = session
        self.room = room
        self.scene_ids = set(scene_ids)
        self.stats = LinkStats()
        self.events: list[NodeEvent] = []
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._on_event = on_event
        self._changed = threading.Event()
        self.infos: dict[str, P.NodeInfo] = {}
        self._estimates = session.declare_publisher(P.estimate_key(room))
        self._other_rooms: set[tuple[str, str]] = set()
        # Every room's tokens: a node started in the wrong room is named in the log, not just missed.
        self._sub = session.liveliness().declare_subscriber(P.liveliness_wildcard("*"), self._on_liveliness,
                                                            history=True)

    # --- discovery
    def _on_liveliness(self, sample) -> None:
        import zenoh

        try:
            room, cam = P.parse_key(sample.key_expr)
        except P.ProtocolError as exc:
            self._drop("bad liveliness key", exc)
            return
        if room != self.room:
            key = (room, cam)
            if key not in self._other_rooms:
                self._other_rooms.add(key)
                log.warning("node %s is alive in room %r, but this head serves room %r (the scene's [room] name): "
                            "ignored; start the node with --room %s", cam, room, self.room, self.room)
            return
        if self.scene_ids and cam not in self.scene_ids:
            with self._lock:
                self.stats.by_reason["node not in scene"] += 1
            log.warning("node %s is alive but not in the scene: ignored", cam)
            return
        kind = "appeared" if sample.kind == zenoh.SampleKind.PUT else "lost"
        with self._lock:
            before = cam in self._alive
            if kind == "appeared":
                self._alive.add(cam)
            else:
                self._alive.discard(cam)
            changed = before != (kind == "appeared")
        if changed:
            ev = NodeEvent(time.time(), cam, kind)
            self.events.append(ev)
            (log.info if kind == "appeared" else log.warning)("node %s %s", cam, kind)
            self._changed.set()
            if self._on_event:
                self._on_event(ev)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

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

    def fetch_info(self, ids: Iterable[str], timeout: float = 1.0) -> None:
        """Ask new nodes for their NodeInfo without waiting: answers land in `self.infos`."""
        for cid in ids:
            if cid in self.infos:
                continue

            def on_reply(reply, cid=cid):
                if reply.ok is None:
                    return
                try:
                    info = P.NodeInfo.from_bytes(reply.ok.payload)
                except P.ProtocolError as exc:
                    self._drop(f"info from {cid}", exc)
                    return
                if info.camera_id == cid:
                    self.infos[cid] = info
                else:
                    self._drop(f"unexpected info from {cid}", f"it is for {info.camera_id}")

            self.session.get(P.info_key(self.room, cid), on_reply, timeout=timeout)

    # --- queries
    def image_sizes(self) -> dict[str, tuple[int, int]]:
        """Camera id -> (width, height) from the nodes' info replies."""
        return {cid: tuple(info.resolution) for cid, info in self.infos.items()}

    def _drop(self, what: str, exc: Exception | str) -> None:
        with self._lock:
            self.stats.malformed += 1
            self.stats.by_reason[what.split(" from ")[0]] += 1
            n = self.stats.malformed
        if n & (n - 1) == 0 or n % 1000 == 0:
            log.warning("dropped %s: %s (%d dropped so far)", what, exc, n)

    def query(self, requests: Mapping[str, P.MeasurementRequest], timeout: float,
              max_age: float | None = None) -> dict[str, P.Measurement | None]:
        """Ask each camera at once; wait at most `timeout` in total. Missing/bad answers are None."""
        handles = {}
        for cid, req in requests.items():
            self.stats.queries += 1
            handles[cid] = self.session.get(P.query_key(self.room, cid), payload=req.to_bytes(), timeout=timeout)
        out: dict[str, P.Measurement | None] = {}
        for cid, replies in handles.items():
            # Every get carries the same zenoh timeout, issued together: iterating ends by the deadline.
            out[cid] = None
            got_reply = False
            for reply in replies:
                got_reply = True
                if reply.ok is None:
                    got_reply = self._error_reply(cid, reply)
                    continue
                m = self._parse_measurement(cid, reply.ok.payload)
                if m is None:
                    continue
                if max_age is not None and time.time() - m.timestamp > max_age:
                    self.stats.stale += 1
                    continue
                out[cid] = m
            if out[cid] is not None:
                self.stats.answers += 1
                self.stats.seen += int(out[cid].seen)
            elif not got_reply:
                self.stats.timeouts += 1
        return out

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
        try:
            m = P.Measurement.from_bytes(payload)
        except P.ProtocolError as exc:
            self._drop(f"malformed measurement from {cid}", exc)
            return None
        if m.camera_id != cid or m.room != self.room:
            self._drop(f"unexpected measurement from {cid}", f"it is for {m.room}/{m.camera_id}")
            return None
        return m

    def publish(self, estimate: P.Estimate) -> None:
        self._estimates.put(estimate.to_bytes())

    def close(self) -> None:
        for h in (self._sub, self._estimates):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - session already closed
                pass


class OccluderPriorFeed:
    """Moving-occluder priors published by another tracker on `occluders_key(room)` (optional): a
    `camnet.protocol.OccluderPriors` (means, covs in scene units); a malformed one is dropped and counted."""

    def __init__(self, session, room: str, link: NodeLink):
        self.priors: tuple[GaussianPrior, ...] | None = None
        self.link = link
        self._sub = session.declare_subscriber(P.occluders_key(room), self._on_sample)

    def _on_sample(self, sample) -> None:
        try:
            msg = P.OccluderPriors.from_bytes(sample.payload)
        except P.ProtocolError as exc:
            self.link._drop("malformed occluder priors", exc)
            return
        self.priors = tuple(GaussianPrior(np.array(m, float), np.array(c, float)) for m, c in zip(msg.means, msg.covs))
