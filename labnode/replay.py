"""Serving measurement logs again (`labnode replay-measurements`): what a live node published,
published once more with its original timing, for any number of cameras in one process, and
answered exactly as the node answered (`labnode.serving`): the same liveliness tokens, the same
``query`` / ``info`` / ``clock`` queryables, the same payload bytes and error codes. No frame is
read and nothing is decoded, so 128 cameras x 30 fps cost a few per cent of a core.

Timestamps. A log's timestamps are from the past, and a head asks for the frame nearest *its*
clock. By default every timestamp is shifted by one constant, a whole number of seconds (so the
shift is exact in floating point and every other bit of the payload stays as logged), chosen so
that the first logged frame plays in 0.5-1.5 s and each frame's timestamp is the wall-clock time
it is published at (at speed 1). ``shift`` gives that constant explicitly (several processes
replaying one run give the same shift and stay in step); ``keep_timestamps`` publishes the logged
bytes untouched, starting now. Nothing is ever re-stamped per message.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, replace
from typing import Sequence

from camnet import protocol as P
from camnet.fields import number_problem, shown
from labnode.mlog import CameraLog
from labnode.serving import CameraEndpoint, MeasurementRing

log = logging.getLogger("labnode.replay")

LEAD_S = 0.5  # s between start and the first frame (declarations propagate)
LATE_S = 0.5  # s: a frame this overdue is skipped, not burst out (the process was starved)
EARLY_S = 0.0005  # s: a frame due this soon is published now (one wake-up serves a batch)


class ReplayError(ValueError):
    """Replay settings that cannot work (the command names the flag)."""


@dataclass(frozen=True)
class ReplaySettings:
    speed: float = 1.0  # 2 = twice as fast as logged
    shift: int | None = None  # s added to every timestamp; None = chosen so the run happens now
    keep_timestamps: bool = False  # publish the logged bytes untouched
    loop: bool = False  # start again after the end (the shift grows by whole seconds each time)
    ring_size: int = 64  # measurements kept per camera for queries
    room: str | None = None  # serve under this room instead of the logged one

    def __post_init__(self):
        for name, bounds in (("speed", {"above": 0, "maximum": 1000}),
                             ("ring_size", {"integer": True, "minimum": 1, "maximum": 100_000})):
            if reason := number_problem(getattr(self, name), **bounds):
                raise ReplayError(f"{name} {reason}, got {shown(getattr(self, name))}")
        if self.shift is not None and self.keep_timestamps:
            raise ReplayError("give a shift or keep the timestamps, not both")
        if self.room is not None:
            P.validate_name(self.room, "room")


def splice_timestamp(payload: bytes, timestamp: float) -> bytes:
    """`payload` (a Measurement as `to_bytes` writes it) with its timestamp replaced; every other
    byte kept. The timestamp is written as json.dumps writes a float, so the result is what
    `to_bytes` of the shifted measurement gives."""
    key = b'"timestamp":'
    start = payload.index(key) + len(key)
    end = payload.index(b",", start)
    return payload[:start] + repr(float(timestamp)).encode() + payload[end:]


@dataclass
class _Camera:
    log: CameraLog
    endpoint: CameraEndpoint
    last: int  # index of its last measurement in the merged timeline


class Replay:
    """Plays `logs` (one per camera); ``start()``, ``wait()``, ``stop()``. `session` is the zenoh
    session every camera declares on, or a function camera id -> session (one identity each)."""

    def __init__(self, logs: Sequence[CameraLog], settings: ReplaySettings, session):
        ids = [(lg.room, lg.camera_id) for lg in logs]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise ReplayError(f"camera {dup[1]!r} of room {dup[0]!r} is given twice")
        self.settings = settings
        self.session = session
        self.cameras: list[_Camera] = []
        for lg in logs:
            room = settings.room or lg.room
            info = lg.info if lg.info is None or room == lg.room else replace(lg.info, room=room)
            ep = CameraEndpoint(room, lg.camera_id, MeasurementRing(settings.ring_size), lambda i=info: i)
            self.cameras.append(_Camera(lg, ep, 0))
        # the merged timeline: (logged timestamp, camera, index in its log), in time order
        self.timeline = sorted((m.timestamp, c, i) for c, cam in enumerate(self.cameras)
                               for i, m in enumerate(cam.log.measurements))
        for n, (_, c, _) in enumerate(self.timeline):
            self.cameras[c].last = n
        self.t_first = self.timeline[0][0]
        self.span = self.timeline[-1][0] - self.t_first
        self.published = 0
        self.late = 0  # frames skipped because they were overdue
        self.loops = 0
        self._stop = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self.shift = 0.0

    # --- timing
    def _origin(self, wall0: float) -> tuple[float, float]:
        """(shift s, wall time the first logged frame plays at)."""
        s = self.settings
        if s.keep_timestamps:
            return 0.0, wall0 + LEAD_S
        shift = float(s.shift) if s.shift is not None else float(math.ceil(wall0 + LEAD_S - self.t_first))
        origin = self.t_first + shift
        if origin + self.span / s.speed < wall0 and not s.loop:
            raise ReplayError(f"with a shift of {shift:.0f} s the run ended {wall0 - origin - self.span:.0f} s ago")
        return shift, origin

    def _payload(self, cam: _Camera, i: int, shift: float) -> tuple[float, bytes]:
        m, raw = cam.log.measurements[i], cam.log.payloads[i]
        ts = m.timestamp + shift
        if self.settings.room and self.settings.room != m.room:
            return ts, replace(m, room=self.settings.room, timestamp=ts).to_bytes()
        return ts, raw if shift == 0.0 else splice_timestamp(raw, ts)

    # --- lifecycle
    def start(self) -> "Replay":
        for cam in self.cameras:
            cam.endpoint.declare(self.session(cam.log.camera_id) if callable(self.session) else self.session)
        wall0, mono0 = time.time(), time.monotonic()
        self.shift, origin = self._origin(wall0)
        self._mono_origin = mono0 + (origin - wall0)
        log.info("replaying %d camera(s), %d measurements over %.1f s at %gx; timestamps shifted by %+.0f s%s",
                 len(self.cameras), len(self.timeline), self.span, self.settings.speed, self.shift,
                 " (kept as logged)" if self.settings.keep_timestamps else "")
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._play_once()
                if not self.settings.loop or self._stop.is_set():
                    break
                step = self.loop_step()  # whole seconds: the next pass's shift stays exact
                self.shift += step
                self._mono_origin += step / self.settings.speed
                self.loops += 1
        except Exception:  # a bug must not hang the process silently
            log.exception("replay stopped by an unexpected error")
        finally:
            for cam in self.cameras:
                cam.endpoint.set_alive(False)
            self._done.set()

    def loop_step(self) -> int:
        """Whole seconds from one pass to the next: each camera's first frame comes again one frame
        interval (its median) after its last, so a log of whole seconds loops without a pause."""
        need = 0.0
        for cam in self.cameras:
            ts = [m.timestamp for m in cam.log.measurements]
            gaps = sorted(b - a for a, b in zip(ts, ts[1:]))
            need = max(need, ts[-1] - ts[0] + (gaps[len(gaps) // 2] if gaps else 1.0))
        return max(1, math.ceil(need - 1e-6))

    def _play_once(self) -> None:
        speed, timeline, cams = self.settings.speed, self.timeline, self.cameras
        for n, (t, c, i) in enumerate(timeline):
            due = self._mono_origin + (t - self.t_first) / speed
            now = time.monotonic()
            if due > now + EARLY_S and self._stop.wait(due - now):
                return
            if time.monotonic() - due > LATE_S:
                self.late += 1
                if self.late & (self.late - 1) == 0:
                    log.warning("replay is %.1f s behind: skipped %d overdue measurement(s) so far",
                                time.monotonic() - due, self.late)
                continue
            cam = cams[c]
            ts, payload = self._payload(cam, i, self.shift)
            cam.endpoint.set_alive(True)
            cam.endpoint.publish(ts, payload)
            self.published += 1
            if n == cam.last and not self.settings.loop:
                cam.endpoint.set_alive(False)  # its source ended, as the node withdraws the token then

    def wait(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        for cam in self.cameras:
            cam.endpoint.undeclare()

    def stats(self) -> dict[str, object]:
        return {"cameras": len(self.cameras), "measurements": len(self.timeline), "published": self.published,
                "late": self.late, "loops": self.loops, "shift_s": self.shift,
                "queries": sum(c.endpoint.stats.queries for c in self.cameras),
                "malformed_queries": sum(c.endpoint.stats.malformed_queries for c in self.cameras)}

