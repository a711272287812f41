"""`clusterhead track`: every person of a dataset tracked from runs, scored with py-motmetrics.

Per annotated frame: the runs a perfect foreground mask gives in each camera (the union of the
people's box column extents, clipped to the image, each run with its lowest box bottom as its foot
row, or none with `boxes-no-rows`), from all cameras or the K a selector chooses from the tracks'
predictions; the detector (clusterhead.core.people) finds the people, the tracker
(clusterhead.core.tracks) gives them ids. Scored within the dataset's annotated area (the bounding
box of its ground truth) at 50 cm: MODA, MODP, precision and recall of the detections (per-frame
matching), IDF1 and MOTA of the tracks.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from camnet.errors import UserError
from camnet.files import atomic_write_text
from camnet.scene import METRES_PER_UNIT, GaussianPrior, Scene
from clusterhead.core.crowd_coverage import find_probabilities, greedy_found, optimal_found
from clusterhead.core.crowd_selection import crowd_metrics, greedy_sum, optimal_sum, static_cameras
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig
from clusterhead.core.people import PeopleDetector
from clusterhead.core.tracks import Detection, MultiTracker

RUN_KINDS = ("boxes", "boxes-no-rows")
OBJECTIVES = ("found", "mse")  # what greedy and optimal choose by (clusterhead.core.crowd_coverage, crowd_selection)
MATCH_M = 0.5  # the scoring distance, metres
SELECTION_POINTS = 64  # the metric's prior quadrature per person: enough to rank cameras


@dataclass(frozen=True)
class TrackResult:
    """What `track --json` prints, and the tracks of every frame."""

    summary: dict
    frames: list[dict]  # {"frame": int, "tracks": [{"id", "x", "y"}]}


@dataclass(frozen=True)
class TrackedFrame:
    """One frame's outcome, for a view (`run_tracking`'s `on_frame`): scene units throughout."""

    frame: int  # the dataset's frame number
    index: int  # its index among the dataset's frames
    ids: tuple[int, ...]  # the confirmed tracks reported in this frame
    means: np.ndarray  # (T, 2)
    covs: np.ndarray  # (T, 2, 2)
    truth: np.ndarray  # (P, 2) the annotated people
    cameras: tuple[str, ...] | None  # the scene cameras that reported (None: all)


def box_runs(dataset, frame_index: int, with_rows: bool) -> dict[int, list]:
    """Dataset camera index -> its runs in that frame: the union of the boxes' column extents,
    clipped to the image, and each run's lowest box bottom (clipped to the last row)."""
    rows = dataset.rows_of(frame_index)
    out: dict[int, list] = {}
    for c, cam in enumerate(dataset.cameras):
        boxes = dataset.boxes[rows, c]
        boxes = boxes[np.isfinite(boxes[:, 0])]
        spans = sorted((max(0.0, float(b[0])), min(float(cam.width), float(b[2])), min(float(b[3]), cam.height - 1.0))
                       for b in boxes)
        runs: list[list[float]] = []
        for lo, hi, foot in spans:
            if lo >= hi:
                continue
            if runs and lo <= runs[-1][1]:
                runs[-1] = [runs[-1][0], max(runs[-1][1], hi), max(runs[-1][2], foot)]
            else:
                runs.append([lo, hi, foot])
        out[c] = [(a, b, f if with_rows else None) for a, b, f in runs]
    return out


class _Chooser:
    """Which cameras report in a frame: all, or K chosen by a selector from the tracks' predictions,
    by the expected number of people found (`found`) or the summed occlusion-aware MSE (`mse`)."""

    def __init__(self, scene: Scene, k: int | None, selector: str, objective: str = "found"):
        self.scene, self.k, self.selector, self.objective = scene, k, selector, objective
        self.all = tuple(range(len(scene.cameras)))
        if k is None:
            return
        self.room = RoomModel.from_scene(scene)
        self.config = MetricConfig("exact", SELECTION_POINTS)
        self.static = static_cameras(self.room, scene.target, k, self.config)
        self.diameter = 2.0 * scene.people.radius

    def choose(self, tracker: MultiTracker, detector: PeopleDetector, now: float) -> tuple[int, ...]:
        if self.k is None:
            return self.all
        predicted = tracker.predicted(now)
        if self.selector == "static" or not predicted:
            return self.static
        if self.objective == "found":
            q = find_probabilities(*detector.views(np.array([m for m, _ in predicted])))
            return (greedy_found if self.selector == "greedy" else optimal_found)(q, self.k)
        floor = np.eye(2) * self.scene.people.radius ** 2
        priors = [GaussianPrior(m.copy(), c + floor) for m, c in predicted]
        metrics = crowd_metrics(self.room, priors, self.diameter, self.config)
        pick = greedy_sum if self.selector == "greedy" else optimal_sum
        return pick(metrics, len(self.scene.cameras), self.k)


def run_tracking(dataset, scene: Scene, k: int | None, selector: str, runs_kind: str,
                 objective: str = "found", on_frame: Callable[[TrackedFrame], None] | None = None) -> TrackResult:
    """Track every person of `dataset` (its scene, or `scene`); see the module docstring.
    `on_frame` (a view) sees each frame's tracks, after the timing."""
    import motmetrics as mm  # 0.3 s: only this command needs it

    _check(dataset, scene, k)
    scene_of = scene.camera_index(dataset.camera_ids)  # dataset camera -> scene camera
    to_dataset = {s: d for d, s in enumerate(scene_of)}
    gt = dataset.positions
    area = (float(gt[:, 0].min()), float(gt[:, 0].max()), float(gt[:, 1].min()), float(gt[:, 1].max()))
    detector = PeopleDetector(scene, area=area)
    tracker = MultiTracker(scene.people)
    chooser = _Chooser(scene, k, selector, objective)
    fps = dataset.fps or 1.0
    match = MATCH_M / METRES_PER_UNIT[scene.units]
    det_acc, trk_acc = mm.MOTAccumulator(auto_id=True), mm.MOTAccumulator(auto_id=True)
    frames, cameras_used, elapsed = [], set(), 0.0
    for f in range(dataset.n_frames):
        truth = gt[dataset.rows_of(f)]
        ids = dataset.person[dataset.rows_of(f)].tolist()
        all_runs = box_runs(dataset, f, runs_kind == "boxes")
        t0 = time.perf_counter()
        now = float(dataset.frames[f]) / fps
        chosen = [c for c in chooser.choose(tracker, detector, now) if c in to_dataset]
        cameras_used.update(chosen)
        found = detector.detect({c: all_runs[to_dataset[c]] for c in chosen}, priors=tracker.predicted(now))
        tracks = tracker.step(now, [Detection(p.mean, p.cov) for p in found])
        elapsed += time.perf_counter() - t0
        hyp = np.array([p.mean for p in found]).reshape(-1, 2)
        fresh = [f * 100_000 + j for j in range(len(hyp))]  # detections carry no id from frame to frame
        det_acc.update(ids, fresh, _distances(truth, hyp, match))
        pos = np.array([t.position for t in tracks]).reshape(-1, 2)
        trk_acc.update(ids, [t.id for t in tracks], _distances(truth, pos, match))
        if on_frame is not None:
            on_frame(TrackedFrame(int(dataset.frames[f]), f, tuple(int(t.id) for t in tracks), pos,
                                  np.array([t.position_cov for t in tracks]).reshape(-1, 2, 2), truth,
                                  None if k is None else tuple(scene.cameras[c].id for c in chosen)))
        frames.append({"frame": int(dataset.frames[f]),
                       "tracks": [{"id": int(t.id), "x": float(t.position[0]), "y": float(t.position[1])}
                                  for t in tracks]})
    return TrackResult(_summary(mm, det_acc, trk_acc, scene, dataset.n_frames, k, selector, elapsed), frames)


def _distances(truth: np.ndarray, hyp: np.ndarray, match: float) -> np.ndarray:
    d = np.hypot(truth[:, None, 0] - hyp[None, :, 0], truth[:, None, 1] - hyp[None, :, 1])
    return np.where(d <= match, d, np.nan)


def _summary(mm, det_acc, trk_acc, scene: Scene, n_frames: int, k: int | None, selector: str,
             elapsed: float) -> dict:
    mh = mm.metrics.create()
    det = mh.compute(det_acc, metrics=["num_objects", "num_misses", "num_false_positives", "num_matches",
                                       "motp", "precision", "recall"], name="det")
    trk = mh.compute(trk_acc, metrics=["idf1", "mota"], name="trk")
    d = det.iloc[0]
    gt_n = max(int(d["num_objects"]), 1)
    cm = 100.0 * METRES_PER_UNIT[scene.units]
    return {"units": scene.units, "frames": n_frames, "cameras": "all" if k is None else k, "selector": selector,
            "MODA": 1.0 - (int(d["num_misses"]) + int(d["num_false_positives"])) / gt_n,
            "MODP_cm": _number(float(d["motp"]) * cm), "precision": _number(float(d["precision"])),
            "recall": _number(float(d["recall"])), "IDF1": _number(float(trk.iloc[0]["idf1"])),
            "MOTA": _number(float(trk.iloc[0]["mota"])), "ms_per_frame": 1000.0 * elapsed / max(n_frames, 1)}


def _number(v: float) -> float | None:
    """JSON has no NaN: an undefined score (no match at all) is null."""
    return None if not np.isfinite(v) else v


def _check(dataset, scene: Scene, k: int | None) -> None:
    if dataset.n_frames == 0 or dataset.n_rows == 0:
        raise UserError("the dataset has no annotated person in any frame: nothing to track", source=str(dataset.path))
    if k is not None and not 1 <= k <= len(scene.cameras):
        raise UserError(f"must be 'all' or 1 to {len(scene.cameras)} (the scene's cameras), got {k}",
                        source="--cameras")


def write_tracks(path: str | Path, frames: list[dict]) -> None:
    """TRACKS.jsonl: one line per frame, `{"frame", "tracks": [{"id", "x", "y"}]}`, atomically."""
    atomic_write_text(path, "".join(json.dumps(f, separators=(",", ":")) + "\n" for f in frames))
