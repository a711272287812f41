"""The lab-level Rerun view: every room's estimates on one floor plan, when several heads log to
one viewer (or to files merged later).

Each head streams to the same recording (the recording id is derived from the lab's name, so
heads on different PCs agree without talking to each other) under its own room:

    lab                          the floor plan's Y flip (Rerun draws +Y downward; the scene's +Y is up)
    lab/<room>                   the room's place on the floor: a translation (scene units)
    lab/<room>/walls, cameras    the room's static map (every camera a small marker with its id)
    lab/<room>/selected[/seen]   the FOV cones of the cameras asked at this tick, only those (and
                                 rings on those that saw the target)
    lab/<room>/estimate[/cov]    the room's estimate and its 2σ ellipse
    lab/<room>/target_prior      the tick's target prior
    lab/<room>/occluder_priors   the tick's moving-occluder priors
    lab_log/<room>               the room's events (nodes lost / appeared)

A room's scene keeps its own coordinates; `offset` places it on the floor (e.g. room B's origin
is 300 inches east of room A's). The blueprint shows the floor plan over all the rooms it is told
of (without any, the viewer fits whatever the heads logged), and the events below it.
`clusterhead.views.viz.RoomViz` stays the per-room view of one head. `LabView` takes the live loop's
calls (`clusterhead.live.loop`: the view a `clusterhead run --lab-view SINK` head passes as `viz=`);
the error and clock series belong to the per-room view and are not drawn on the floor plan.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from camnet.scene import GaussianPrior, Scene
from clusterhead.views.rrdfile import finish_saved
from clusterhead.views.viz import (APPLICATION_ID, CAMERA, ESTIMATE, OCCLUDER_PRIOR, SEEN, SELECTED, TARGET_PRIOR,
                             WALL, SinkSpec, analytics_off, ellipse, fov_cone, open_sink, parse_sink)

ROOT = "lab"
LOG_ROOT = "lab_log"


def lab_recording_id(lab: str) -> str:
    """The recording id every head of lab `lab` streams to (the same on every PC, so they merge)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"camnet:lab:{lab}"))


@dataclass(frozen=True)
class RoomPlacement:
    """Where a room's scene coordinates sit on the lab's floor plan (scene units)."""

    scene: Scene
    offset: tuple[float, float] = (0.0, 0.0)

    @property
    def name(self) -> str:
        return self.scene.room.name

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = np.asarray(self.scene.room.boundary, float) + np.asarray(self.offset, float)
        return b.min(axis=0), b.max(axis=0)


def lab_blueprint(rooms: Sequence[RoomPlacement]) -> rrb.Blueprint:
    """The floor plan over every room given (all of them, if every head is told of the others;
    else the viewer's own bounds), the events below it."""
    view: dict = {"origin": f"/{ROOT}", "name": "Lab (floor plan)"}
    if rooms:
        lo = np.min([r.bounds()[0] for r in rooms], axis=0)
        hi = np.max([r.bounds()[1] for r in rooms], axis=0)
        pad = 0.05 * float(np.max(hi - lo))
        view["visual_bounds"] = rrb.VisualBounds2D(x_range=[lo[0] - pad, hi[0] + pad],
                                                   y_range=[-hi[1] - pad, -lo[1] + pad])
    return rrb.Blueprint(rrb.Vertical(rrb.Spatial2DView(**view), rrb.TextLogView(origin=f"/{LOG_ROOT}", name="Events"),
                                      row_shares=[4, 1]),
                         rrb.TimePanel(state="collapsed"), collapse_panels=False)


class LabView:
    """One head's part of the lab-level recording: its room under `lab/<room>`."""

    def __init__(self, placement: RoomPlacement, sink: SinkSpec | str, *, lab: str = "lab",
                 rooms: Sequence[RoomPlacement] = ()):
        analytics_off()
        self.placement = placement
        self.room = placement.name
        self.path = f"{ROOT}/{self.room}"
        self.sink = parse_sink(sink) if isinstance(sink, str) else sink
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=lab_recording_id(lab))
        self._closed = False
        self._now: tuple[int, float | None] | None = None  # the last tick and its timestamp, for events
        self._cameras = {c.id: c for c in placement.scene.cameras}
        self._reach = 0.45 * float(np.hypot(*np.ptp(placement.scene.room.boundary, axis=0)))
        self.url, self._partial = open_sink(self.rec, self.sink, lab_blueprint(rooms))  # url: serve's, for viewers
        self._log_room()

    def _log_room(self) -> None:
        scene, rec = self.placement.scene, self.rec
        rec.log(ROOT, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        rec.log(self.path, rr.Transform3D(translation=[*map(float, self.placement.offset), 0.0]), static=True)
        walls = np.vstack([scene.room.boundary, scene.room.boundary[:1]])
        rec.log(f"{self.path}/walls", rr.LineStrips2D([walls], colors=[WALL], radii=[0.8], labels=[self.room],
                                                      show_labels=True), static=True)
        pos = np.array([c.position for c in scene.cameras])
        rec.log(f"{self.path}/cameras", rr.Points2D(pos, labels=list(scene.camera_ids), colors=[CAMERA], radii=[1.5],
                                                    show_labels=True), static=True)

    def set_time(self, tick: int, timestamp: float | None = None) -> None:
        """`tick`: this head's tick counter; `timestamp` (s, time.time()) lines the rooms up."""
        self.rec.set_time(f"tick_{self.room}", sequence=int(tick))
        if timestamp is not None:
            self.rec.set_time("time", timestamp=float(timestamp))
        self._now = (int(tick), timestamp)

    def log_selection(self, camera_ids: Sequence[str], visibility: Mapping[str, float] | None = None,
                      label: str = "", seen: Sequence[str] | None = None) -> None:
        """The asked cameras' cones (and, given `seen`, rings on those that saw the target);
        `visibility` and `label` are the per-room view's (accepted, not drawn here)."""
        idx = self._cameras
        self.rec.log(f"{self.path}/selected", rr.LineStrips2D(
            [fov_cone(idx[c], self._reach) for c in camera_ids if c in idx], colors=[SELECTED], radii=[0.9]))
        if seen is not None:
            self.rec.log(f"{self.path}/selected/seen", rr.Points2D(
                [idx[c].position for c in seen if c in idx] or np.zeros((0, 2)), colors=[SEEN], radii=[4.5]))

    def log_prior(self, prior: GaussianPrior) -> None:
        self.rec.log(f"{self.path}/target_prior", rr.LineStrips2D([ellipse(prior)], colors=[TARGET_PRIOR], radii=[0.6]))

    def log_priors(self, target: GaussianPrior, occluders: Sequence[GaussianPrior]) -> None:
        """The tick's target prior and moving-occluder priors (2σ ellipses)."""
        self.log_prior(target)
        self.rec.log(f"{self.path}/occluder_priors", rr.LineStrips2D([ellipse(p) for p in occluders],
                                                                     colors=[OCCLUDER_PRIOR], radii=[0.4]))

    def log_errors(self, predicted_mse: float | None, actual_error: float | None) -> None:
        """Not on the floor plan: the per-room view (`--rerun`) plots the errors."""

    def log_series(self, path: str, value: float) -> None:
        """Not on the floor plan: the per-room view (`--rerun`) plots the series."""

    def log_estimate(self, mean: np.ndarray, cov: np.ndarray, method: str = "") -> None:
        """The room's estimate (scene units, the room's own coordinates); `method` is not drawn."""
        self.rec.log(f"{self.path}/estimate", rr.Points2D([mean], colors=[ESTIMATE], radii=[2.5], labels=[self.room]))
        self.rec.log(f"{self.path}/estimate/cov", rr.LineStrips2D(
            [ellipse(GaussianPrior(np.asarray(mean, float), np.asarray(cov, float)))], colors=[ESTIMATE], radii=[0.5]))

    def log_event(self, text: str, level: str = "INFO") -> None:
        """The room's event at its last tick's time, whichever thread calls (Rerun's time is per thread)."""
        if self._now is not None:
            self.rec.set_time(f"tick_{self.room}", sequence=self._now[0])
            if self._now[1] is not None:
                self.rec.set_time("time", timestamp=float(self._now[1]))
        self.rec.log(f"{LOG_ROOT}/{self.room}", rr.TextLog(f"{self.room}: {text}", level=level))

    def close(self) -> None:
        """Flush and close; a saved recording appears at its path only now, complete."""
        if self._closed:
            return
        self._closed = True
        partial, self._partial = self._partial, None
        finish_saved(self.rec, partial, Path(self.sink.target) if partial is not None else None)
