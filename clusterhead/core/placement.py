"""Room design: where to mount N cameras so that the localization the head will run is best on
average over where the target may be (Ercan, Yang, El Gamal, Guibas 2006 uses the same metric).

The objective (docs/math-placement.md, "Placing the cameras"): target positions x_1..x_M drawn once from
the scene's target prior; at each x_j the occlusion-aware MSE of the metric with the target prior
re-centred at x_j (its covariance as the scene gives it), over all N cameras (k = N) or the greedy
k (k < N); the expected MSE is the mean over j. A plan is a stationary point of that sample mean
found by Powell's method from a coarse greedy search over the mounts, with restarts: not a proven
optimum. Pure math: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Sequence

import numpy as np
from scipy.optimize import minimize

from camnet.scene import Camera, GaussianPrior, Scene
from camnet.polygons import point_in_polygon, polygon_centroid
from clusterhead.core.geometry import RoomModel, wrap_angle
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.selection import greedy

PLANNING_BEARING_RESOLUTION = math.radians(0.2)  # the depth maps while optimizing (the report: the default)
PLANNING_QUADRATURE_POINTS = 128  # within ~1 % of the converged rule on the paper's room
EVALUATIONS_PER_PARAMETER = 30  # each local search's budget of objective evaluations, per parameter
COARSE_SAMPLES = 16  # target samples the coarse search scores a plan on
MIN_BOUNDARY_CANDIDATES = 24  # mounts the coarse search tries along the boundary (at least 3 per camera)


class PlacementError(ValueError):
    """A placement that cannot be asked for (no mounts, more cameras than mounts, k > n)."""


@dataclass(frozen=True)
class PlannedLens:
    """What every planned camera shares (radians, scene units)."""

    fov: float
    sigma_o: float
    zeta: float
    height: float | None = None
    tilt: float = 0.0


@dataclass(frozen=True)
class Plan:
    positions: np.ndarray  # (N, 2)
    theta: np.ndarray  # (N,) radians
    arc: np.ndarray | None = None  # (N,) arc lengths along the boundary, when placed on it

    @property
    def n(self) -> int:
        return len(self.theta)


def camera_ids(n: int) -> list[str]:
    width = max(2, len(str(n)))
    return [f"cam{i + 1:0{width}d}" for i in range(n)]


def plan_cameras(plan: Plan, model: PlannedLens) -> tuple[Camera, ...]:
    return tuple(Camera(cid, np.array(p, float), float(wrap_angle(np.array(t))), model.fov, model.sigma_o, model.zeta,
                        model.height, model.tilt)
                 for cid, p, t in zip(camera_ids(plan.n), plan.positions, plan.theta))


def plan_of_cameras(cameras: Sequence[Camera]) -> Plan:
    return Plan(np.array([c.position for c in cameras], float).reshape(-1, 2), np.array([c.theta for c in cameras]))


def scene_with_plan(scene: Scene, plan: Plan, model: PlannedLens) -> Scene:
    """The scene with its cameras replaced by the plan's (ids cam01..; [selection] k dropped if too big)."""
    sel = scene.selection
    if sel.k is not None and sel.k > plan.n:
        sel = replace(sel, k=None)
    return replace(scene, cameras=plan_cameras(plan, model), selection=sel)


# ---------------------------------------------------------------------------- the boundary


@dataclass(frozen=True)
class Boundary:
    """The room's walls as a closed polyline parametrized by arc length s in [0, perimeter)."""

    vertices: np.ndarray  # (K, 2)

    @property
    def cumulative(self) -> np.ndarray:
        edges = np.roll(self.vertices, -1, axis=0) - self.vertices
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(edges, axis=1))])

    @property
    def perimeter(self) -> float:
        return float(self.cumulative[-1])

    def point(self, s: np.ndarray) -> np.ndarray:
        """Points (len(s), 2) at arc lengths s (taken modulo the perimeter)."""
        cum = self.cumulative
        s = np.mod(np.asarray(s, float), cum[-1])
        edge = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(self.vertices) - 1)
        start = self.vertices[edge]
        end = np.roll(self.vertices, -1, axis=0)[edge]
        length = np.maximum(cum[edge + 1] - cum[edge], 1e-300)
        return start + (end - start) * ((s - cum[edge]) / length)[:, None]

    def arc_of(self, points: np.ndarray) -> np.ndarray:
        """The arc length of each point's nearest point on the boundary."""
        cum = self.cumulative
        start = self.vertices
        edge = np.roll(self.vertices, -1, axis=0) - start
        length2 = np.maximum((edge**2).sum(1), 1e-300)
        rel = np.asarray(points, float)[:, None, :] - start[None]
        t = np.clip((rel * edge[None]).sum(-1) / length2, 0.0, 1.0)  # (P, K)
        dist2 = ((rel - t[..., None] * edge[None]) ** 2).sum(-1)
        best = np.argmin(dist2, axis=1)
        rows = np.arange(len(best))
        return cum[best] + t[rows, best] * np.sqrt(length2[best])


def facing(positions: np.ndarray, point: np.ndarray) -> np.ndarray:
    d = np.asarray(point, float) - positions
    return np.arctan2(d[:, 1], d[:, 0])


def even_boundary_plan(scene: Scene, n: int) -> Plan:
    """The baseline: n cameras evenly spaced along the boundary (half a spacing from its first
    vertex, like the paper's lab), each facing the room's centroid."""
    boundary = Boundary(scene.room.boundary)
    s = (np.arange(n) + 0.5) * boundary.perimeter / n
    pos = boundary.point(s)
    return Plan(pos, facing(pos, polygon_centroid(scene.room.boundary)), s)



# ---------------------------------------------------------------------------- the objective


def sample_targets(scene: Scene, m: int, rng: np.random.Generator) -> np.ndarray:
    """m target positions inside the room and outside every static occluder (a draw that falls
    elsewhere is drawn again): from the scene's target prior, or uniformly over the floor when the
    scene says `[target] positions = "uniform"`."""
    out: list[np.ndarray] = []
    mean, cov = np.asarray(scene.target.mean, float), np.asarray(scene.target.cov, float)
    lo, hi = scene.room.boundary.min(axis=0), scene.room.boundary.max(axis=0)
    for _ in range(1000):
        if scene.target_positions == "uniform":
            x = rng.uniform(lo, hi, size=(max(m, 16), 2))
        else:
            x = rng.multivariate_normal(mean, cov, size=max(m, 16))
        ok = point_in_polygon(x, scene.room.boundary)
        for occ in scene.static_occluders:
            ok &= ~point_in_polygon(x, occ.polygon)
        out.extend(x[ok])
        if len(out) >= m:
            return np.array(out[:m])
    raise PlacementError("the target prior puts (almost) no mass inside the room")


SampleChunk = tuple  # (scene, cameras, samples, k, config, bearing_resolution): one `sample_mse` task
ChunkMap = Callable[[Callable[[SampleChunk], np.ndarray], list[SampleChunk]], Iterable[np.ndarray]]


def sample_mse(task: SampleChunk) -> np.ndarray:
    """MSE at each of some target samples (units²), the prior re-centred there: all cameras
    report, or the greedy k. A module-level function of plain data, so a process pool can run it."""
    scene, cameras, samples, k, config, bearing_resolution = task
    n = len(cameras)
    room = RoomModel(replace(scene, cameras=tuple(cameras)), bearing_resolution)
    k = n if k is None else min(k, n)
    cov = np.asarray(scene.target.cov, float)
    out = np.empty(len(samples))
    for j, x in enumerate(samples):
        metric = prepare_metric(room, GaussianPrior(np.asarray(x, float), cov), scene.moving_occluders.priors,
                                scene.moving_occluders.diameter, config)
        out[j] = metric.mse(range(n)) if k >= n else greedy(metric, k).mse
    return out


@dataclass(frozen=True)
class Objective:
    """Expected MSE of a plan over fixed target samples, for the k cameras the head would choose.

    `map_chunks` (a process pool's `map`, say) evaluates the samples in `chunks` parts side by
    side; each sample's MSE is computed alone, so the values are the same however they are split."""

    scene: Scene
    model: PlannedLens
    samples: np.ndarray  # (M, 2)
    k: int | None = None  # None: all cameras
    config: MetricConfig = MetricConfig()
    bearing_resolution: float = PLANNING_BEARING_RESOLUTION
    map_chunks: ChunkMap | None = field(default=None, compare=False)
    chunks: int = 1

    def per_sample(self, plan: Plan, samples: np.ndarray | None = None) -> np.ndarray:
        """MSE at each target sample (units²)."""
        return self.per_sample_cameras(plan_cameras(plan, self.model), samples)

    def per_sample_cameras(self, cameras: Sequence[Camera], samples: np.ndarray | None = None) -> np.ndarray:
        """The same for given cameras (each its own lens: a scene's own, for its baseline)."""
        pts = self.samples if samples is None else samples
        parts = [p for p in np.array_split(pts, max(1, min(self.chunks, len(pts)))) if len(p)]
        tasks = [(self.scene, tuple(cameras), p, self.k, self.config, self.bearing_resolution) for p in parts]
        if self.map_chunks is None or len(tasks) == 1:
            return np.concatenate([sample_mse(t) for t in tasks]) if tasks else np.empty(0)
        return np.concatenate(list(self.map_chunks(sample_mse, tasks)))

    def __call__(self, plan: Plan) -> float:
        return float(self.per_sample(plan).mean())

    def mean_of_cameras(self, cameras: Sequence[Camera]) -> float:
        return float(self.per_sample_cameras(cameras).mean())


def mean_and_se(values: np.ndarray) -> tuple[float, float]:
    """The sample mean and its standard error (0 for one sample)."""
    v = np.asarray(values, float)
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se


# ---------------------------------------------------------------------------- the search


@dataclass(frozen=True)
class Mounts:
    """Where cameras may go: along the boundary (points None) or at the given candidate points."""

    boundary: Boundary
    points: np.ndarray | None = None  # (C, 2)

    def candidates(self, n: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Candidate points and, along the boundary, their arc lengths."""
        if self.points is not None:
            return self.points, None
        count = max(MIN_BOUNDARY_CANDIDATES, 3 * n)
        arc = (np.arange(count) + 0.5) * self.boundary.perimeter / count
        return self.boundary.point(arc), arc


Progress = Callable[[int], object]  # called with the steps just done (search_steps in all)


def coarse_plan(objective: Objective, mounts: Mounts, n: int, aim: np.ndarray,
                progress: Progress | None = None) -> Plan:
    """Greedy over the candidate mounts (each facing `aim`): add, n times, the mount that lowers the
    expected MSE (on a few samples, with min(k, cameras so far)) the most."""
    cand, arc = mounts.candidates(n)
    if len(cand) < n:
        raise PlacementError(f"{n} cameras need at least {n} candidate mounts, got {len(cand)}")
    quick = replace(objective, samples=objective.samples[:COARSE_SAMPLES])
    theta = facing(cand, aim)
    chosen: list[int] = []
    for _ in range(n):
        best, best_value = -1, math.inf
        for c in range(len(cand)):
            if c in chosen:
                continue
            idx = chosen + [c]
            value = quick(Plan(cand[idx], theta[idx]))
            if value < best_value:
                best, best_value = c, value
        chosen.append(best)
        if progress:
            progress(1)
    return Plan(cand[chosen], theta[chosen], None if arc is None else arc[chosen])


def _encode(plan: Plan, mounts: Mounts) -> np.ndarray:
    if mounts.points is not None:
        return plan.theta.copy()
    arc = plan.arc if plan.arc is not None else mounts.boundary.arc_of(plan.positions)
    return np.concatenate([arc, plan.theta])


def _decode(x: np.ndarray, positions: np.ndarray, mounts: Mounts) -> Plan:
    if mounts.points is not None:
        return Plan(positions, x)
    n = len(x) // 2
    return Plan(mounts.boundary.point(x[:n]), x[n:], x[:n])


def refine(objective: Objective, start: Plan, mounts: Mounts, max_evaluations: int,
           progress: Progress | None = None) -> tuple[Plan, float]:
    """Powell's method from `start` (arc length along the boundary and axis angle per camera; the
    angles only at fixed candidate mounts). The metric has no usable gradient (FOV edges and the
    occluders' stadiums make it piecewise smooth), hence a derivative-free local search; Powell
    never returns worse than its start."""
    x0 = _encode(start, mounts)
    start_plan = _decode(x0, start.positions, mounts)
    f0 = objective(start_plan)
    used = 0

    def value(x: np.ndarray) -> float:
        nonlocal used
        used += 1
        if progress and used <= max_evaluations:
            progress(1)
        return objective(_decode(x, start.positions, mounts))

    result = minimize(value, x0, method="Powell", options={"maxfev": max_evaluations, "xtol": 1e-3, "ftol": 1e-4})
    if progress and used < max_evaluations:
        progress(max_evaluations - used)  # converged early: the rest of its budget is done
    if not np.isfinite(result.fun) or result.fun >= f0:
        return start_plan, f0
    return _decode(result.x, start.positions, mounts), float(result.fun)


def _perturbed(plan: Plan, mounts: Mounts, rng: np.random.Generator) -> Plan:
    theta = plan.theta + rng.normal(0.0, 0.25, plan.n)
    if mounts.points is not None:
        return Plan(plan.positions, theta)
    s = _encode(plan, mounts)[:plan.n] + rng.normal(0.0, mounts.boundary.perimeter / (6 * plan.n), plan.n)
    return Plan(mounts.boundary.point(s), theta, s)


def evaluation_budget(n: int, mounts: Mounts) -> int:
    """Each local search's objective evaluations: EVALUATIONS_PER_PARAMETER per free parameter."""
    return EVALUATIONS_PER_PARAMETER * (n if mounts.points is not None else 2 * n)


def search_steps(n: int, restarts: int, mounts: Mounts) -> int:
    """The steps `search` reports to its progress callback: one per camera the coarse search adds,
    one per evaluation of each local search's budget."""
    return n + max(1, restarts) * evaluation_budget(n, mounts)


def search(objective: Objective, mounts: Mounts, n: int, restarts: int, rng: np.random.Generator,
           aim: np.ndarray, starts: Sequence[Plan] = (), max_evaluations: int | None = None,
           progress: Progress | None = None) -> list[tuple[Plan, float]]:
    """Local optima from `restarts` starts: the coarse plan, then `starts` (e.g. the even boundary
    baseline), then perturbations of the coarse plan; each (plan, its objective), best first."""
    if n < 1:
        raise PlacementError(f"n must be >= 1, got {n}")
    if objective.k is not None and not 1 <= objective.k <= n:
        raise PlacementError(f"k = {objective.k} is outside 1..{n} (the number of cameras)")
    coarse = coarse_plan(objective, mounts, n, aim, progress)
    seeds = [coarse, *starts][:max(1, restarts)]
    while len(seeds) < restarts:
        seeds.append(_perturbed(coarse, mounts, rng))
    budget = max_evaluations or evaluation_budget(n, mounts)
    results = [refine(objective, seed, mounts, budget, progress) for seed in seeds]
    return sorted(results, key=lambda r: r[1])
