"""The Rerun view of `clusterhead track --rerun SINK`: everyone's tracks, frame by frame, on the
room's floor plan, and each track's error against the ground truth.

Entity layout (scene units), beside the room view's map (clusterhead.views.viz):

    map/room/tracks              each confirmed track of the frame: a dot labelled #id, in its
                                 colour (clusterhead.views.palette.track_colour: from the id only)
    map/room/tracks/cov          its 2σ covariance ellipse, same colour
    map/room/tracks/trails       its last `trail` positions (frames) as a line strip, same colour
    map/room/truth               the annotated people of the frame (the dataset's ground truth)
    map/room/selected[...]       with --cameras K: the cameras that reported this frame (FOV cones)
    error/track/<id>             the distance from track <id> to the person it matched (scene units)
    log                          events: tracks appearing and ending, the cameras asked

Timelines: `frame` (the dataset's frame numbers) and `tick` (the frame's index). The error of a
track is the distance to the annotated person it is matched to, with the scoring's matching (one
to one, Hungarian, within the scoring distance); an unmatched track has no error that frame.
`TrackLayer` draws the tracks on any `RoomViz` (a live head's view can take it as it is);
`TrackView` is the layer on a recording of its own, with its blueprint.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.optimize import linear_sum_assignment

from camnet.scene import GaussianPrior, Scene
from clusterhead.views.palette import track_colour
from clusterhead.views.viz import TRUTH, RoomViz, SinkSpec, ellipse

if TYPE_CHECKING:
    from clusterhead.offline.track import TrackedFrame

TRAIL_FRAMES = 20  # a trail's length, in reported frames


def match_errors(means: np.ndarray, truth: np.ndarray, gate: float) -> dict[int, float]:
    """Track index -> distance to the person it is matched to (one to one, minimum total distance,
    pairs within `gate` only)."""
    if len(means) == 0 or len(truth) == 0:
        return {}
    d = np.hypot(means[:, None, 0] - truth[None, :, 0], means[:, None, 1] - truth[None, :, 1])
    rows, cols = linear_sum_assignment(np.where(d <= gate, d, 1e12))
    return {int(i): float(d[i, j]) for i, j in zip(rows, cols) if d[i, j] <= gate}


def track_blueprint(scene: Scene) -> rrb.Blueprint:
    """The floor plan with the tracks on the left; the tracks' errors and the events on the right."""
    lo, hi = scene.room.boundary.min(axis=0), scene.room.boundary.max(axis=0)
    pad = 0.06 * float(np.max(hi - lo))
    bounds = rrb.VisualBounds2D(x_range=[lo[0] - pad, hi[0] + pad], y_range=[-hi[1] - pad, -lo[1] + pad])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/map", name="Tracks (floor plan)", visual_bounds=bounds),
            rrb.Vertical(rrb.TimeSeriesView(origin="/error", name=f"Track error vs ground truth ({scene.units})"),
                         rrb.TextLogView(origin="/log", name="Events"), row_shares=[3, 2]),
            column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed"), collapse_panels=False)


class TrackLayer:
    """Everyone's tracks drawn on a room view (`RoomViz`): the part of `TrackView` a live head's
    view can reuse (its `log` per tick, after the view's `set_time`)."""

    def __init__(self, room: RoomViz, *, gate: float, trail: int = TRAIL_FRAMES):
        self.room, self.gate, self.trail = room, float(gate), int(trail)
        self._trails: dict[int, deque] = {}
        self._last_seen: dict[int, int] = {}  # id -> the index of the last frame it was reported in
        self._live: set[int] = set()

    def log(self, index: int, ids: Sequence[int], means: np.ndarray, covs: np.ndarray,
            truth: np.ndarray | None = None) -> None:
        """Frame (or tick) `index`'s tracks: ids, (T, 2) means and (T, 2, 2) covariances, scene
        units; `truth` (P, 2) the people's true positions, when known (then each matched track's error)."""
        rec, means = self.room.rec, np.asarray(means, float).reshape(-1, 2)
        colours = [track_colour(i) for i in ids]
        rec.log("map/room/tracks", rr.Points2D(means, colors=colours, radii=[2.5], labels=[f"#{i}" for i in ids],
                                               show_labels=True, draw_order=6.0))
        rec.log("map/room/tracks/cov", rr.LineStrips2D(
            [ellipse(GaussianPrior(m, c)) for m, c in zip(means, np.asarray(covs, float))], colors=colours,
            radii=[0.5], draw_order=5.5))
        self._log_trails(index, ids, means)
        if truth is not None:
            truth = np.asarray(truth, float).reshape(-1, 2)
            rec.log("map/room/truth", rr.Points2D(truth, colors=[TRUTH], radii=[1.2], draw_order=5.8))
            for i, err in match_errors(means, truth, self.gate).items():
                self.room.log_series(f"error/track/{ids[i]}", err, name=f"track {ids[i]}", colour=colours[i])
        self._log_births_and_ends(ids)

    def _log_trails(self, index: int, ids: Sequence[int], means: np.ndarray) -> None:
        for i, m in zip(ids, means):
            self._trails.setdefault(i, deque(maxlen=self.trail)).append(tuple(map(float, m)))
            self._last_seen[i] = index
        for i in [i for i, seen in self._last_seen.items() if index - seen >= self.trail]:
            del self._trails[i], self._last_seen[i]
        shown = [(i, t) for i, t in sorted(self._trails.items()) if len(t) >= 2]
        self.room.rec.log("map/room/tracks/trails", rr.LineStrips2D(
            [np.array(t) for _, t in shown], colors=[track_colour(i) for i, _ in shown], radii=[0.6],
            draw_order=5.0))

    def _log_births_and_ends(self, ids: Sequence[int]) -> None:
        now = set(ids)
        born, ended = sorted(now - self._live), sorted(self._live - now)
        if born:
            self.room.log_event("new track " + ", ".join(f"#{i}" for i in born))
        if ended:
            self.room.log_event("not reported this frame: " + ", ".join(f"#{i}" for i in ended))
        self._live = now


class TrackView:
    """One recording of one `clusterhead track` run."""

    def __init__(self, scene: Scene, sink: SinkSpec | str, *, gate: float, trail: int = TRAIL_FRAMES):
        self.room = RoomViz(scene, sink, layout=track_blueprint(scene), forward_warnings=False)
        self.tracks = TrackLayer(self.room, gate=gate, trail=trail)

    @property
    def sink(self) -> SinkSpec:
        return self.room.sink

    def log_frame(self, f: TrackedFrame) -> None:
        """One frame (`clusterhead.offline.track.run_tracking`'s `on_frame`)."""
        self.room.set_time(f.index, None, frame=f.frame)
        if f.cameras is not None:
            self.room.log_selection(f.cameras)
        self.tracks.log(f.index, f.ids, f.means, f.covs, f.truth)

    def close(self) -> None:
        self.room.close()
