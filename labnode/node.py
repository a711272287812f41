"""The lab node service: per camera, frames -> scan-line -> Measurement, served over zenoh.

One :class:`Node` serves one or more cameras, each in its own thread with its own source,
background model and ring buffer, so cameras never slow each other down (the paper's PCs
each served two cameras, processed independently). Per camera it

- publishes a :class:`~camnet.protocol.Measurement` on ``measurement_key`` every frame,
- holds a liveliness token on ``liveliness_key`` while the camera delivers frames
  (withdrawn while the source is failing or has ended, restored when it recovers),
- answers ``info_key`` with :class:`~camnet.protocol.NodeInfo`, and
- answers ``query_key`` with the latest measurement, or the one nearest the requested
  timestamp from a ring buffer of the last ``ring_size`` frames.

Malformed queries get an error reply, are logged (rate-limited) and counted; they never
reach the camera loop. Use it in-process (``with Node(config) as node: ...``) or through
``labnode run``.
"""

from __future__ import annotations

import bisect
import logging
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2

from labnode._version import __version__
from camnet import protocol as P
from camnet.network import zenoh_config
from labnode.config import CameraSpec, NodeConfig, load_node_config
from labnode.scanline import CameraProcessor, ScanResult
from labnode.sources import ResilientSource, SourceStatus, open_source

log = logging.getLogger(__name__)

__all__ = ["CameraSpec", "CameraStats", "CameraWorker", "MeasurementRing", "Node", "NodeConfig", "load_node_config"]


@dataclass
class CameraStats:
    frames: int = 0
    published: int = 0
    seen: int = 0
    queries: int = 0
    info_queries: int = 0
    malformed_queries: int = 0
    frame_errors: int = 0  # frames that could not be processed or published (logged, rate-limited)
    process_time_s: float = 0.0  # total scan-line time

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class MeasurementRing:
    """The last N measurements of one camera, for "latest" and "nearest to t" lookups (thread-safe)."""

    def __init__(self, size: int):
        self._items: deque[P.Measurement] = deque(maxlen=size)
        self._lock = threading.Lock()

    def append(self, m: P.Measurement) -> None:
        with self._lock:
            if self._items and m.timestamp < self._items[-1].timestamp:
                self._items.clear()  # clock stepped back: the old entries no longer sort
            self._items.append(m)

    def latest(self) -> P.Measurement | None:
        with self._lock:
            return self._items[-1] if self._items else None

    def nearest(self, timestamp: float) -> P.Measurement | None:
        with self._lock:
            if not self._items:
                return None
            stamps = [m.timestamp for m in self._items]
            i = bisect.bisect_left(stamps, timestamp)
            candidates = [j for j in (i - 1, i) if 0 <= j < len(stamps)]
            best = min(candidates, key=lambda j: abs(stamps[j] - timestamp))
            return self._items[best]

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


class _RateLimitedLog:
    """Log the 1st, 10th, 100th, ... occurrence: a flood of bad queries must not flood the log."""

    def __init__(self):
        self.count = 0

    def __call__(self, msg: str, *args) -> None:
        self.count += 1
        n = self.count
        if n & (n - 1) == 0 or n % 1000 == 0:  # powers of two, then every 1000th
            log.warning(msg + " (%d so far)", *args, n)


class CameraWorker:
    """Source -> scan-line -> publish for one camera, in its own thread."""

    def __init__(self, node: "Node", spec: CameraSpec):
        self.node = node
        self.spec = spec
        self.room = node.config.room
        self.stats = CameraStats()
        self.ring = MeasurementRing(node.config.ring_size)
        background = None
        if spec.background_image:
            background = cv2.imread(spec.background_image, cv2.IMREAD_COLOR)
            if background is None:
                raise ValueError(f"cannot read background image {spec.background_image}")
        self.processor = CameraProcessor(spec.scanline, background)
        self.source = ResilientSource(
            lambda: open_source(spec.source, **spec.source_options),
            name=f"camera {spec.camera_id} ({spec.source})",
            backoff_s=node.config.backoff_s, backoff_max_s=node.config.backoff_max_s,
            on_state=self._on_source_state,
        )
        self._token = None
        self._token_lock = threading.Lock()
        self._bad_query_log = _RateLimitedLog()
        self._frame_error_log = _RateLimitedLog()
        self._thread = threading.Thread(target=self._run, name=f"camera-{spec.camera_id}", daemon=True)
        self._publisher = None
        self._queryables: list = []
        self.done = threading.Event()
        self.config_error: str | None = None  # why the source refused its settings, if it did

    # --- zenoh declarations
    def declare(self, session) -> None:
        import zenoh

        room, cam = self.room, self.spec.camera_id
        self._session = session
        self._publisher = session.declare_publisher(
            P.measurement_key(room, cam), congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        self._queryables = [
            session.declare_queryable(P.query_key(room, cam), self._on_measurement_query),
            session.declare_queryable(P.info_key(room, cam), self._on_info_query),
        ]

    def _set_alive(self, alive: bool) -> None:
        with self._token_lock:
            if alive and self._token is None and not self.node.stopping:
                self._token = self._session.liveliness().declare_token(P.liveliness_key(self.room, self.spec.camera_id))
            elif not alive and self._token is not None:
                self._token.undeclare()
                self._token = None

    def _on_source_state(self, state: str, status: SourceStatus) -> None:
        if state == "running":
            self._set_alive(True)
        elif state in ("failed", "ended", "stopped"):
            self._set_alive(False)
        if state == "failed":
            log.warning("camera %s: source failed (%d so far): %s", self.spec.camera_id, status.failures,
                        status.last_error)
        elif state == "running" and status.failures:
            log.info("camera %s: source recovered after %d failure(s)", self.spec.camera_id, status.failures)

    # --- the camera loop
    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self.node.stopping:
                frame = self.source.read()
                if frame is None:
                    break
                try:
                    t0 = time.perf_counter()
                    result = self.processor.process(frame.image, frame.index, frame.timestamp)
                    self.stats.process_time_s += time.perf_counter() - t0
                    self._publish(result)
                except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the camera
                    self.stats.frame_errors += 1
                    self._frame_error_log("camera %s: frame %d dropped: %s: %s", self.spec.camera_id,
                                          frame.index, type(exc).__name__, exc)
        except ValueError as exc:  # the source refused its settings (e.g. a pixel format the camera lacks)
            self.config_error = str(exc)
            log.error("camera %s: stopped: %s", self.spec.camera_id, exc)
        except Exception:  # a bug must not hang the node silently
            log.exception("camera %s: worker stopped by an unexpected error", self.spec.camera_id)
        finally:
            self._set_alive(False)
            self.done.set()
            if self.source.status.state == "ended":
                log.info("camera %s: source ended after %d frames", self.spec.camera_id, self.stats.frames)

    def _publish(self, r: ScanResult) -> None:
        m = P.Measurement(
            room=self.room, camera_id=self.spec.camera_id, frame_index=r.frame_index, timestamp=r.timestamp,
            seen=r.seen, center_col=r.center_col, width_px=r.width_px, image_width=r.image_width,
            occluder_runs=r.occluder_runs, node_version=__version__,
        )
        self.ring.append(m)
        self.stats.frames += 1
        self.stats.seen += int(r.seen)
        try:
            self._publisher.put(m.to_bytes())
            self.stats.published += 1
        except Exception as exc:  # noqa: BLE001 - session closing under us
            if not self.node.stopping:
                log.warning("camera %s: publish failed: %s", self.spec.camera_id, exc)

    # --- queryables (zenoh threads)
    @staticmethod
    def _reply(query, key: str, payload: bytes) -> None:
        try:
            query.reply(key, payload)
        except Exception as exc:  # noqa: BLE001 - querier gone
            log.debug("reply failed: %s", exc)

    def _reply_error(self, query, code: str, message: str) -> None:
        try:
            query.reply_err(P.ErrorReply(code=code, message=message).to_bytes())
        except Exception as exc:  # noqa: BLE001 - querier gone
            log.debug("reply_err failed: %s", exc)

    def _on_measurement_query(self, query) -> None:
        self.stats.queries += 1
        try:
            req = P.parse_request(query.payload, query.parameters)
        except P.ProtocolError as exc:
            self.stats.malformed_queries += 1
            self._bad_query_log("camera %s: dropped malformed measurement query: %s", self.spec.camera_id, exc)
            self._reply_error(query, "bad_request", str(exc))
            return
        m = self.ring.latest() if req.timestamp is None else self.ring.nearest(req.timestamp)
        if m is None:
            self._reply_error(query, "no_frame", f"camera {self.spec.camera_id} has no measurement yet")
            return
        if req.timestamp is not None and req.max_dt is not None and abs(m.timestamp - req.timestamp) > req.max_dt:
            self._reply_error(query, "too_far",
                              f"nearest frame is {m.timestamp - req.timestamp:+.3f} s from the request")
            return
        self._reply(query, P.query_key(self.room, self.spec.camera_id), m.to_bytes())

    def info(self) -> P.NodeInfo | None:
        size = self.source.size
        if not size or size[0] < 1:
            return None
        return P.NodeInfo(
            room=self.room, camera_id=self.spec.camera_id, resolution=tuple(size), source=self.spec.source,
            fps=float(self.source.fps or 0.0), version=__version__, hostname=socket.gethostname(),
            scanline=_jsonable(self.spec.scanline.to_dict()),
        )

    def _on_info_query(self, query) -> None:
        self.stats.info_queries += 1
        payload = query.payload
        if payload is not None and payload.to_bytes().strip():
            self.stats.malformed_queries += 1
            self._bad_query_log("camera %s: dropped info query with an unexpected payload", self.spec.camera_id)
            self._reply_error(query, "bad_request", "info queries take no payload")
            return
        info = self.info()
        if info is None:
            self._reply_error(query, "no_frame", f"camera {self.spec.camera_id} has not opened its source yet")
            return
        self._reply(query, P.info_key(self.room, self.spec.camera_id), info.to_bytes())

    def stop(self) -> None:
        self.source.stop()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)
        self.source.close()

    def undeclare(self) -> None:
        self._set_alive(False)
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:  # noqa: BLE001 - session already closed
                pass
        if self._publisher is not None:
            try:
                self._publisher.undeclare()
            except Exception:  # noqa: BLE001
                pass


def _jsonable(d: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


class Node:
    """A lab node serving ``config.cameras``; ``start()``/``stop()`` or use as a context manager.

    Pass ``session`` to share an existing zenoh session (in-process tests); otherwise the node
    opens one from ``config`` (peer mode, explicit endpoints) and closes it on ``stop()``.
    """

    def __init__(self, config: NodeConfig, session=None):
        self.config = config
        self._session = session
        self._own_session = session is None
        self.stopping = False
        self.workers: dict[str, CameraWorker] = {}
        self._started = False

    @property
    def session(self):
        return self._session

    def start(self) -> "Node":
        if self._started:
            return self
        import zenoh

        self.workers = {c.camera_id: CameraWorker(self, c) for c in self.config.cameras}
        if self._session is None:
            conf = zenoh_config(list(self.config.connect), list(self.config.listen), self.config.multicast_scouting)
            self._session = zenoh.open(conf)
        for w in self.workers.values():
            w.declare(self._session)
        for w in self.workers.values():
            w.start()
        self._started = True
        log.info("node serving %s in room %r", ", ".join(self.workers), self.config.room)
        return self

    def wait(self, timeout: float | None = None) -> bool:
        """Block until every camera's source has ended (or ``timeout``); True if all ended."""
        deadline = None if timeout is None else time.monotonic() + timeout
        for w in self.workers.values():
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not w.done.wait(remaining):
                return False
        return True

    def stop(self) -> None:
        if not self._started or self.stopping:
            return
        self.stopping = True
        for w in self.workers.values():
            w.stop()
        for w in self.workers.values():
            w.join(timeout=5.0)
        for w in self.workers.values():
            w.undeclare()
        if self._own_session and self._session is not None:
            self._session.close()
            self._session = None
        log.info("node stopped")

    def stats(self) -> dict[str, dict[str, Any]]:
        out = {}
        for cam, w in self.workers.items():
            d = w.stats.as_dict()
            st = w.source.status
            d.update(source_state=st.state, source_failures=st.failures, source_reopens=st.reopens,
                     last_error=st.last_error)
            out[cam] = d
        return out

    def __enter__(self) -> "Node":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
