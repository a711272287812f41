"""A raw zenoh peer that plays one camera's node (liveliness, measurements, info, clock) on 127.0.0.1,
with the faults a test asks for: a skewed clock, silence, blindness, oversized answers."""

from __future__ import annotations

import time
from dataclasses import dataclass

from camnet import protocol as P
from camnet.network import zenoh_config


@dataclass
class Behaviour:
    skew: float = 0.0  # s the node's clock is ahead of time.time()
    silent: bool = False  # never answers measurement queries (a frozen node)
    blind: bool = False
    seen: bool = True
    oversized: bool = False  # answers with a measurement over the protocol's cap
    hostname: str = "pc-fake"
    clock: bool = True  # answers the clock exchange
    view: tuple[float, float] | None = None  # (pan, tilt) degrees its NodeInfo says the camera turned; None: not said


class FakeNode:
    """One camera's node on its own zenoh session; `requests` holds the request timestamps it got."""

    def __init__(self, room: str, camera_id: str, connect: str, behaviour: Behaviour | None = None,
                 center_col: float = 320.0, token: bool = True):
        import zenoh

        self.room, self.camera_id = room, camera_id
        self.b = behaviour or Behaviour()
        self.center_col = center_col
        self.requests: list[float | None] = []
        self.frame = 0
        self.session = zenoh.open(zenoh_config(connect=[connect]))
        s = self.session
        self.handles = [s.declare_queryable(P.query_key(room, camera_id), self._on_query),
                        s.declare_queryable(P.info_key(room, camera_id), self._on_info),
                        s.declare_queryable(P.clock_key(room, camera_id), self._on_clock)]
        if token:
            self.handles.append(s.liveliness().declare_token(P.liveliness_key(room, camera_id)))

    def now(self) -> float:
        return time.time() + self.b.skew

    def measurement(self) -> P.Measurement:
        self.frame += 1
        seen = self.b.seen and not self.b.blind
        return P.Measurement(room=self.room, camera_id=self.camera_id, frame_index=self.frame,
                             timestamp=self.now() - 0.005, seen=seen, center_col=self.center_col if seen else None,
                             width_px=8.0 if seen else 0.0, image_width=640, blind=self.b.blind)

    def _on_query(self, query) -> None:
        if self.b.silent:
            return
        try:
            req = P.parse_request(query.payload, query.parameters)
            self.requests.append(req.timestamp)
        except P.ProtocolError:
            self.requests.append(None)
        payload = self.measurement().to_bytes()
        if self.b.oversized:
            payload = payload[:-1] + b"," + b'"pad":"' + b"x" * (P.MAX_MEASUREMENT_BYTES + 10) + b'"}'
        query.reply(P.query_key(self.room, self.camera_id), payload)

    def _on_info(self, query) -> None:
        info = P.NodeInfo(room=self.room, camera_id=self.camera_id, resolution=(640, 480), source="fake:",
                          fps=15.0, version="test", hostname=self.b.hostname,
                          pan_change_deg=None if self.b.view is None else self.b.view[0],
                          tilt_change_deg=None if self.b.view is None else self.b.view[1])
        query.reply(P.info_key(self.room, self.camera_id), info.to_bytes())

    def _on_clock(self, query) -> None:
        if not self.b.clock:
            return
        t1 = self.now()
        query.reply(P.clock_key(self.room, self.camera_id), P.ClockReply(t1, self.now()).to_bytes())

    def close(self) -> None:
        for h in self.handles:
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self.session.close()
