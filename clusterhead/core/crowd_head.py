"""The live head with everyone in the room tracked (issue 20, items 4 and 5): one camera budget for
all the people, each the others' moving occluder. Pure: no zenoh, no clock, no I/O.

A `CrowdHead` is a `Head` (clusterhead.core.planning) that also keeps a multi-target tracker
(clusterhead.core.tracks) fed by the people detector (clusterhead.core.people) on the runs the
asked nodes return. Per tick:

- selection: while the tracker holds no confirmed person besides the colour-marked target, the
  tick is exactly the paper's single-target tick (`Head._select`, the scene's or another
  tracker's occluder priors): one person in the room changes nothing. Otherwise the k cameras
  minimize Σ over people of the occlusion-aware MSE (clusterhead.core.crowd_selection), the
  target's prior the single-target tracker's, every other person's its track's prediction, and
  each person's moving occluders the other people (docs/math.md, "One camera budget");
- fusion: the target's fix takes its paper path (its `center_col`, `Head.finish`) unchanged; then
  the runs of every answer go to the detector, the detection that is the target (the nearest to
  its fix, or to its prior when no camera saw the colour, within the `[people]` gate) is dropped,
  and the rest step the tracker;
- outputs: `tracks` (`TrackReport`), the target first with id `TARGET_TRACK_ID`, then every
  confirmed person (position predicted to the tick when missed, `cameras_seen` empty).

A crowd selection is kept while the alive set stays and the target's prior is within the head's
`reuse_kl` (nats, both ways) of the one it was made for: for CROWD_RESELECT_S whatever the others
do, then while the tracked ids stay and every other person is within a body radius of where it
was, at most `reselect_after` s; each tick fuses with its own target prior (`tick_prior`), as a
reused single-target selection does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Iterable, Mapping, Sequence

import numpy as np

from camnet import protocol as P
from camnet.scene import GaussianPrior, Scene
from clusterhead.core.crowd_greedy import greedy_sum_fast
from clusterhead.core.crowd_selection import summed_mse
from clusterhead.core.fusion import Fix
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.people import PeopleDetector, RunWithFoot
from clusterhead.core.planning import Head, HeadConfig, TickPlan, symmetric_kl
from clusterhead.core.selection import Selection
from clusterhead.core.tracks import CHI2_2D_99, Detection, MultiTracker

TARGET_TRACK_ID = 0
"""The colour-marked target's track id (the multi-target tracker numbers the others from 1)."""
CROWD_RESELECT_S = 0.2
"""s: a crowd selection is kept at least this long while the candidates stay (module docstring)."""
OTHER_METRIC = (16, 5, 3)
"""Quadrature points, coarse and pair lattice nodes of the other people's metrics (the target's uses
the head's settings): enough to rank cameras, at ~3 ms a person (docs/performance.md)."""


@dataclass(frozen=True)
class TrackReport:
    """One tracked person in a tick's output: floor position (scene units), covariance (units²), and
    the cameras whose answers placed it in this tick."""

    id: int
    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)
    cameras_seen: tuple[str, ...]

    def to_wire(self) -> P.TrackEstimate:
        c = 0.5 * (self.cov + self.cov.T)
        return P.TrackEstimate(self.id, (float(self.mean[0]), float(self.mean[1])),
                               ((float(c[0, 0]), float(c[0, 1])), (float(c[1, 0]), float(c[1, 1]))),
                               self.cameras_seen)


@dataclass(frozen=True)
class _CrowdChoice:
    """What a crowd selection was made for (its reuse test)."""

    plan: TickPlan
    ids: tuple[int, ...]
    priors: tuple[GaussianPrior, ...]  # the target's first


def scaled_runs(m: P.Measurement, calibrated_width: int) -> list[RunWithFoot]:
    """A measurement's runs in the calibrated image's pixels (a node may stream another size, at the
    calibrated aspect: rows scale as columns do)."""
    s = calibrated_width / m.image_width
    out: list[RunWithFoot] = []
    for r in m.runs or ():
        start, end = r.start * s, min(r.end * s, float(calibrated_width))
        if end > start:
            out.append((max(start, 0.0), end, None if r.bottom_row is None else r.bottom_row * s))
    return out


class CrowdHead(Head):
    """A `Head` that tracks everyone and selects for all of them (module docstring)."""

    def __init__(self, scene: Scene, config: HeadConfig, area: tuple[float, float, float, float] | None = None):
        """`area` (xmin, xmax, ymin, ymax; scene units): where people are looked for (default the room)."""
        super().__init__(scene, config)
        self.detector = PeopleDetector(scene, area=area)
        self.people = MultiTracker(scene.people)
        self.reports: tuple[TrackReport, ...] = ()
        self.crowd_last: _CrowdChoice | None = None
        self.crowd_selections = 0  # ticks selected for several people (the others: the paper's tick)
        self._floor = np.eye(2) * scene.people.radius ** 2  # a track's prior is never sharper than a body

    # ------------------------------------------------------------------ selection

    def others(self, time_s: float) -> list[tuple[int, GaussianPrior]]:
        """The confirmed people besides the target, as (id, prior predicted to `time_s`)."""
        out = []
        for t in self.people.tracks:
            if t.confirmed:
                mean, cov = self.people.prediction(t, time_s)
                out.append((t.id, GaussianPrior(mean, cov + self._floor)))
        return out

    def _select(self, time_s: float, alive: Iterable[str]) -> TickPlan | None:
        others = self.others(time_s)
        if not others:
            return super()._select(time_s, alive)
        alive = frozenset(alive) & frozenset(self.scene.camera_ids)
        prior = self.prior(time_s)
        ids = tuple(i for i, _ in others)
        priors = (prior,) + tuple(p for _, p in others)
        if self._can_reuse_crowd(time_s, alive, ids, priors):
            self.reused += 1
            return replace(self.crowd_last.plan, time=time_s, tick_prior=prior, reused=True)
        plan = self.select_crowd(time_s, alive, priors)
        self.crowd_last = None if plan is None else _CrowdChoice(plan, ids, priors)
        self.last = None  # the single-target selection no longer holds either
        return plan

    def select_for(self, time_s: float, alive: Iterable[str], prior: GaussianPrior,
                   occluders: Sequence[GaussianPrior]) -> TickPlan | None:
        """A fresh selection (the selector thread's): for everyone once others are tracked, else the paper's."""
        others = self.others(time_s)
        if not others:
            return super().select_for(time_s, alive, prior, occluders)
        alive = frozenset(alive) & frozenset(self.scene.camera_ids)
        return self.select_crowd(time_s, alive, (prior,) + tuple(p for _, p in others))

    def select_crowd(self, time_s: float, alive: frozenset, priors: Sequence[GaussianPrior]) -> TickPlan | None:
        """k cameras for everyone: greedy on Σ MSE, the target (priors[0]) and each other person with
        the others as its moving occluders; the plan's metric is the target's (its fusion's)."""
        t0 = time.perf_counter()
        room = self.candidates.room(alive)
        if room.n == 0:
            return None
        cfg = self.config
        diameter = 2.0 * self.scene.people.radius
        configs = [cfg.metric_config()] + [MetricConfig(cfg.occlusion_model, *OTHER_METRIC)] * (len(priors) - 1)
        metrics = [prepare_metric(room, p, [q for j, q in enumerate(priors) if j != i], diameter, c)
                   for i, (p, c) in enumerate(zip(priors, configs))]
        chosen, mses = greedy_sum_fast(metrics, room.n, min(cfg.k, room.n))
        sel = Selection("crowd-greedy", chosen, mses[0], time.perf_counter() - t0)
        self.crowd_selections += 1
        return TickPlan(time_s, room, metrics[0], sel, tuple(room.cameras.ids[i] for i in chosen),
                        frozenset(room.cameras.ids), tuple(priors[1:]))

    def summed_mse(self, plan: TickPlan, priors: Sequence[GaussianPrior]) -> float:
        """Σ over `priors` of the MSE of the plan's cameras, each with the others as occluders (units²)."""
        diameter = 2.0 * self.scene.people.radius
        metrics = [prepare_metric(plan.room, p, [q for j, q in enumerate(priors) if j != i], diameter,
                                  self.config.metric_config()) for i, p in enumerate(priors)]
        return summed_mse(metrics, list(plan.selection.cameras))

    def _can_reuse_crowd(self, time_s: float, alive: frozenset, ids: tuple[int, ...],
                         priors: tuple[GaussianPrior, ...]) -> bool:
        """The last crowd selection holds: same candidates, the target's prior within `reuse_kl` of
        the one it was made for (as the paper's tick), and either made less than CROWD_RESELECT_S
        ago (people walk ~20 cm in that time; a selection costs a few ms per person,
        docs/performance.md) or, up to `reselect_after` s, the same people, every other person
        within a body radius of where it was."""
        last, cfg = self.crowd_last, self.config
        if not (cfg.reuse_kl > 0 and cfg.localizer != "linear" and last is not None and last.plan.alive == alive
                and 0 <= time_s - last.plan.time <= cfg.reselect_after):
            return False
        if symmetric_kl(priors[0], last.priors[0]) > cfg.reuse_kl:
            return False  # the target's prior moved: select for it again, as the paper's tick would
        if time_s - last.plan.time < CROWD_RESELECT_S:
            return True
        if last.ids != ids:
            return False
        moved = [float(np.hypot(*(np.asarray(p.mean) - np.asarray(q.mean))))
                 for p, q in zip(priors[1:], last.priors[1:])]
        return max(moved, default=0.0) <= self.scene.people.radius

    # ------------------------------------------------------------------ fusion and tracking

    def finish(self, plan: TickPlan, answers: Mapping[str, P.Measurement | None],
               image_sizes: Mapping[str, tuple[int, int]] | None = None) -> Fix:
        """The target's fix (the paper's path), then everyone else from the answers' runs."""
        fix = super().finish(plan, answers, image_sizes)
        self.observe(plan, answers, fix)
        return fix

    def observe(self, plan: TickPlan, answers: Mapping[str, P.Measurement | None], fix: Fix) -> tuple[TrackReport, ...]:
        """Detect the people in the answers' runs, drop the target's detection, step the tracker."""
        index = {cid: i for i, cid in enumerate(self.scene.camera_ids)}
        runs: dict[int, list[RunWithFoot]] = {}
        for cid, m in answers.items():
            if m is None or m.runs is None or m.blind or cid not in index:
                continue  # no answer, an older node (no runs), or a camera that knows it cannot see
            cam = self.scene.cameras[index[cid]]
            runs[index[cid]] = scaled_runs(m, cam.intrinsics.width if cam.intrinsics else m.image_width)
        found = self.detector.detect(runs) if runs else []
        j = self._target_detection(found, fix if fix.informative else plan.prior, self._target_columns(answers))
        if j is not None:
            found = found[:j] + found[j + 1:]  # the colour-marked target: its own track
        self.people.step(plan.time, [Detection(p.mean, p.cov) for p in found])
        self._drop_ghosts()
        ids = self.scene.camera_ids
        reports = [TrackReport(TARGET_TRACK_ID, np.asarray(fix.mean, float).copy(), np.asarray(fix.cov, float).copy(),
                               tuple(plan.room.cameras.ids[i] for i in fix.seen))]
        for t in self.people.tracks:
            if not t.confirmed:
                continue
            seen = () if t.detection is None else tuple(ids[c] for c in found[t.detection].cameras)
            reports.append(TrackReport(t.id, t.position.copy(), t.position_cov.copy(), seen))
        self.reports = tuple(reports)
        return self.reports

    def _drop_ghosts(self) -> None:
        """Two people never stand closer than the detector's separation: of two tracks that close,
        the younger (higher id; a tentative one before a confirmed one) is a ghost of the other."""
        limit = self.detector.config.separation * self.scene.people.radius
        kept: list = []
        for t in sorted(self.people.tracks, key=lambda t: (not t.confirmed, t.id)):
            if all(float(np.hypot(*(t.position - k.position))) >= limit for k in kept):
                kept.append(t)
        self.people.tracks = [t for t in self.people.tracks if any(t is k for k in kept)]

    def _target_columns(self, answers: Mapping[str, P.Measurement | None]) -> dict[int, float]:
        """Scene camera index -> the target's column (calibrated px) in the answers that saw its colour."""
        index = {cid: i for i, cid in enumerate(self.scene.camera_ids)}
        out = {}
        for cid, m in answers.items():
            if m is not None and m.seen and cid in index:
                cam = self.scene.cameras[index[cid]]
                width = cam.intrinsics.width if cam.intrinsics else m.image_width
                out[index[cid]] = float(m.center_col) * width / m.image_width
        return out

    def _target_detection(self, found: Sequence, target, columns: Mapping[int, float]) -> int | None:
        """The detection that is the colour-marked target: among those whose body covers the target's
        column in every camera that saw its colour (`columns`; any detection when none did), the
        nearest to `target` (its fix, else its prior) in the Mahalanobis distance of their summed
        covariances; with no camera's colour to go by it must be within the 99 % gate or the
        `[people]` gate (scene units). None when no detection is the target."""
        if not found:
            return None
        mean, cov = np.asarray(target.mean, float), np.asarray(target.cov, float)
        m2 = np.array([float((p.mean - mean) @ np.linalg.solve(cov + p.cov, p.mean - mean)) for p in found])
        if columns:
            covers = self._cover_columns(np.array([p.mean for p in found]), columns)
            if covers.any():
                return int(np.flatnonzero(covers)[np.argmin(m2[covers])])
        j = int(np.argmin(m2))
        near = float(np.hypot(*(found[j].mean - mean))) <= self.scene.people.gate
        return j if m2[j] <= CHI2_2D_99 or near else None

    def _cover_columns(self, points: np.ndarray, columns: Mapping[int, float]) -> np.ndarray:
        """(P,) bool: does a person standing at each point cover every camera's `columns` entry
        (calibrated px, with a bin's slack)? One lookup of the detector's tables for all points."""
        seen, left, right, _ = self.detector.views(points)
        slack = self.detector.config.column_bin_px
        covers = np.ones(len(points), bool)
        for camera, column in columns.items():
            covers &= seen[camera] & (left[camera] - slack <= column) & (column <= right[camera] + slack)
        return covers

    def occluder_priors_out(self, room: str, timestamp: float) -> P.OccluderPriors:
        """Every tracked person as a moving-occluder prior (the target too: it occludes others)."""
        return P.OccluderPriors(room, timestamp, tuple((float(r.mean[0]), float(r.mean[1])) for r in self.reports),
                                tuple(_wire_cov(r.cov + self._floor) for r in self.reports))


def _wire_cov(c: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
    c = 0.5 * (c + c.T)
    return (float(c[0, 0]), float(c[0, 1])), (float(c[1, 0]), float(c[1, 1]))
