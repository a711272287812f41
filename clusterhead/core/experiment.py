"""The replay experiment's math (section 3.2, Fig. 9, on a recorded session), free of I/O: the
virtual occluders, the selections per trial and alive set, and the accumulated errors.

The paper's experiment puts virtual occluders in front of real footage: fixed virtual static
occluders, and for each trial random priors for the moving discs, drawn anew at each placement of
the target. A camera whose view would have been blocked by them had they been real loses its
measurement; the target is localized with the rest. `clusterhead.offline.replay` runs the nodes and
collects the measurements; everything here is a function of those measurements and the seed.

Positions are in the scene's units (the paper's room: inches), MSEs in units².
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Iterable, Mapping, Sequence

import numpy as np

from camnet.presets import random_occluder_priors, rotation
from camnet.scene import GaussianPrior, Scene, StaticOccluder
from clusterhead.core.bayes import CameraModel
from clusterhead.core.fusion import Answer, camera_models, column_z, linear_batch, localize, visibility_batch
from clusterhead.core.geometry import discs_block, polygon_edges, segments_cross
from clusterhead.core.metric import MetricConfig
from clusterhead.core.planning import Candidates, TickPlan, plan_tick
from clusterhead.core.selection import METHODS, select

DEFAULT_KS = (2, 3, 4, 5, 6, 7)
REPLAY_LOCALIZERS = ("linear", "visibility")
PAPER_ROOM_SIZE = 264.0  # inches: the paper's priors (eigenvalue 100 in^2) scale with the room


class ExperimentError(ValueError):
    """An experiment setting that cannot be met; `setting` names the ReplayOptions field (the
    command maps it to its flag)."""

    def __init__(self, message: str, setting: str):
        super().__init__(message)
        self.setting = setting


# ============================================================================ virtual occluders


@dataclass(frozen=True)
class Virtual:
    """The experiment's virtual occluders."""

    static: tuple[np.ndarray, ...]  # polygons
    trial_priors: tuple[tuple[GaussianPrior, ...], ...]  # (trials, M)
    drawn: np.ndarray  # (trials, placements, M, 2) disc centres, units
    diameter: float  # of the moving discs, units


def room_scale(scene: Scene) -> float:
    """The room's larger extent (units): the paper's room sizes scale to it."""
    return float(np.ptp(scene.room.boundary, axis=0).max())


def virtual_static_occluders(scene: Scene, real: Iterable[int], n: int | None,
                             rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """The scene's static occluders that are not in the footage, then random boxes up to `n`."""
    real = set(real)
    existing = [o.polygon for i, o in enumerate(scene.static_occluders) if i not in real]
    if n is None:
        return tuple(existing)
    out = existing[:n]
    scale = room_scale(scene)
    lo, hi = scene.room.boundary.min(0), scene.room.boundary.max(0)
    sd = math.sqrt(float(np.linalg.eigvalsh(scene.target.cov).max()))
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 10_000:
            raise ExperimentError(f"cannot place {n} virtual static occluders off the target prior in this room",
                                  "static_occluders")
        c = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
        if np.linalg.norm(c - scene.target.mean) < 2.5 * sd + 0.05 * scale:
            continue  # keep boxes off the target prior's core so the scene stays informative
        half = np.array([rng.uniform(0.03, 0.06), rng.uniform(0.015, 0.03)]) * scale
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        poly = c + corners @ rotation(rng.uniform(0, math.pi)).T
        if not scene.room.contains(poly).all():
            continue
        out.append(poly)
    return tuple(out)


def draw_virtual(scene: Scene, real_static: Iterable[int], n_static: int | None, n_moving: int, trials: int,
                 placements: int, seed: int) -> Virtual:
    """The virtual occluders of a replay. Each trial has its own random stream, so trial t is the
    same whatever the number of trials (a short run is a prefix of a long one)."""
    static = virtual_static_occluders(scene, real_static, n_static, np.random.default_rng([seed, 0]))
    scale = room_scale(scene)
    margin = 0.09 * scale
    lo, hi = scene.room.boundary.min(0) + margin, scene.room.boundary.max(0) - margin
    eig = 100.0 * (scale / PAPER_ROOM_SIZE) ** 2
    diameter = scene.moving_occluders.diameter or 12.0 * scale / PAPER_ROOM_SIZE

    def mean(g):
        return g.uniform(lo, hi)

    priors = []
    drawn = np.zeros((trials, placements, n_moving, 2))
    for t in range(trials):
        rng = np.random.default_rng([seed, 1, t])
        pr = random_occluder_priors(rng, n_moving, mean, large_eig=eig, small_eig_range=(eig / 100, eig))
        for s, p in enumerate(pr):
            drawn[t, :, s, :] = rng.multivariate_normal(p.mean, p.cov, size=placements)
        priors.append(tuple(pr))
    return Virtual(static, tuple(priors), drawn, float(diameter))


def virtually_blocked(cam_pos: np.ndarray, targets: np.ndarray, discs: np.ndarray, diameter: float,
                      static: Sequence[np.ndarray], eps: float = 1e-9) -> np.ndarray:
    """(P, C): would camera c's view of target p be blocked by a virtual static occluder or disc?

    cam_pos (C, 2), targets (P, 2), discs (P, M, 2). Field of view and real occluders are the
    camera's business (it did or did not see); only the virtual ones are decided here.
    """
    blocked = discs_block(cam_pos, targets, discs, diameter)
    if static:
        blocked |= segments_cross(cam_pos[None, :, :], targets[:, None, :], polygon_edges(static), eps)
    return blocked


def with_static(scene: Scene, polygons: Sequence[np.ndarray], real: Iterable[int]) -> Scene:
    """The scene the head selects in: real static occluders plus the virtual ones."""
    real = set(real)
    kept = [o for i, o in enumerate(scene.static_occluders) if i in real]
    return replace(scene, static_occluders=tuple(kept) + tuple(StaticOccluder(np.asarray(p, float)) for p in polygons))


# ============================================================================ the experiment


@dataclass(frozen=True)
class ExperimentConfig:
    """What the head selects in every trial: the subset sizes, the methods, the metric's settings."""

    ks: tuple[int, ...] = DEFAULT_KS
    methods: tuple[str, ...] = METHODS
    metric: MetricConfig = field(default_factory=MetricConfig)


class Selections:
    """Selections per (trial, alive set): every method and k, computed once per alive set."""

    def __init__(self, scene: Scene, virtual: Virtual, config: ExperimentConfig):
        self.scene = scene
        self.virtual = virtual
        self.config = config
        self.candidates = Candidates(scene)
        self._cache: dict[tuple[int, frozenset], dict[tuple[str, int], TickPlan]] = {}
        self.elapsed_s = 0.0
        self.count = 0

    def plans(self, trial: int, alive: frozenset) -> dict[tuple[str, int], TickPlan]:
        key = (trial, alive)
        out = self._cache.get(key)
        if out is None:
            t0 = time.perf_counter()
            base = next((v for (t, a), v in self._cache.items() if t == trial and alive < a), None)
            if base is not None:
                out = self._derive(trial, alive, base)
            else:
                out = self._compute(trial, alive)
                self.count += len(out)
            self._cache[key] = out
            self.elapsed_s += time.perf_counter() - t0
        return out

    def _derive(self, trial: int, alive: frozenset, base: dict) -> dict[tuple[str, int], TickPlan]:
        """After cameras are lost: a greedy, optimal or closest subset that holds none of them is
        still what the method picks among the rest (greedy's argmax at every step is still there;
        the optimum over fewer candidates that still contain it is it); only the others, and
        uniform (which spreads over the candidates), are selected again."""
        out: dict[tuple[str, int], TickPlan] = {}
        fresh: dict | None = None
        for (method, k), plan in base.items():
            if method != "uniform" and set(plan.camera_ids) <= alive:
                out[(method, k)] = plan
                continue
            if fresh is None:
                fresh = self._compute(trial, alive)
            if (method, k) in fresh:
                out[(method, k)] = fresh[(method, k)]
                self.count += 1
        return out

    def _compute(self, trial: int, alive: frozenset) -> dict[tuple[str, int], TickPlan]:
        out = {}
        first = plan_tick(self.candidates, alive, self.scene.target, self.virtual.trial_priors[trial],
                          self.virtual.diameter, "closest", 1, self.config.metric, 0.0)
        if first is not None:  # every method and k share this trial's metric
            for method in self.config.methods:
                if method in NESTED:  # greedy and closest: the k-subset is the prefix of the largest
                    big = _reuse(first, method, max(self.config.ks))
                    for k in self.config.ks:
                        out[(method, k)] = _prefix(big, k)
                else:
                    for k in self.config.ks:
                        out[(method, k)] = _reuse(first, method, k)
        return out

    def union(self, alive: frozenset) -> set[str]:
        """The cameras any trial's method and k chose among `alive`: the ones a placement asks."""
        ids: set[str] = set()
        for t in range(len(self.virtual.trial_priors)):
            for plan in self.plans(t, alive).values():
                ids.update(plan.camera_ids)
        return ids


NESTED = ("greedy", "closest")


def _prefix(plan: TickPlan, k: int) -> TickPlan:
    cams = plan.selection.cameras[:k]
    sel = replace(plan.selection, cameras=cams, mse=plan.metric.mse(cams))
    return replace(plan, selection=sel, camera_ids=plan.camera_ids[:k])


def _reuse(previous: TickPlan, method: str, k: int) -> TickPlan:
    """Another selection on the same tick's metric (same priors, same alive cameras)."""
    sel = select(method, previous.metric, min(k, previous.room.n))
    return replace(previous, selection=sel, camera_ids=tuple(previous.room.cameras.ids[i] for i in sel.cameras))


@dataclass(frozen=True)
class Accumulator:
    """Sums over trials and placements, per method and k (and localizer): the replay's numbers
    before they are turned into RMS errors (`results_table`). Errors in units²."""

    sq_err: dict[tuple[str, str, int], float] = field(default_factory=dict)  # (localizer, method, k) -> sum
    predicted: dict[tuple[str, int], float] = field(default_factory=dict)  # (method, k) -> sum of predicted MSE
    count: dict[tuple[str, int], int] = field(default_factory=dict)  # (method, k) -> draws
    count_bayes: dict[tuple[str, int], int] = field(default_factory=dict)  # (method, k) -> draws localized by Bayes

    def add(self, localizer: str, method: str, k: int, sq: np.ndarray) -> None:
        key = (localizer, method, k)
        self.sq_err[key] = self.sq_err.get(key, 0.0) + float(sq.sum())

    def add_predicted(self, method: str, k: int, mse: float, n: int) -> None:
        self.predicted[(method, k)] = self.predicted.get((method, k), 0.0) + mse * n
        self.count[(method, k)] = self.count.get((method, k), 0) + n

    def add_bayes(self, method: str, k: int, sq: np.ndarray) -> None:
        self.add("bayes", method, k, sq)
        self.count_bayes[(method, k)] = self.count_bayes.get((method, k), 0) + len(sq)


@dataclass(frozen=True)
class ShownFix:
    """One method's linear estimate of one placement, as the Rerun recording shows it."""

    mean: np.ndarray  # (2,), units
    cov: np.ndarray  # (2, 2), units²
    cameras: tuple[str, ...]  # asked, in the order chosen
    seen: tuple[str, ...]  # of those, the ones that saw the target (and were not virtually occluded)
    predicted_mse: float  # units²
    visibility: dict[str, float]  # camera id -> probability of seeing the target under the priors


def _localize_batch(localizer: str, plan: TickPlan, z: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Means (P, 2) and covariances (P, 2, 2) of every placement with one linear localizer."""
    cameras = list(plan.selection.cameras)
    if localizer == "linear":
        return linear_batch(plan.metric, cameras, z, seen)
    return visibility_batch(plan.room, plan.prior, cameras, z, seen)


def _show(details: dict[int, dict[str, ShownFix]], method: str, plan: TickPlan, placements: np.ndarray,
          mean: np.ndarray, cov: np.ndarray, seen: np.ndarray) -> None:
    visibility = plan.visibility()  # the plan's, the same at every placement
    for j, p in enumerate(placements):
        details.setdefault(int(p), {})[method] = ShownFix(
            mean[j], cov[j], plan.camera_ids, tuple(c for c, s in zip(plan.camera_ids, seen[j]) if s),
            plan.predicted_mse, visibility)


def evaluate(selections: Selections, truth: np.ndarray, z: np.ndarray, alive_at: Sequence[frozenset],
             localizers: Sequence[str] = REPLAY_LOCALIZERS, show: tuple[int, int] | None = None,
             columns: np.ndarray | None = None, bayes_trials: int = 0,
             image_sizes: Mapping[str, tuple[int, int]] | None = None,
             target_height: float | None = None) -> tuple[Accumulator, dict[int, dict[str, ShownFix]]]:
    """Localize every placement for every trial, method and k.

    truth (P, 2); z (P, C) the paper's z_i per scene camera (NaN: not seen / not asked / no answer);
    alive_at[p] the alive set when placement p was queried. Returns the accumulated errors and, for
    the `show` (trial, k), each placement's estimate per method for the Rerun recording. With
    `columns` (P, C) (the reported centre columns, NaN when not seen) the Bayesian localizer also
    runs on the first `bayes_trials` trials (it costs about 10 ms per placement, method and k, so it
    is opt-in); a camera virtually occluded is then an asked camera that did not see: negative
    information.
    """
    scene = selections.scene
    virtual = selections.virtual
    cam_pos = np.array([c.position for c in scene.cameras])
    index = {c.id: i for i, c in enumerate(scene.cameras)}
    acc = Accumulator()
    details: dict[int, dict[str, ShownFix]] = {}
    groups: dict[frozenset, list[int]] = {}
    for p, alive in enumerate(alive_at):
        groups.setdefault(alive, []).append(p)
    for t in range(len(virtual.trial_priors)):
        blocked = virtually_blocked(cam_pos, truth, virtual.drawn[t], virtual.diameter, virtual.static)
        shown_k = show[1] if show is not None and t == show[0] else None
        for alive, plist in groups.items():
            ps = np.array(plist)
            for (method, k), plan in selections.plans(t, alive).items():
                cols = [index[c] for c in plan.camera_ids]
                zz = z[np.ix_(ps, cols)]
                seen = ~np.isnan(zz) & ~blocked[np.ix_(ps, cols)]
                acc.add_predicted(method, k, plan.predicted_mse, len(ps))
                for loc in localizers:
                    mean, cov = _localize_batch(loc, plan, zz, seen)
                    acc.add(loc, method, k, ((mean - truth[ps]) ** 2).sum(1))
                    if k == shown_k and loc == "linear":
                        _show(details, method, plan, ps, mean, cov, seen)
                if columns is not None and t < bayes_trials:
                    acc.add_bayes(method, k, _bayes_errors(plan, columns[np.ix_(ps, cols)], seen, truth[ps],
                                                           image_sizes or {}, target_height))
    return acc, details


def _bayes_errors(plan: TickPlan, cols: np.ndarray, seen: np.ndarray, truth: np.ndarray,
                  sizes: Mapping[str, tuple[int, int]], target_height: float | None) -> np.ndarray:
    """Squared errors (P,) of the Bayesian localizer from the reported columns (a camera that did
    not see, or was virtually occluded, is negative information)."""
    index = {cid: i for i, cid in enumerate(plan.room.cameras.ids)}
    idx = [index[c] for c in plan.camera_ids]
    models = camera_models(plan.room, {index[c]: sizes[c] for c in plan.camera_ids if c in sizes}, only=idx)
    out = np.empty(len(truth))
    for p in range(len(truth)):
        answers = [Answer(i, float(cols[p, j]) if seen[p, j] else None) for j, i in enumerate(idx)]
        fix = localize("bayes", plan.room, plan.metric, answers, models, target_height=target_height)
        out[p] = float(((fix.mean - truth[p]) ** 2).sum())
    return out


def results_table(acc: Accumulator, config: ExperimentConfig,
                  localizers: Sequence[str]) -> dict[str, dict[str, list[float | None]]]:
    """The report's `methods` table: per method, the predicted RMS and each localizer's measured RMS
    (units) per k, in the order of `config.ks` (None where nothing was localized)."""
    methods: dict[str, dict[str, list[float | None]]] = {}
    if acc.count_bayes:
        localizers = tuple(localizers) + ("bayes",)
    for m in config.methods:
        entry = {"predicted_rms": []}
        for loc in localizers:
            entry["rms" if loc == "linear" else f"rms_{loc}"] = []
        for k in config.ks:
            n = acc.count.get((m, k), 0)
            entry["predicted_rms"].append(math.sqrt(acc.predicted[(m, k)] / n) if n else None)
            for loc in localizers:
                key = "rms" if loc == "linear" else f"rms_{loc}"
                nk = acc.count_bayes.get((m, k), 0) if loc == "bayes" else n
                entry[key].append(math.sqrt(acc.sq_err[(loc, m, k)] / nk) if nk else None)
        methods[m] = entry
    return methods


def columns_z(scene: Scene, columns: np.ndarray, sizes: dict[str, tuple[int, int]]) -> np.ndarray:
    """The paper's z_i (P, C) of the reported centre columns (P, C) (NaN: not seen), each camera's
    bearing model for its recorded image size."""
    z = np.empty_like(columns)
    for i, cam in enumerate(scene.cameras):
        z[:, i] = column_z(cam, CameraModel.from_camera(cam, *sizes[cam.id]), scene.target, columns[:, i])
    return z

