"""The lab node service: per camera, frames -> scan-line -> Measurement, served over zenoh.

One :class:`Node` serves one or more cameras, each in its own thread with its own source,
background model and ring buffer, so cameras never slow each other down (the paper's PCs
each served two cameras, processed independently). Per camera it (`labnode.serving`)

- publishes a :class:`~camnet.protocol.Measurement` on ``measurement_key`` every frame
  (``blind`` while its frames stay flat or dark, `labnode.blind`),
- holds a liveliness token on ``liveliness_key`` while the camera delivers frames
  (withdrawn while the source is failing or has ended, restored when it recovers),
- answers ``info_key`` with :class:`~camnet.protocol.NodeInfo`, ``clock_key`` with a
  :class:`~camnet.protocol.ClockReply` on the node's clock, and ``query_key`` with the latest
  measurement or the one nearest the requested timestamp from a ring of the last ``ring_size``.

With the lab's keys (`NodeConfig.keys`) each camera opens its own zenoh session with its own
identity (the certificate's common name is the camera id), so the access control lets it speak
for itself only. Without keys one session serves every camera. Endpoints beyond loopback need
keys or `insecure` (`camnet.network.check_exposure`).

Malformed queries get an error reply, are logged (rate-limited) and counted; they never
reach the camera loop. Use it in-process (``with Node(config) as node: ...``) or through
``labnode run``.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import zenoh

from camnet import protocol as P
from camnet.errors import PermanentError, UserError
from camnet.network import NetworkSettings, check_exposure, endpoint_host, session_config
from labnode._version import __version__
from labnode.blind import BlindDetector
from labnode.config import CameraSpec, NodeConfig, load_node_config
from labnode.drift import DriftDetector
from labnode.images import ImageError, read_image
from labnode.mlog import MeasurementLogWriter
from labnode.scanline import CameraProcessor, ScanlineConfig, ScanResult, reaches_bottom, sample_rows
from labnode.serving import CameraEndpoint, MeasurementRing, RateLimitedLog
from labnode.sources import ResilientSource, SourceStatus, open_source

log = logging.getLogger(__name__)

__all__ = ["CameraSpec", "CameraStats", "CameraWorker", "MeasurementRing", "Node", "NodeConfig", "load_node_config",
           "CameraSettingsError", "SourceOpenError"]


class CameraSettingsError(PermanentError, ValueError):
    """A camera's settings that can never work (the camera stops; the node exits 2 if all do)."""


class SourceOpenError(PermanentError):
    """Cameras whose sources could not be opened at start-up (a device that is not there, a video
    file missing or undecodable): the node announces nothing and refuses to start, in one line."""


def named_failure(camera_id: str, uri: str, exc: BaseException) -> str:
    """`camera ID: <the source>: why`, the source named once (a source's own message often names it)."""
    reason = str(exc) or type(exc).__name__
    target = uri.partition(":")[2].partition("?")[0]
    named = uri in reason or (target and target in reason)
    return f"camera {camera_id}: {reason}" if named else f"camera {camera_id}: {uri}: {reason}"


@dataclass
class CameraStats:
    frames: int = 0
    published: int = 0
    seen: int = 0
    blind_frames: int = 0  # frames published with blind = true
    queries: int = 0
    info_queries: int = 0
    clock_queries: int = 0
    malformed_queries: int = 0
    refused_queries: int = 0  # past the endpoint's query budget (a query storm): not answered
    frame_errors: int = 0  # frames that could not be processed or published (logged, rate-limited)
    process_time_s: float = 0.0  # total scan-line time

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def check_frame_fits(scan: ScanlineConfig, height: int) -> None:
    """A region of interest that selects no row of the camera's frames is a configuration error."""
    if scan.roi_rows is not None and scan.roi_rows[0] >= height:
        raise CameraSettingsError(f"scanline.roi_rows {list(scan.roi_rows)} lies below the camera's "
                                  f"{height}-row frames: the camera could never see")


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
            try:
                background = read_image(spec.background_image)
            except ImageError as exc:
                raise CameraSettingsError(f"camera {spec.camera_id}: background {spec.background_image} {exc}") \
                    from None
        self.processor = CameraProcessor(spec.scanline, background)
        self.blind = BlindDetector()
        self.drift: DriftDetector | None = None  # the bump watch, when the camera has a view reference
        if spec.reference:
            try:
                self.drift = DriftDetector(spec.camera_id, spec.reference)
            except UserError as exc:
                raise CameraSettingsError(f"camera {spec.camera_id}: {exc}") from None
        self.source = ResilientSource(
            lambda: open_source(spec.source, **spec.source_options),
            name=f"camera {spec.camera_id} ({spec.source})",
            backoff_s=node.config.backoff_s, backoff_max_s=node.config.backoff_max_s,
            on_state=self._on_source_state,
        )
        self.endpoint = CameraEndpoint(self.room, spec.camera_id, self.ring, self.info, self.stats)
        self.mlog: MeasurementLogWriter | None = None
        if node.config.log_measurements:
            self.mlog = MeasurementLogWriter(node.config.log_measurements, spec.camera_id)
        self._frame_error_log = RateLimitedLog(log)
        self._thread = threading.Thread(target=self._run, name=f"camera-{spec.camera_id}", daemon=True)
        self.done = threading.Event()
        self.config_error: str | None = None  # why the camera stopped on its settings, if it did

    def declare(self, session) -> None:
        self.endpoint.declare(session)

    def open_source(self) -> str | None:
        """Open the camera's source before anything is announced; why it cannot be opened, or None."""
        try:
            self.source.open()
        except Exception as exc:  # noqa: BLE001 - SourceError, a PermanentError, a driver's own error
            return named_failure(self.spec.camera_id, self.spec.source, exc)
        return None

    def _on_source_state(self, state: str, status: SourceStatus) -> None:
        if state == "running":
            self.endpoint.set_alive(not self.node.stopping)
            if self.mlog is not None and (info := self.info()) is not None:
                self.mlog.write(info.to_bytes())
        elif state in ("failed", "ended", "stopped"):
            self.endpoint.set_alive(False)
        if state == "failed":
            log.warning("camera %s: source failed (%d so far): %s", self.spec.camera_id, status.failures,
                        status.last_error)
        elif state == "running" and status.failures:
            log.info("camera %s: source recovered after %d failure(s)", self.spec.camera_id, status.failures)

    # --- the camera loop
    def start(self) -> None:
        self._thread.start()
        if self.drift is not None:
            self.drift.start()

    def _run(self) -> None:
        try:
            checked = False
            while not self.node.stopping:
                frame = self.source.read()
                if frame is None:
                    break
                if not checked:
                    check_frame_fits(self.spec.scanline, frame.image.shape[0])
                    checked = True
                self._frame(frame)
        except PermanentError as exc:  # settings the source or the frames refuse (a pixel format, the ROI)
            self.config_error = str(exc)
            log.error("camera %s: stopped: %s", self.spec.camera_id, exc)
        except Exception:  # a bug must not hang the node silently
            log.exception("camera %s: worker stopped by an unexpected error", self.spec.camera_id)
        finally:
            self.endpoint.set_alive(False)
            self.done.set()
            if self.source.status.state == "ended":
                log.info("camera %s: source ended after %d frames", self.spec.camera_id, self.stats.frames)

    def _frame(self, frame) -> None:
        try:
            t0 = time.perf_counter()
            result = self.processor.process(frame.image, frame.index, frame.timestamp)
            was_blind = self.blind.blind
            blind = self.blind.update(sample_rows(frame.image, self.spec.scanline), frame.timestamp)
            if self.drift is not None:
                self.drift.offer(frame.image)
            self.stats.process_time_s += time.perf_counter() - t0
            if blind != was_blind:
                self._log_blind(blind)
            self._publish(result, blind)
        except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the camera
            self.stats.frame_errors += 1
            self._frame_error_log("camera %s: frame %d dropped: %s: %s", self.spec.camera_id,
                                  frame.index, type(exc).__name__, exc)

    def _log_blind(self, blind: bool) -> None:
        b = self.blind.last
        if blind:
            log.warning("camera %s: BLIND: its frames have stayed flat or dark for %.0f s (mean %.1f, spread %.1f "
                        "grey levels): a lens cap, a covered lens or no light? Its measurements say blind until "
                        "it sees again", self.spec.camera_id, self.blind.after_s, b.mean, b.std)
        else:
            log.info("camera %s: sees again (mean %.1f, spread %.1f grey levels)", self.spec.camera_id, b.mean, b.std)

    def _publish(self, r: ScanResult, blind: bool) -> None:
        m = P.Measurement(
            room=self.room, camera_id=self.spec.camera_id, frame_index=r.frame_index, timestamp=r.timestamp,
            seen=r.seen, center_col=r.center_col, width_px=r.width_px, image_width=r.image_width,
            occluder_runs=r.occluder_runs, node_version=__version__, blind=blind, center_row=r.center_row,
            runs=None if r.runs is None else tuple(P.ForegroundRun(*run) for run in r.runs),
        )
        payload = m.to_bytes()
        self.stats.frames += 1
        self.stats.seen += int(r.seen)
        self.stats.blind_frames += int(blind)
        self.endpoint.publish(m.timestamp, payload)
        if self.mlog is not None:
            self.mlog.write(payload)

    def info(self) -> P.NodeInfo | None:
        size = self.source.size
        if not size or size[0] < 1:
            return None
        return P.NodeInfo(
            room=self.room, camera_id=self.spec.camera_id, resolution=tuple(size), source=self.spec.source,
            fps=float(self.source.fps or 0.0), version=__version__, hostname=socket.gethostname(),
            scanline=_jsonable(self.spec.scanline.to_dict()),
            foot_rows=reaches_bottom(self.spec.scanline, int(size[1])),
            **view_change(self.drift),
        )

    def stop(self) -> None:
        self.endpoint.stopping = True
        self.source.stop()
        if self.drift is not None:
            self.drift.stop()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)
        self.source.close()

    def undeclare(self) -> None:
        self.endpoint.undeclare()
        if self.mlog is not None:
            self.mlog.close()


def view_change(drift: DriftDetector | None) -> dict[str, float]:
    """NodeInfo's view-change fields: the latest estimate of the bump watch, none without one."""
    turn = None if drift is None else drift.turn()
    if turn is None:
        return {}
    return {"pan_change_deg": round(turn.pan_deg, 3), "tilt_change_deg": round(turn.tilt_deg, 3)}


def _jsonable(d: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def shifted_listen(listen: tuple[str, ...], offset: int) -> tuple[str, ...]:
    """The listen endpoints with their port moved by `offset` (camera i of a node with keys listens
    on port + i: each camera's session is its own identity, and two sessions cannot share a port)."""
    if offset == 0:
        return listen
    out = []
    for endpoint in listen:
        proto, host = endpoint_host(endpoint)
        rest = endpoint.split("/", 1)[1].split("#", 1)[0].split("?", 1)[0]
        port = rest.rpartition(":")[2]
        if not port.isdigit():
            raise P.ProtocolError(f"endpoint {endpoint!r} has no port")
        h = f"[{host}]" if ":" in host else host
        out.append(f"{proto}/{h}:{int(port) + offset}")
    return tuple(out)


class Node:
    """A lab node serving ``config.cameras``; ``start()``/``stop()`` or use as a context manager.

    Pass ``session`` to share an existing zenoh session (in-process tests); otherwise the node
    opens its own from ``config`` (peer mode, explicit endpoints; one per camera with keys) and
    closes them on ``stop()``. ``start()`` opens every camera's source first and raises
    `SourceOpenError` (having announced nothing) for those that cannot be opened, then
    `camnet.network.NetworkError` for an exposed link without keys, `camnet.keys.KeysError` for a
    camera without a usable identity.
    """

    def __init__(self, config: NodeConfig, session=None):
        self.config = config
        self._session = session
        self._own_session = session is None
        self._sessions: list = []
        self.stopping = False
        self.workers: dict[str, CameraWorker] = {}
        self._started = False
        self.insecure_warning: str | None = None

    @property
    def session(self):
        return self._session

    @property
    def network(self) -> NetworkSettings:
        c = self.config
        return NetworkSettings(c.connect, c.listen, c.multicast_scouting, c.keys, c.insecure,
                               mode="client" if c.client else "peer", words=c.network_words)

    def check_identities(self) -> None:
        """Every camera has a valid identity in the keys folder, of the room this node serves."""
        for spec in self.config.cameras:
            self.check_identity(self.config.keys, self.config.room, spec.camera_id)

    @staticmethod
    def check_identity(keys, room: str, camera_id: str) -> None:
        """`camera_id` has a valid camera identity in `keys`, a camera of `room` in the lab's
        lab.json (one room or several: `camnet.access.read_lab_rooms`); KeysError in one line."""
        from camnet.access import read_lab_rooms  # cryptography (70 ms), these two: only a node with keys
        from camnet.keys import LAB_FILE, KeysError, load_identity

        lab = read_lab_rooms(keys)
        rooms = [m.room for m in lab.rooms]
        if room not in rooms:
            raise KeysError(f"are the keys of room(s) {', '.join(repr(r) for r in rooms)}, but this node serves room "
                            f"{room!r}", source=str(keys))
        ident = load_identity(keys, camera_id)
        home = lab.home_of(camera_id)
        if ident.role != "camera" or home is None:
            raise KeysError(f"{camera_id!r} is not a camera of this lab (role {ident.role!r}): "
                            f"add it with `clusterhead keys add --camera {camera_id}`", source=str(ident.certificate))
        if home != room:
            raise KeysError(f"camera {camera_id!r} lives in room {home!r}, but this node serves it in room {room!r} "
                            "(a shared camera is served under its home room's keys)",
                            source=str(Path(keys) / LAB_FILE))

    def _session_plan(self) -> list[tuple[CameraWorker | None, Any, tuple[str, ...]]]:
        """The sessions to open, checked but not opened: (the camera it serves, or None for every
        camera; its zenoh config; the listen endpoints to log). An exposed link, a bad endpoint or an
        unusable identity is refused here, before any source is opened."""
        settings = self.network
        self.insecure_warning = check_exposure(settings)
        if settings.keys is None:
            return [(None, session_config(settings, ""), ())]
        self.check_identities()
        plan = []
        for i, w in enumerate(self.workers.values()):
            own = replace(settings, listen=shifted_listen(settings.listen, i))
            plan.append((w, session_config(own, w.spec.camera_id), own.listen if i else ()))
        return plan

    def _open_sessions(self, plan) -> None:
        if self.insecure_warning:
            log.warning("%s", self.insecure_warning)
        for worker, conf, listen in plan:
            if listen:
                log.info("camera %s listens on %s", worker.spec.camera_id, ", ".join(listen))
            session = zenoh.open(conf)
            self._sessions.append(session)
            for w in self.workers.values() if worker is None else (worker,):
                w.declare(session)
        self._session = self._sessions[0]

    def start(self) -> "Node":
        if self._started:
            return self
        self.workers = {c.camera_id: CameraWorker(self, c) for c in self.config.cameras}
        try:
            plan = self._session_plan() if self._own_session else None
            self._open_sources()
            if plan is not None:
                self._open_sessions(plan)
            else:
                for w in self.workers.values():
                    w.declare(self._session)
        except BaseException:
            self._close_sessions()
            for w in self.workers.values():
                w.source.close()
            raise
        for w in self.workers.values():
            w.source.log_opened()  # said now that the node serves it (a refused start prints its one line only)
            w.start()
        self._started = True
        log.info("node serving %s in room %r%s", ", ".join(self.workers), self.config.room,
                 " (one TLS identity per camera)" if self.config.keys and self._own_session else "")
        return self

    def _open_sources(self) -> None:
        """Every camera's source open, or SourceOpenError naming each that is not (before any session,
        token or queryable exists: a node that cannot serve a camera it was given says so, and nothing else)."""
        failures = [why for w in self.workers.values() if (why := w.open_source())]
        if failures:
            raise SourceOpenError("; ".join(failures))

    def wait(self, timeout: float | None = None) -> bool:
        """Block until every camera's source has ended (or ``timeout``); True if all ended."""
        deadline = None if timeout is None else time.monotonic() + timeout
        for w in self.workers.values():
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not w.done.wait(remaining):
                return False
        return True

    def _close_sessions(self) -> None:
        if not self._own_session:
            return
        for s in self._sessions:
            try:
                s.close()
            except Exception:  # noqa: BLE001 - closing twice
                pass
        self._sessions = []
        self._session = None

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
        self._close_sessions()
        log.info("node stopped")

    def refused(self) -> dict[str, str]:
        """Cameras that stopped on their settings: camera id -> why."""
        return {cam: w.config_error for cam, w in self.workers.items() if w.config_error}

    def stats(self) -> dict[str, dict[str, Any]]:
        out = {}
        for cam, w in self.workers.items():
            d = w.stats.as_dict()
            st = w.source.status
            d.update(source_state=st.state, source_failures=st.failures, source_reopens=st.reopens,
                     last_error=st.last_error, blind=w.blind.blind)
            out[cam] = d
        return out

    def __enter__(self) -> "Node":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
