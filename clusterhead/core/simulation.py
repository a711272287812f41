"""The simulation study's math (section 3.1, Fig. 6; section 3.2's set-up, Fig. 9), free of I/O.

For one random scene: select k cameras with each method and each k; drop the target and the
moving occluders from their priors `drops` times (the same drops and the same measurement noise
for every method: common random numbers, so differences between methods are not sampling
noise); decide the true visibility geometrically (FOV, static occluders, discs); simulate the
measurements of eq. (1); localize with the paper's linear estimator and with the
visibility-aware one; record the MSEs, the MSE the metric predicts, and the chosen subsets.

Scene i is drawn from `SeedSequence(seed).spawn(scenes)[i]` (`scene_tasks`), so the numbers
depend on the seed only, not on how many processes run the tasks (`clusterhead.offline.simulate`).
Positions are in the scene's units, MSEs in units², times in seconds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from camnet.errors import UserError
from camnet.presets import paper_fig9_scene, preset_scene
from camnet.scene import SELECTION_METHODS, GaussianPrior, Scene
from clusterhead.core.geometry import RoomModel, true_visibility
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric, solve_psd
from clusterhead.core.selection import select

# Defaults per preset: (scenes, drops, ks). Fig. 6: 20 scenes x 5000 drops, k = 3..9 (the paper's).
# Fig. 9: the paper draws 100 occluder-prior sets x 100 placements; we keep its 100 prior sets and
# use 1000 drops each (the spread between scenes, not the drops, dominates the error bars).
PRESET_DEFAULTS = {
    "paper-fig6": (20, 5000, tuple(range(3, 10))),
    "paper-fig9": (100, 1000, tuple(range(2, 8))),
}
SCENE_FILE_DROPS = 5000
DROP_CHUNK = 4096  # drops are simulated in chunks of this size (part of the random stream: keep fixed)


@dataclass(frozen=True)
class SimulationConfig:
    """What to simulate. Exactly one of `preset` (random scenes) and `scene` (a user's room)."""

    preset: str | None
    scene: Scene | None
    scenes: int
    drops: int
    ks: tuple[int, ...]
    methods: tuple[str, ...]
    seed: int = 0
    metric: MetricConfig = MetricConfig()

    @property
    def label(self) -> str:
        return self.preset if self.preset else str(self.scene.source)


@dataclass(frozen=True)
class SceneResult:
    """One scene's numbers; each array is indexed by the position of k in the config's ks, per method."""

    index: int
    camera_ids: tuple[str, ...]
    units: str
    prior_mse: float  # tr(Sigma_x), units²: the error of predicting the prior mean
    cameras: dict[str, list[tuple[int, ...]]]  # scene indices, in the order chosen
    predicted_mse: dict[str, np.ndarray]  # MSE(S) of the metric, units²
    mse: dict[str, np.ndarray]  # paper's linear estimator, empirical, units²
    mse_se: dict[str, np.ndarray]  # Monte-Carlo standard error of `mse`
    mse_visibility_aware: dict[str, np.ndarray]
    seen_fraction: dict[str, np.ndarray]  # of the selected cameras
    selection_s: dict[str, np.ndarray]  # wall time of the selector, s
    setup_s: float = 0.0  # room model and metric, s
    monte_carlo_s: float = 0.0  # drops, visibility, localization, s

    def rms(self, method: str) -> np.ndarray:
        return np.sqrt(self.mse[method])


def sample_gaussian(rng: np.random.Generator, prior: GaussianPrior, n: int) -> np.ndarray:
    """n draws (n, 2) of a 2-D Gaussian whose covariance may be singular."""
    w, v = np.linalg.eigh(np.asarray(prior.cov, float))
    root = v * np.sqrt(np.maximum(w, 0.0))
    return np.asarray(prior.mean, float) + rng.standard_normal((n, 2)) @ root.T


@dataclass(frozen=True)
class SubsetTerms:
    """What localizing with one camera subset needs, computed once per scene."""

    cameras: np.ndarray  # scene indices
    columns: np.ndarray  # positions of `cameras` among the simulated cameras
    a: np.ndarray  # (k, 2)
    sigma: np.ndarray  # (k,) noise standard deviation, units
    gain: np.ndarray  # (k, 2) Sigma_z^-1 Sigma_xz^T of the paper's estimator
    rho: np.ndarray  # (k,) visibility-weighted mean offsets


def subset_terms(metric: Metric, cameras: Sequence[int], columns: np.ndarray) -> SubsetTerms:
    """The subset's fixed gain and noise, from the metric (so the estimator is the paper's)."""
    idx = np.asarray(cameras, int)
    gain = solve_psd(metric.z_covariance(idx), metric.cross_covariance(idx))
    return SubsetTerms(idx, columns, metric.room.cameras.a[idx], np.sqrt(metric.noise_variance[idx]), gain,
                       metric.z_mean_offset(idx))


def localization_errors(sub: SubsetTerms, offsets: np.ndarray, seen: np.ndarray, noise: np.ndarray,
                        prior_information: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared errors (T,) of the paper's linear estimator and of the visibility-aware one.

    offsets: x - mu (T, 2); seen: (T, k) true visibility; noise: standard normals (T, k).
    Measurements are centred on their no-information value a_i^T (mu - c_i), as in eq. (1):
    z~_i = eta_i (a_i^T x~ + v_i). The paper's estimator is x^ - mu = (z~ - rho) Sigma_z^-1 Sigma_xz^T
    (one fixed gain for all drops). The visibility-aware estimator is the Kalman update with only
    the cameras that saw, in information form so that every drop is solved at once:
    x^ - mu = J^-1 sum_i eta_i a_i z~_i / sigma_i^2,  J = Sigma_x^-1 + sum_i eta_i a_i a_i^T / sigma_i^2.
    """
    signal_plus_noise = offsets @ sub.a.T + noise * sub.sigma
    z = np.where(seen, signal_plus_noise, 0.0)
    err = (z - sub.rho) @ sub.gain - offsets
    linear = (err * err).sum(1)

    w = seen / sub.sigma**2  # (T, k)
    j = prior_information[None] + np.einsum("ti,ia,ib->tab", w, sub.a, sub.a)
    h = (w * z) @ sub.a  # (T, 2)
    det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
    est = np.column_stack([j[:, 1, 1] * h[:, 0] - j[:, 0, 1] * h[:, 1],
                           j[:, 0, 0] * h[:, 1] - j[:, 1, 0] * h[:, 0]]) / det[:, None]
    err_va = est - offsets
    return linear, (err_va * err_va).sum(1)


def empirical_mse(room: RoomModel, scene: Scene, metric: Metric, subset: Sequence[int], drops: int,
                  rng: np.random.Generator) -> float:
    """Monte-Carlo MSE (units²) of the paper's linear estimator for one subset, with true geometric
    occlusion: the quantity the metric predicts (used to check it)."""
    idx = np.asarray(subset, int)
    offsets = sample_gaussian(rng, scene.target, drops) - np.asarray(scene.target.mean, float)
    priors = scene.moving_occluders.priors
    occluders = (np.stack([sample_gaussian(rng, p, drops) for p in priors], axis=1) if priors
                 else np.zeros((drops, 0, 2)))
    seen = true_visibility(room, offsets + scene.target.mean, occluders, scene.moving_occluders.diameter, idx)
    noise = rng.standard_normal((drops, len(idx)))
    prior_information = np.linalg.inv(np.asarray(scene.target.cov, float))
    terms = subset_terms(metric, idx, np.arange(len(idx)))
    linear, _ = localization_errors(terms, offsets, seen, noise, prior_information)
    return float(linear.mean())


# ---------------------------------------------------------------------------- one scene


def _select_all(metric: Metric, ks: Sequence[int], methods: Sequence[str]
                ) -> tuple[dict[str, list[tuple[int, ...]]], dict[str, np.ndarray]]:
    """Every method's subset for every k, and the selector's wall time (s) of each."""
    cameras: dict[str, list[tuple[int, ...]]] = {}
    selection_s: dict[str, np.ndarray] = {}
    for method in methods:
        picks, times = [], []
        for k in ks:
            sel = select(method, metric, k)
            picks.append(tuple(int(c) for c in sel.cameras))
            times.append(sel.elapsed_s)
        cameras[method] = picks
        selection_s[method] = np.array(times)
    return cameras, selection_s


def _prior_information(scene: Scene) -> np.ndarray:
    try:
        return np.linalg.inv(np.asarray(scene.target.cov, float))
    except np.linalg.LinAlgError:
        raise UserError("the target prior's covariance is singular: nothing to simulate",
                        source=str(scene.source), field="target.cov") from None


def _monte_carlo(scene: Scene, room: RoomModel, subsets: dict[tuple[int, ...], SubsetTerms], simulated: np.ndarray,
                 drop_seed: np.random.SeedSequence, drops: int) -> dict[tuple[int, ...], np.ndarray]:
    """Per subset: (sum e², sum e⁴, sum e_va², sum seen fraction) over the drops."""
    mo = scene.moving_occluders
    rng = np.random.default_rng(drop_seed)
    mean = np.asarray(scene.target.mean, float)
    prior_information = _prior_information(scene)
    sums = {key: np.zeros(4) for key in subsets}
    for start in range(0, drops, DROP_CHUNK):
        t = min(DROP_CHUNK, drops - start)
        x = sample_gaussian(rng, scene.target, t)
        if mo.priors:
            occ = np.stack([sample_gaussian(rng, p, t) for p in mo.priors], axis=1)
        else:
            occ = np.zeros((t, 0, 2))
        noise = rng.standard_normal((t, room.n))[:, simulated]  # all cameras: same draws whatever is picked
        seen_all = true_visibility(room, x, occ, mo.diameter, simulated)
        offsets = x - mean
        for key, sub in subsets.items():
            seen = seen_all[:, sub.columns]
            e2, e2_va = localization_errors(sub, offsets, seen, noise[:, sub.columns], prior_information)
            sums[key] += (e2.sum(), (e2 * e2).sum(), e2_va.sum(), seen.mean(1).sum())
    return sums


def simulate_scene(index: int, scene: Scene, drop_seed: np.random.SeedSequence, ks: Sequence[int],
                   methods: Sequence[str], metric_config: MetricConfig, drops: int) -> SceneResult:
    """Select with every method and k, then Monte-Carlo the localization error of each subset."""
    t0 = time.perf_counter()
    room = RoomModel(scene)
    mo = scene.moving_occluders
    metric = prepare_metric(room, scene.target, mo.priors, mo.diameter, metric_config)
    setup_s = time.perf_counter() - t0
    cameras, selection_s = _select_all(metric, ks, methods)

    # Decide visibility only for the cameras some method picked. The random stream (target,
    # occluders, one noise draw per camera of the scene) does not depend on the picks, so a
    # method's numbers do not depend on which other methods or k were asked for.
    simulated = np.array(sorted({c for picks in cameras.values() for s in picks for c in s}), int)
    column = {int(c): i for i, c in enumerate(simulated)}
    subsets: dict[tuple[int, ...], SubsetTerms] = {}
    for picks in cameras.values():
        for s in picks:
            key = tuple(sorted(s))  # the estimate does not depend on the order chosen
            if key not in subsets:
                subsets[key] = subset_terms(metric, key, np.array([column[c] for c in key], int))

    t0 = time.perf_counter()
    sums = _monte_carlo(scene, room, subsets, simulated, drop_seed, drops)
    mse, mse_se, mse_va, seen_fraction, predicted = {}, {}, {}, {}, {}
    for method, picks in cameras.items():
        acc = np.array([sums[tuple(sorted(s))] for s in picks])  # (len(ks), 4)
        m = acc[:, 0] / drops
        var = np.maximum(acc[:, 1] / drops - m**2, 0.0)
        mse[method] = m
        mse_se[method] = np.sqrt(var / max(drops - 1, 1))
        mse_va[method] = acc[:, 2] / drops
        seen_fraction[method] = acc[:, 3] / drops
        predicted[method] = np.array([metric.mse(s) for s in picks])
    return SceneResult(index, tuple(c.id for c in scene.cameras), scene.units, metric.prior_trace, cameras,
                       predicted, mse, mse_se, mse_va, seen_fraction, selection_s, setup_s,
                       time.perf_counter() - t0)


# ---------------------------------------------------------------------------- many scenes


@dataclass(frozen=True)
class SceneTask:
    """One scene of a study, with its own seeds (picklable: workers run it)."""

    index: int
    preset: str | None
    scene: Scene | None
    scene_seed: np.random.SeedSequence
    drop_seed: np.random.SeedSequence
    ks: tuple[int, ...]
    methods: tuple[str, ...]
    metric: MetricConfig
    drops: int


def run_task(task: SceneTask) -> SceneResult:
    """Draw the task's scene (a preset's) or take the user's, and simulate it."""
    scene = task.scene if task.scene is not None else preset_scene(task.preset, np.random.default_rng(task.scene_seed))
    return simulate_scene(task.index, scene, task.drop_seed, task.ks, task.methods, task.metric, task.drops)


def scene_tasks(config: SimulationConfig) -> list[SceneTask]:
    """One task per scene, each with its own seeds: scene i's numbers depend on (seed, i) only."""
    out = []
    for i, child in enumerate(np.random.SeedSequence(config.seed).spawn(config.scenes)):
        scene_seed, drop_seed = child.spawn(2)
        out.append(SceneTask(i, config.preset, config.scene, scene_seed, drop_seed, config.ks, config.methods,
                             config.metric, config.drops))
    return out


# ---------------------------------------------------------------------------- predicted only


@dataclass(frozen=True)
class SelectionComparison:
    """The predicted RMS (units) of each method per k on the paper's room, averaged (in MSE) over
    random moving-occluder priors: `make demo`'s answer when there is no session to replay."""

    scene: str
    scenes: int
    k: list[int]
    units: str
    prior_rms: float
    methods: dict[str, dict[str, list[float]]]  # method -> {"predicted_rms": [one per k]}
    elapsed_s: float

    def as_json(self) -> dict:
        return {"scene": self.scene, "scenes": self.scenes, "k": list(self.k), "units": self.units,
                "prior_rms": self.prior_rms, "methods": self.methods, "elapsed_s": self.elapsed_s}


def selection_comparison(scenes: int = 20, seed: int = 0, ks: Sequence[int] = (2, 3, 4, 5, 6, 7),
                         methods: Sequence[str] = SELECTION_METHODS) -> SelectionComparison:
    """Predicted RMS per method and k on the paper's room, over `scenes` random occluder priors."""
    rng = np.random.default_rng(seed)
    mse = {m: np.zeros(len(ks)) for m in methods}
    room = None
    t0 = time.perf_counter()
    for _ in range(scenes):
        scene = paper_fig9_scene(rng)
        room = room or RoomModel.from_scene(scene)  # the cameras and static occluders do not change
        metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
        for m in methods:
            for j, k in enumerate(ks):
                mse[m][j] += select(m, metric, k).mse / scenes
    return SelectionComparison("paper-fig9", scenes, list(ks), "inch",
                               math.sqrt(float(np.trace(paper_fig9_scene().target.cov))),
                               {m: {"predicted_rms": [math.sqrt(v) for v in mse[m]]} for m in methods},
                               time.perf_counter() - t0)
