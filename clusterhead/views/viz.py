"""Rerun streaming of the cluster head: the room map, the priors, the selection, the estimate, the errors.

Entity layout (all lengths in the scene's units):

    map/room/walls, map/room/static_occluders   static room map
    map/room/cameras             every camera: a small grey marker with its id (static)
    map/room/selected            FOV cones of the cameras asked at this tick, and only those
    map/room/selected/cameras    bright markers on the asked cameras
    map/room/selected/seen       the asked cameras that saw the target (green rings)
    map/room/target_prior        2σ ellipse of the tick's target prior
    map/room/occluder_priors     2σ ellipses of the moving-occluder priors
    map/room/occluders           drawn (virtual or tracked) moving occluders, when known
    map/room/estimate[/cov]      the estimate and its 2σ covariance ellipse
    map/room/truth               ground truth, when known
    error/...                    time series (scene units), each its own fixed colour and name
                                 (clusterhead.views.palette.SERIES)
    visibility                   bar chart: per-camera probability of seeing the target (scene order)
    log                          the events (text log) at the tick's time: a change of selection,
                                 nodes appearing/lost, the head's warnings and errors
    summary                      a replay's result table (markdown)

`map/room` carries a transform flipping Y, because Rerun's 2-D views draw +Y downward and the
scene's floor plan has +Y up (so the map looks like the scene file's drawing). A blueprint sent at
set-up lays these out: the map on the left, errors, visibility and log on the right.

Sinks: `save:FILE.rrd` (written beside it and renamed onto it when the run closes), `serve` (gRPC
server, port from `serve:PORT`) or `connect[:URL]` (a running viewer). Nothing here spawns a viewer.
Rerun's usage analytics are switched off (`analytics_off`, Rerun's own `rerun analytics disable`)
before any recording or `rerun` command of ours runs.
"""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Sequence
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from camnet.errors import UserError
from camnet.scene import Camera, GaussianPrior, Scene
from clusterhead.views.palette import CAMERA_LABEL, series_style
from clusterhead.views.rrdfile import finish_saved

APPLICATION_ID = "camnet"
ELLIPSE_SIGMAS = 2.0

WALL = (170, 170, 170)
STATIC = (90, 90, 110)
CAMERA = CAMERA_LABEL  # a faint marker, its label readable on the viewer's dark theme
SELECTED = (255, 200, 0)
SEEN = (120, 255, 120)
TARGET_PRIOR = (60, 200, 60)
OCCLUDER_PRIOR = (240, 140, 40)
OCCLUDER = (200, 80, 40)
ESTIMATE = (60, 140, 255)
TRUTH = (40, 230, 40)


class SinkError(UserError):
    """A Rerun sink that is not save:FILE.rrd, serve[:PORT] or connect[:URL] (the command names its flag)."""


@dataclass(frozen=True)
class SinkSpec:
    kind: str  # "save" | "serve" | "connect"
    target: str | None = None  # file, port or URL


SERVE_PORT = 9876  # Rerun's gRPC port when serve: names none
SERVE_HOST = "127.0.0.1"  # serve: listens on loopback only (Rerun's gRPC has no authentication, no encryption)


def serve_loopback(rec: rr.RecordingStream, port: int | None, blueprint) -> str:
    """Serve `rec` over Rerun's gRPC on 127.0.0.1 (`RecordingStream.serve_grpc` binds every
    interface, with no authentication); returns the URL a viewer connects to."""
    sink = rr.GrpcServerSink(bind_ip=SERVE_HOST, port=int(port) if port else SERVE_PORT)
    rec.set_sinks(sink, default_blueprint=blueprint)
    return sink.uri


def open_sink(rec: rr.RecordingStream, sink: SinkSpec, blueprint) -> tuple[str | None, Path | None]:
    """Start `rec` on `sink` with its blueprint: (the URL viewers connect to when served, the
    `.partial` file being written when saved; `close` renames it onto the target)."""
    if sink.kind == "save":
        target = Path(sink.target)
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_name(f".{target.name}.partial")
        rec.save(str(partial), default_blueprint=blueprint)
        return None, partial
    if sink.kind == "serve":
        return serve_loopback(rec, sink.target, blueprint), None
    rec.connect_grpc(sink.target, default_blueprint=blueprint)
    return None, None


def sink_exposure(spec: SinkSpec, insecure: bool = False) -> str | None:
    """A `connect:URL` to another machine sends the recording unencrypted and unauthenticated:
    SinkError unless `insecure` (then the warning to log). None when the sink stays on this machine."""
    from camnet.network import is_loopback  # imports zenoh: only for a connect: sink

    if spec.kind != "connect" or not spec.target:
        return None
    host = urlsplit(spec.target).hostname or ""
    if is_loopback(host):
        return None
    what = f"connect:{spec.target} sends the recording to {host} unencrypted and unauthenticated"
    if not insecure:
        raise SinkError(f"{what}: view it through an SSH tunnel (ssh -L {SERVE_PORT}:127.0.0.1:{SERVE_PORT} {host}, "
                        f"then connect:rerun+http://127.0.0.1:{SERVE_PORT}/proxy), or give --insecure to accept that")
    return f"{what} (--insecure)"


def parse_sink(text: str) -> SinkSpec:
    """`save:FILE.rrd`, `serve[:PORT]` or `connect[:URL]`; anything else is a SinkError."""
    kind, _, rest = text.partition(":")
    if kind == "save":
        if not rest:
            raise SinkError("save needs a file: save:FILE.rrd")
        return SinkSpec("save", rest)
    if kind == "serve":
        if rest and not rest.isdigit():
            raise SinkError(f"serve takes a port number, got {rest!r}")
        return SinkSpec("serve", rest or None)
    if kind == "connect":
        return SinkSpec("connect", rest or None)
    raise SinkError(f"unknown sink {text!r} (expected save:FILE.rrd, serve[:PORT] or connect[:URL])")


def ellipse(prior: GaussianPrior, sigmas: float = ELLIPSE_SIGMAS, n: int = 72) -> np.ndarray:
    """Closed polyline of the `sigmas`-σ contour of a 2-D Gaussian."""
    w, v = np.linalg.eigh(0.5 * (np.asarray(prior.cov) + np.asarray(prior.cov).T))
    t = np.linspace(0.0, 2 * math.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1) * (sigmas * np.sqrt(np.maximum(w, 0.0)))
    return np.asarray(prior.mean) + circle @ v.T


def fov_cone(camera: Camera, reach: float) -> np.ndarray:
    c = np.asarray(camera.position, float)
    left = camera.theta + camera.fov / 2
    right = camera.theta - camera.fov / 2
    arc = np.linspace(right, left, 12)
    pts = c + reach * np.stack([np.cos(arc), np.sin(arc)], axis=1)
    return np.vstack([c, pts, c])


def disc(center: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    t = np.linspace(0.0, 2 * math.pi, n)
    return np.asarray(center) + radius * np.stack([np.cos(t), np.sin(t)], axis=1)


def _reach(scene: Scene) -> float:
    span = np.ptp(scene.room.boundary, axis=0)
    return float(0.45 * np.hypot(*span))


def blueprint(scene: Scene) -> rrb.Blueprint:
    """The layout a new user sees: the room on the left, errors / visibility / log on the right."""
    lo = scene.room.boundary.min(axis=0)
    hi = scene.room.boundary.max(axis=0)
    pad = 0.06 * float(np.max(hi - lo))
    bounds = rrb.VisualBounds2D(x_range=[lo[0] - pad, hi[0] + pad], y_range=[-hi[1] - pad, -lo[1] + pad])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/map", name="Room (floor plan)", visual_bounds=bounds),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/error", name=f"Localization error ({scene.units})"),
                rrb.BarChartView(origin="/visibility", name="P(camera sees target)"),
                rrb.Tabs(rrb.TextLogView(origin="/log", name="Events"),
                         rrb.TextDocumentView(origin="/summary", name="Summary")),
                row_shares=[3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


class RoomViz:
    """One Rerun recording of one cluster-head run.

    Events (`log_event`, a change of the asked cameras, and the warnings the `clusterhead` and
    `camnet` loggers emit while the view is open) land on `log` at the last tick set, from any
    thread, so a replayed `.rrd` shows them where they happened."""

    FORWARDED_LOGGERS = ("clusterhead", "camnet")

    def __init__(self, scene: Scene, sink: SinkSpec | str, *, recording_id: str | None = None,
                 application_id: str = APPLICATION_ID, layout: rrb.Blueprint | None = None,
                 forward_warnings: bool = True):
        analytics_off()
        self.scene = scene
        self.sink = parse_sink(sink) if isinstance(sink, str) else sink
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        bp = layout if layout is not None else blueprint(scene)
        # url: where viewers connect (serve); _partial: the file being written, renamed onto the target by close()
        self.url, self._partial = open_sink(self.rec, self.sink, bp)
        self.rec.send_blueprint(bp)
        self._cameras = {c.id: c for c in scene.cameras}
        self._reach = _reach(scene)
        self._styled: set[str] = set()  # the series whose name and colour are logged
        self._asked: tuple[str, ...] | None = None  # the last selection, to log its changes only
        self._now: dict[str, int | float] = {}  # the last tick's times, for events from other threads
        self._last_event: tuple[int | float | None, str] | None = None  # its tick and text: said once
        self._log_room()
        self._handler = _EventHandler(self) if forward_warnings else None
        for name in self.FORWARDED_LOGGERS if self._handler else ():
            logging.getLogger(name).addHandler(self._handler)

    # ------------------------------------------------------------------ static map

    def _log_room(self) -> None:
        rec, scene = self.rec, self.scene
        rec.log("map/room", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        walls = np.vstack([scene.room.boundary, scene.room.boundary[:1]])
        rec.log("map/room/walls", rr.LineStrips2D([walls], colors=[WALL], radii=[0.8], draw_order=1.0), static=True)
        if scene.static_occluders:
            rec.log("map/room/static_occluders", rr.LineStrips2D(
                [np.vstack([o.polygon, o.polygon[:1]]) for o in scene.static_occluders], colors=[STATIC],
                radii=[1.5], draw_order=2.0), static=True)
        pos = np.array([c.position for c in scene.cameras])
        rec.log("map/room/cameras", rr.Points2D(pos, labels=list(scene.camera_ids), colors=[CAMERA], radii=[1.5],
                                               show_labels=True, draw_order=5.0), static=True)
        # Static data hides the temporal data of its entity: the room's line has an entity of its own.
        rec.log("log/room", rr.TextLog(f"room {scene.room.name}: {len(scene.cameras)} cameras, "
                                       f"{len(scene.static_occluders)} static occluders, units {scene.units}",
                                       level="INFO"), static=True)

    # ------------------------------------------------------------------ per tick

    def set_time(self, tick: int, timestamp: float | None = None, **sequences: int) -> None:
        self.rec.set_time("tick", sequence=int(tick))
        now: dict[str, int | float] = {"tick": int(tick)}
        if timestamp is not None:
            self.rec.set_time("time", timestamp=float(timestamp))
            now["time"] = float(timestamp)
        for name, value in sequences.items():
            self.rec.set_time(name, sequence=int(value))
            now[name] = int(value)
        self._now = now

    def log_priors(self, target: GaussianPrior, occluders: Sequence[GaussianPrior]) -> None:
        self.rec.log("map/room/target_prior", rr.LineStrips2D([ellipse(target)], colors=[TARGET_PRIOR], radii=[0.6],
                                                             labels=["target prior 2σ"], draw_order=3.0))
        self.rec.log("map/room/occluder_priors", rr.LineStrips2D([ellipse(p) for p in occluders] or [],
                                                                colors=[OCCLUDER_PRIOR], radii=[0.4], draw_order=3.0))

    def log_selection(self, camera_ids: Sequence[str], visibility: Mapping[str, float] | None = None,
                      label: str = "", seen: Sequence[str] | None = None) -> None:
        """The asked cameras' FOV cones and markers (the others stay faint markers), and, given
        `seen`, rings on those that saw the target; `visibility` maps camera id -> P(sees target)
        for the bar chart. A selection unlike the last one is also an event."""
        idx = self._cameras
        asked = [c for c in camera_ids if c in idx]
        self.rec.log("map/room/selected", rr.LineStrips2D([fov_cone(idx[c], self._reach) for c in asked],
                                                         colors=[SELECTED], radii=[0.9], draw_order=4.0,
                                                         labels=[label] * len(asked) if label else None))
        self.rec.log("map/room/selected/cameras", rr.Points2D([idx[c].position for c in asked] or np.zeros((0, 2)),
                                                             colors=[SELECTED], radii=[3.0], draw_order=4.2))
        if seen is not None:
            self.rec.log("map/room/selected/seen", rr.Points2D(
                [idx[c].position for c in seen if c in idx] or np.zeros((0, 2)), colors=[SEEN], radii=[4.5],
                draw_order=4.1))
        if visibility is not None:
            self.rec.log("visibility", rr.BarChart([float(visibility.get(c, 0.0)) for c in self.scene.camera_ids]))
        if tuple(asked) != self._asked:
            self._asked = tuple(asked)
            self.log_event(f"asked {', '.join(asked) or 'no camera'}" + (f" ({label})" if label else ""))

    def log_occluders(self, centers: np.ndarray | None, diameter: float) -> None:
        strips = [disc(c, diameter / 2) for c in (centers if centers is not None else [])]
        self.rec.log("map/room/occluders", rr.LineStrips2D(strips, colors=[OCCLUDER], radii=[0.7], draw_order=3.5))

    def log_estimate(self, mean: np.ndarray, cov: np.ndarray, method: str = "") -> None:
        self.rec.log("map/room/estimate", rr.Points2D([mean], colors=[ESTIMATE], radii=[2.5], draw_order=6.0,
                                                     labels=[method] if method else None))
        cov_ellipse = ellipse(GaussianPrior(np.asarray(mean), np.asarray(cov)))
        self.rec.log("map/room/estimate/cov", rr.LineStrips2D([cov_ellipse], colors=[ESTIMATE], radii=[0.5],
                                                             draw_order=6.0))

    def log_truth(self, position: np.ndarray | None) -> None:
        if position is None:
            return
        self.rec.log("map/room/truth", rr.Points2D([position], colors=[TRUTH], radii=[2.0], labels=["truth"],
                                                  draw_order=7.0))

    def log_errors(self, predicted_mse: float | None, actual_error: float | None) -> None:
        if predicted_mse is not None and math.isfinite(predicted_mse):
            self.log_series("error/predicted_rmse", math.sqrt(max(predicted_mse, 0.0)))
        if actual_error is not None and math.isfinite(actual_error):
            self.log_series("error/actual", float(actual_error))

    def style_series(self, path: str, name: str, colour: Sequence[int], points: bool = False) -> None:
        """Name and colour the series at `path` (static: once, before its first value)."""
        self._styled.add(path)
        style = (rr.SeriesPoints(colors=[colour], names=[name], marker_sizes=[2.0]) if points
                 else rr.SeriesLines(colors=[colour], names=[name], widths=[1.5]))
        self.rec.log(path, style, static=True)

    def log_series(self, path: str, value: float, name: str | None = None,
                   colour: Sequence[int] | None = None) -> None:
        """One value of the series at `path`. Its first value also names and colours it: `name` and
        `colour` when given, else its fixed style (clusterhead.views.palette.series_style)."""
        if path not in self._styled:
            style = series_style(path)
            self.style_series(path, name or style.name, colour or style.colour, style.points)
        self.rec.log(path, rr.Scalars([float(value)]))

    def log_event(self, text: str, level: str = "INFO") -> None:
        """An event on `log`, at the last tick's time (whichever thread calls). The same event said
        twice in one tick (the head's warning "node cam03 lost (its liveliness token is gone)", then
        its node event "node cam03 lost") is logged once."""
        tick, last = self._now.get("tick"), self._last_event
        self._last_event = (tick, text)
        if last is not None and last[0] == tick and (text.startswith(last[1]) or last[1].startswith(text)):
            return
        for name, value in self._now.items():
            if name == "time":
                self.rec.set_time(name, timestamp=value)
            else:
                self.rec.set_time(name, sequence=value)
        self.rec.log("log", rr.TextLog(text, level=level))

    def log_document(self, path: str, markdown: str) -> None:
        self.rec.log(path, rr.TextDocument(markdown, media_type="text/markdown"), static=True)

    def close(self) -> None:
        """Flush and close the sink; a saved recording appears at its path only now, complete
        (atomic, like every file a user keeps); a disk that filled meanwhile is one error line
        (`clusterhead.views.rrdfile`)."""
        if self._handler is not None:
            for name in self.FORWARDED_LOGGERS:
                logging.getLogger(name).removeHandler(self._handler)
            self._handler = None
        partial, self._partial = self._partial, None
        finish_saved(self.rec, partial, Path(self.sink.target) if partial is not None else None)


class _EventHandler(logging.Handler):
    """The head's warnings and errors (its `logging` records) as events of the view."""

    LEVELS = {logging.WARNING: "WARN", logging.ERROR: "ERROR", logging.CRITICAL: "CRITICAL"}

    def __init__(self, view: RoomViz):
        super().__init__(level=logging.WARNING)
        self.view = view

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = self.LEVELS.get(record.levelno, "ERROR" if record.levelno > logging.ERROR else "WARN")
            self.view.log_event(record.getMessage(), level=level)
        except Exception:  # noqa: BLE001 - a view must never break the head's logging
            self.handleError(record)


class FanOut:
    """Several views fed the same calls of the live loop (`clusterhead run --rerun SINK --lab-view
    SINK`: the room's own view and the lab-level one, `clusterhead.views.labview.LabView`)."""

    url = None  # each view's own URL is named by whoever made it

    def __init__(self, *views):
        self.views = views

    def set_time(self, tick: int, timestamp: float | None = None) -> None:
        for v in self.views:
            v.set_time(tick, timestamp)

    def log_priors(self, target: GaussianPrior, occluders: Sequence[GaussianPrior]) -> None:
        for v in self.views:
            v.log_priors(target, occluders)

    def log_selection(self, camera_ids: Sequence[str], visibility: Mapping[str, float] | None = None,
                      label: str = "", seen: Sequence[str] | None = None) -> None:
        for v in self.views:
            v.log_selection(camera_ids, visibility, label=label, seen=seen)

    def log_estimate(self, mean: np.ndarray, cov: np.ndarray, method: str = "") -> None:
        for v in self.views:
            v.log_estimate(mean, cov, method)

    def log_errors(self, predicted_mse: float | None, actual_error: float | None) -> None:
        for v in self.views:
            v.log_errors(predicted_mse, actual_error)

    def log_series(self, path: str, value: float) -> None:
        for v in self.views:
            v.log_series(path, value)

    def log_event(self, text: str, level: str = "INFO") -> None:
        for v in self.views:
            v.log_event(text, level=level)

    def close(self) -> None:
        """Close every view (each saved file completed), even when one of them fails."""
        errors = []
        for v in self.views:
            try:
                v.close()
            except Exception as exc:  # noqa: BLE001 - the others must still be closed
                errors.append(exc)
        if errors:
            raise errors[0]


def rerun_cli() -> str:
    """The `rerun` command of this environment (the rerun-sdk package installs it)."""
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


@lru_cache(maxsize=1)
def analytics_off() -> bool:
    """Switch Rerun's usage analytics off, once per process. Rerun reads the switch from its
    config file, not from the environment, so this runs `rerun analytics disable` (idempotent)."""
    try:
        proc = subprocess.run([rerun_cli(), "analytics", "disable"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0


def verify_rrd(path: str | Path, rerun_exe: str | None = None) -> tuple[bool, str]:
    """Run `rerun rrd verify FILE`; (ok, output)."""
    analytics_off()
    proc = subprocess.run([rerun_exe or rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
    return proc.returncode == 0, (proc.stdout + proc.stderr).strip()
