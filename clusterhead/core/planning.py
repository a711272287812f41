"""The head's per-tick decisions, free of I/O: which cameras to ask, and the fix from their answers.

One tick (the live loop `clusterhead.live.loop` and the replay `clusterhead.offline.replay` drive it):

1. the target prior comes from the tracker (the scene's `[target]` prior before the first fix);
   the moving-occluder priors from the scene, or from another tracker (`clusterhead.live.link`);
2. the candidates are the cameras that are alive and in the scene (`Candidates`);
3. select k of them with the occlusion-aware metric (`plan_tick` -> `TickPlan`);
4. what the localizer can compute before the answers is prepared (`prepare_fusion`);
5. the answers are fused into a `Fix` (`fuse`) and the tracker is updated (`Head.finish`).

Positions are in the scene's units; times in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Mapping, Sequence

import numpy as np

from camnet import protocol as P
from camnet.camera import BeyondHorizonError
from camnet.scene import GaussianPrior, Scene
from clusterhead.core.bayes import CameraModel, FirstPass
from clusterhead.core.fusion import LOCALIZERS, Answer, Fix, camera_models, localize, prepare_bayes, scaled_column
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric
from clusterhead.core.quadrature import DEFAULT_POINTS
from clusterhead.core.selection import METHODS, Selection, select
from clusterhead.core.tracker import Tracker, TrackerConfig


class HeadConfigError(ValueError):
    """A head setting out of range; `setting` names the HeadConfig field (the command maps it to its flag)."""

    def __init__(self, message: str, setting: str):
        super().__init__(message)
        self.setting = setting


@dataclass(frozen=True)
class HeadConfig:
    """What the head decides with: k, the selection method, the localizer, the metric's settings."""

    k: int = 3
    method: str = "greedy"
    localizer: str = "bayes"
    occlusion_model: str = "exact"
    quadrature_points: int | None = None
    track: bool = True  # False: every tick uses the scene prior (placements, not motion)
    tracker: TrackerConfig | None = None  # None: TrackerConfig.for_units(the scene's units)
    # Keep the last selection while the priors have not changed: same candidates and occluder
    # priors, a target prior within this KL divergence (nats, both ways) of the one it was
    # selected for, at most reselect_after seconds ago. 0 selects every tick. Not for `linear`,
    # whose gain needs the metric of each tick's prior.
    reuse_kl: float = 0.05
    reselect_after: float = 1.0  # s

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise HeadConfigError(f"unknown method {self.method!r} (expected one of {', '.join(METHODS)})", "method")
        if self.localizer not in LOCALIZERS:
            raise HeadConfigError(f"unknown localizer {self.localizer!r} (expected one of {', '.join(LOCALIZERS)})",
                                  "localizer")
        if self.k < 1:
            raise HeadConfigError(f"k must be >= 1, got {self.k}", "k")

    def metric_config(self) -> MetricConfig:
        return MetricConfig(self.occlusion_model, self.quadrature_points or DEFAULT_POINTS)


class Candidates:
    """Room models of the sub-scenes made of the alive cameras (cached: the alive set rarely changes)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self._cache: dict[tuple[str, ...], RoomModel] = {}
        self._index = {c.id: i for i, c in enumerate(scene.cameras)}

    def room(self, alive: Iterable[str]) -> RoomModel:
        alive = set(alive)
        ids = tuple(c for c in self.scene.camera_ids if c in alive)
        room = self._cache.get(ids)
        if room is None:
            sub = replace(self.scene, cameras=tuple(self.scene.cameras[self._index[c]] for c in ids))
            room = RoomModel.from_scene(sub)
            if len(self._cache) > 32:
                self._cache.clear()
            self._cache[ids] = room
        return room


@dataclass(frozen=True)
class PreparedFusion:
    """What a tick's localization computed before the answers, for these image sizes."""

    sizes: dict[int, tuple]  # room index -> (width, height), pixels
    models: dict[int, CameraModel]
    first_pass: FirstPass


@dataclass(frozen=True)
class TickPlan:
    """What a tick decided before asking anybody (not the renderer's frame schedule)."""

    time: float  # s
    room: RoomModel  # the alive cameras
    metric: Metric
    selection: Selection
    camera_ids: tuple[str, ...]  # selected, in the order chosen
    alive: frozenset = frozenset()
    occluders: tuple = ()  # the moving-occluder priors it was selected with
    tick_prior: GaussianPrior | None = None  # this tick's prior, when the selection is reused
    reused: bool = False
    prepared: PreparedFusion | None = None  # see prepare_fusion

    @property
    def prior(self) -> GaussianPrior:
        return self.tick_prior if self.tick_prior is not None else self.metric.target

    @property
    def predicted_mse(self) -> float:
        """The selection's MSE, units²."""
        return float(self.selection.mse)

    def visibility(self) -> dict[str, float]:
        """Camera id -> E_x[P(sees target)] under this tick's priors."""
        return dict(zip(self.room.cameras.ids, (float(v) for v in self.metric.visibility_probability())))


def plan_tick(candidates: Candidates, alive: Iterable[str], target: GaussianPrior,
              occluders: Sequence[GaussianPrior], diameter: float, method: str, k: int,
              metric_config: MetricConfig, time_s: float = 0.0) -> TickPlan | None:
    """Select among the alive cameras; None when no camera is alive."""
    room = candidates.room(alive)
    if room.n == 0:
        return None
    metric = prepare_metric(room, target, list(occluders), diameter, metric_config)
    sel = select(method, metric, min(k, room.n))
    return TickPlan(time_s, room, metric, sel, tuple(room.cameras.ids[i] for i in sel.cameras),
                    frozenset(room.cameras.ids), tuple(occluders))


def _image_sizes(plan: TickPlan, answers: Mapping[str, P.Measurement | None],
                 image_sizes: Mapping[str, tuple[int, int]] | None) -> dict[int, tuple]:
    """Room index -> (width, height) of the selected cameras: from the nodes' info, else from
    their answers (width only)."""
    index = {cid: i for i, cid in enumerate(plan.room.cameras.ids)}
    sizes = {}
    for cid in plan.camera_ids:
        m = answers.get(cid)
        if image_sizes and cid in image_sizes:
            sizes[index[cid]] = tuple(image_sizes[cid])
        elif m is not None:
            sizes[index[cid]] = (m.image_width, None)
    return sizes


def prepare_fusion(plan: TickPlan, localizer: str, image_sizes: Mapping[str, tuple[int, int]] | None = None,
                   target_height: float | None = None) -> TickPlan:
    """The plan with what its localization can compute before the answers (the Bayes first pass),
    for the image sizes known now; `fuse` uses it when the answers bring no other sizes."""
    if localizer != "bayes":
        return plan
    sizes = _image_sizes(plan, {}, image_sizes)
    index = {cid: i for i, cid in enumerate(plan.room.cameras.ids)}
    cams = [index[c] for c in plan.camera_ids]
    models = camera_models(plan.room, sizes, only=cams)
    first = prepare_bayes(plan.room, plan.metric, cams, models, plan.prior, target_height=target_height)
    return replace(plan, prepared=PreparedFusion(sizes, models, first))


def fuse(plan: TickPlan, answers: Mapping[str, P.Measurement | None], localizer: str,
         image_sizes: Mapping[str, tuple[int, int]] | None = None, target_height: float | None = None) -> Fix:
    """Localize from the selected cameras' answers (None = not seen / no answer)."""
    room = plan.room
    index = {cid: i for i, cid in enumerate(room.cameras.ids)}
    sizes = _image_sizes(plan, answers, image_sizes)
    first = None
    if localizer == "bayes" and plan.prepared is not None and plan.prepared.sizes == sizes:
        models, first = plan.prepared.models, plan.prepared.first_pass
    else:
        models = camera_models(room, sizes, only=[index[c] for c in plan.camera_ids])
    ans = []
    for cid in plan.camera_ids:
        m = answers.get(cid)
        col = row = None
        if m is not None and m.seen:
            col = scaled_column(room.scene.cameras[index[cid]], m.center_col, m.image_width)
            if m.center_row is not None:  # same scale as the columns: a node streams at the calibrated aspect
                row = scaled_column(room.scene.cameras[index[cid]], m.center_row, m.image_width)
        ans.append(Answer(index[cid], col, row=row))
    try:
        return localize(localizer, room, plan.metric, ans, models, target_height=target_height, prior=plan.prior,
                        first_pass=first)
    except BeyondHorizonError as exc:  # a node's row past the horizon: its column still counts, read at our row
        rows = ", ".join(f"{cid} row {a.row:.0f}" for cid, a in zip(plan.camera_ids, ans) if a.row is not None)
        fix = localize(localizer, room, plan.metric, [replace(a, row=None) for a in ans], models,
                       target_height=target_height, prior=plan.prior, first_pass=first)
        note = (f"reported rows ({rows}) not used: {exc}; check those cameras' tilt and roll_deg and the "
                "scene's [target] height")
        return replace(fix, notes=fix.notes + (note,))


def same_priors(a: Sequence[GaussianPrior], b: Sequence[GaussianPrior]) -> bool:
    """Whether two lists of priors are the same values (their arrays compared element by element:
    `==` on priors holding numpy arrays has no single truth value)."""
    if len(a) != len(b):
        return False
    return all(p is q or (np.array_equal(p.mean, q.mean) and np.array_equal(p.cov, q.cov)) for p, q in zip(a, b))


def symmetric_kl(p: GaussianPrior, q: GaussianPrior) -> float:
    """max(KL(p‖q), KL(q‖p)) of two 2-D Gaussians, nats."""

    def kl(a: GaussianPrior, b: GaussianPrior) -> float:
        bi = np.linalg.inv(b.cov)
        d = np.asarray(b.mean) - np.asarray(a.mean)
        return 0.5 * float(np.trace(bi @ a.cov) + d @ bi @ d - 2.0
                           + math.log(np.linalg.det(b.cov) / np.linalg.det(a.cov)))

    return max(kl(p, q), kl(q, p))


class Head:
    """Per-tick decisions for the live loop: tracker prior, selection, fusion, tracker update."""

    def __init__(self, scene: Scene, config: HeadConfig):
        self.scene = scene
        self.config = config
        self.candidates = Candidates(scene)
        self.tracker = Tracker(scene.target, config.tracker or TrackerConfig.for_units(scene.units))
        self.occluder_priors: tuple[GaussianPrior, ...] = scene.moving_occluders.priors

        self.last: TickPlan | None = None
        self.reused = 0

    def plan(self, time_s: float, alive: Iterable[str],
             image_sizes: Mapping[str, tuple[int, int]] | None = None) -> TickPlan | None:
        """The tick's selection, and what its localization can prepare before the answers."""
        plan = self._select(time_s, alive)
        return None if plan is None else prepare_fusion(plan, self.config.localizer, image_sizes)

    def _can_reuse(self, time_s: float, alive: frozenset, prior: GaussianPrior) -> bool:
        """The last selection still holds: same candidates and occluders, a close prior, not too old."""
        last, cfg = self.last, self.config
        return (cfg.reuse_kl > 0 and cfg.localizer != "linear" and last is not None and last.alive == alive
                and same_priors(last.occluders, self.occluder_priors) and 0 <= time_s - last.time <= cfg.reselect_after
                and symmetric_kl(prior, last.metric.target) <= cfg.reuse_kl)

    def prior(self, time_s: float) -> GaussianPrior:
        """The target prior at `time_s`: the tracker's prediction, or the scene's without tracking."""
        return self.tracker.prior(time_s) if self.config.track else self.scene.target

    def select_for(self, time_s: float, alive: Iterable[str], prior: GaussianPrior,
                   occluders: Sequence[GaussianPrior]) -> TickPlan | None:
        """A fresh selection among `alive` for these priors (no reuse, no state kept)."""
        cfg = self.config
        return plan_tick(self.candidates, alive, prior, occluders, self.scene.moving_occluders.diameter,
                         cfg.method, cfg.k, cfg.metric_config(), time_s)

    def _select(self, time_s: float, alive: Iterable[str]) -> TickPlan | None:
        prior = self.prior(time_s)
        alive = frozenset(alive) & frozenset(self.scene.camera_ids)
        if self._can_reuse(time_s, alive, prior):
            self.reused += 1
            return replace(self.last, time=time_s, tick_prior=prior, reused=True)
        plan = self.select_for(time_s, alive, prior, self.occluder_priors)
        self.last = plan
        return plan

    def finish(self, plan: TickPlan, answers: Mapping[str, P.Measurement | None],
               image_sizes: Mapping[str, tuple[int, int]] | None = None) -> Fix:
        """Fuse the answers and feed the fix to the tracker."""
        fix = fuse(plan, answers, self.config.localizer, image_sizes)
        if self.config.track:
            self.tracker.update(plan.time, GaussianPrior(fix.mean, fix.cov), fix.informative)
        return fix


def make_estimate(room: str, tick: int, plan: TickPlan, fix: Fix, timestamp: float) -> P.Estimate:
    """The wire payload of a tick's fix (covariance symmetrised; "prior" when nobody saw the target)."""
    cov = 0.5 * (fix.cov + fix.cov.T)
    seen_ids = tuple(plan.room.cameras.ids[i] for i in fix.seen)
    return P.Estimate(room=room, tick=tick, timestamp=timestamp, mean=(float(fix.mean[0]), float(fix.mean[1])),
                      cov=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
                      cameras_asked=plan.camera_ids, cameras_seen=seen_ids,
                      method=fix.localizer if fix.informative else "prior")


def adopt_plan(plan: TickPlan, time_s: float, prior: GaussianPrior, localizer: str,
               image_sizes: Mapping[str, tuple[int, int]] | None = None) -> TickPlan:
    """A selection made for an earlier prior (`clusterhead.live.selector`, a thread of its own), used for
    the tick at `time_s` with this tick's prior, as a reused selection is (`Head._can_reuse`)."""
    return prepare_fusion(replace(plan, time=time_s, tick_prior=prior, reused=True), localizer, image_sizes)
