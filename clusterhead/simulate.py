"""`clusterhead simulate`: the paper's simulation study (section 3.1, Fig. 6) and its experiment
set-up (section 3.2, Fig. 9, simulated) as one command.

For each random scene: select k cameras with each method and each k; drop the target and the
moving occluders from their priors `drops` times (the same drops and the same measurement noise
for every method: common random numbers, so differences between methods are not sampling
noise); decide the true visibility geometrically (FOV, static occluders, discs); simulate the
measurements of eq. (1); localize with the paper's linear estimator and with the
visibility-aware one; record the RMS errors, the RMS the metric predicts, and whether greedy
chose the same subset as the optimum.

Scene i is drawn from `SeedSequence(seed).spawn(scenes)[i]`, so the numbers depend on the seed
only, not on the number of worker processes. Reporting (table, JSON, plot) is in
`clusterhead.simulate_report`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from camnet.errors import UserError
from clusterhead.core.geometry import RoomModel, true_visibility
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric, solve_psd
from camnet.presets import PRESETS, preset_scene
from camnet.scene import GaussianPrior, Scene
from clusterhead.core.selection import METHODS, select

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


@dataclass
class SceneResult:
    """One scene's numbers; arrays are indexed [k position] per method."""

    index: int
    camera_ids: tuple[str, ...]
    units: str
    prior_mse: float  # tr(Sigma_x): the error of predicting the prior mean
    cameras: dict[str, list[tuple[int, ...]]] = field(default_factory=dict)  # scene indices, order chosen
    predicted_mse: dict[str, np.ndarray] = field(default_factory=dict)  # MSE(S) of the metric
    mse: dict[str, np.ndarray] = field(default_factory=dict)  # paper's linear estimator, empirical
    mse_se: dict[str, np.ndarray] = field(default_factory=dict)  # Monte-Carlo standard error of `mse`
    mse_visibility_aware: dict[str, np.ndarray] = field(default_factory=dict)
    seen_fraction: dict[str, np.ndarray] = field(default_factory=dict)  # of the selected cameras
    selection_s: dict[str, np.ndarray] = field(default_factory=dict)  # wall time of the selector
    setup_s: float = 0.0  # room model and metric
    monte_carlo_s: float = 0.0  # drops, visibility, localization

    def rms(self, method: str) -> np.ndarray:
        return np.sqrt(self.mse[method])


@dataclass
class SimulationResult:
    config: SimulationConfig
    scenes: list[SceneResult]
    elapsed_s: float
    workers: int


# ---------------------------------------------------------------------------- one scene


def sample_gaussian(rng: np.random.Generator, prior: GaussianPrior, n: int) -> np.ndarray:
    """n draws (n, 2) of a 2-D Gaussian whose covariance may be singular."""
    w, v = np.linalg.eigh(np.asarray(prior.cov, float))
    root = v * np.sqrt(np.maximum(w, 0.0))
    return np.asarray(prior.mean, float) + rng.standard_normal((n, 2)) @ root.T


@dataclass(frozen=True)
class _Subset:
    """What localizing with one camera subset needs, computed once per scene."""

    cameras: np.ndarray  # scene indices
    columns: np.ndarray  # positions of `cameras` among the simulated cameras
    a: np.ndarray  # (k, 2)
    sigma: np.ndarray  # (k,) noise standard deviation
    gain: np.ndarray  # (k, 2) Sigma_z^-1 Sigma_xz^T of the paper's estimator
    rho: np.ndarray  # (k,) visibility-weighted mean offsets


def _subset(metric: Metric, cameras: Sequence[int], columns: np.ndarray) -> _Subset:
    idx = np.asarray(cameras, int)
    gain = solve_psd(metric.z_covariance(idx), metric.cross_covariance(idx))
    return _Subset(idx, columns, metric.room.cameras.a[idx], np.sqrt(metric.noise_variance[idx]), gain,
                   metric.z_mean_offset(idx))


def localization_errors(sub: _Subset, offsets: np.ndarray, seen: np.ndarray, noise: np.ndarray,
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
    """Monte-Carlo MSE of the paper's linear estimator for one subset, with true geometric
    occlusion: the quantity the metric predicts (used to check it)."""
    idx = np.asarray(subset, int)
    offsets = sample_gaussian(rng, scene.target, drops) - np.asarray(scene.target.mean, float)
    priors = scene.moving_occluders.priors
    occluders = (np.stack([sample_gaussian(rng, p, drops) for p in priors], axis=1) if priors
                 else np.zeros((drops, 0, 2)))
    seen = true_visibility(room, offsets + scene.target.mean, occluders, scene.moving_occluders.diameter, idx)
    noise = rng.standard_normal((drops, len(idx)))
    prior_information = np.linalg.inv(np.asarray(scene.target.cov, float))
    linear, _ = localization_errors(_subset(metric, idx, np.arange(len(idx))), offsets, seen, noise, prior_information)
    return float(linear.mean())


def simulate_scene(index: int, scene: Scene, drop_seed: np.random.SeedSequence, ks: Sequence[int],
                   methods: Sequence[str], metric_config: MetricConfig, drops: int) -> SceneResult:
    """Select with every method and k, then Monte-Carlo the localization error of each subset."""
    t0 = time.perf_counter()
    room = RoomModel(scene)
    mo = scene.moving_occluders
    metric = prepare_metric(room, scene.target, mo.priors, mo.diameter, metric_config)
    result = SceneResult(index, tuple(c.id for c in scene.cameras), scene.units, metric.prior_trace)
    result.setup_s = time.perf_counter() - t0
    for method in methods:
        picks, times = [], []
        for k in ks:
            sel = select(method, metric, k)
            picks.append(tuple(int(c) for c in sel.cameras))
            times.append(sel.elapsed_s)
        result.cameras[method] = picks
        result.selection_s[method] = np.array(times)

    # Decide visibility only for the cameras some method picked. The random stream (target,
    # occluders, one noise draw per camera of the scene) does not depend on the picks, so a
    # method's numbers do not depend on which other methods or k were asked for.
    simulated = np.array(sorted({c for picks in result.cameras.values() for s in picks for c in s}), int)
    column = {int(c): i for i, c in enumerate(simulated)}
    subsets: dict[tuple[int, ...], _Subset] = {}
    for picks in result.cameras.values():
        for s in picks:
            key = tuple(sorted(s))  # the estimate does not depend on the order chosen
            if key not in subsets:
                subsets[key] = _subset(metric, key, np.array([column[c] for c in key], int))

    t0 = time.perf_counter()
    rng = np.random.default_rng(drop_seed)
    mean = np.asarray(scene.target.mean, float)
    try:
        prior_information = np.linalg.inv(np.asarray(scene.target.cov, float))
    except np.linalg.LinAlgError:
        raise UserError("the target prior's covariance is singular: nothing to simulate",
                        source=str(scene.source), field="target.cov") from None
    sums = {key: np.zeros(4) for key in subsets}  # sum e^2, sum e^4, sum e_va^2, sum seen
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

    for method, picks in result.cameras.items():
        acc = np.array([sums[tuple(sorted(s))] for s in picks])  # (len(ks), 4)
        mse = acc[:, 0] / drops
        var = np.maximum(acc[:, 1] / drops - mse**2, 0.0)
        result.mse[method] = mse
        result.mse_se[method] = np.sqrt(var / max(drops - 1, 1))
        result.mse_visibility_aware[method] = acc[:, 2] / drops
        result.seen_fraction[method] = acc[:, 3] / drops
        result.predicted_mse[method] = np.array([metric.mse(s) for s in picks])
    result.monte_carlo_s = time.perf_counter() - t0
    return result


# ---------------------------------------------------------------------------- many scenes


@dataclass(frozen=True)
class _Task:
    index: int
    preset: str | None
    scene: Scene | None
    scene_seed: np.random.SeedSequence
    drop_seed: np.random.SeedSequence
    ks: tuple[int, ...]
    methods: tuple[str, ...]
    metric: MetricConfig
    drops: int


def _run_task(task: _Task) -> SceneResult:
    scene = task.scene if task.scene is not None else preset_scene(task.preset, np.random.default_rng(task.scene_seed))
    return simulate_scene(task.index, scene, task.drop_seed, task.ks, task.methods, task.metric, task.drops)


def tasks(config: SimulationConfig) -> list[_Task]:
    """One task per scene, each with its own seeds: scene i's numbers depend on (seed, i) only."""
    out = []
    for i, child in enumerate(np.random.SeedSequence(config.seed).spawn(config.scenes)):
        scene_seed, drop_seed = child.spawn(2)
        out.append(_Task(i, config.preset, config.scene, scene_seed, drop_seed, config.ks, config.methods,
                         config.metric, config.drops))
    return out


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Workers inherit one BLAS/OpenMP thread each: the pool itself fills the cores."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    os.environ.update({n: "1" for n in names})
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def run_simulation(config: SimulationConfig, workers: int | None = None,
                   progress: Callable[[int], None] | None = None) -> SimulationResult:
    """Run every scene of `config` on `workers` processes (default: all cores; 1: in this process).

    `progress(n)` is called as scenes finish. Results are in scene order whatever the workers.
    Workers are spawned processes, so a script calling this with workers > 1 needs the usual
    `if __name__ == "__main__":` guard.
    """
    t0 = time.perf_counter()
    todo = tasks(config)
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    results: list[SceneResult | None] = [None] * len(todo)
    if workers == 1:
        for task in todo:
            results[task.index] = _run_task(task)
            if progress:
                progress(1)
    else:
        import multiprocessing

        with _single_threaded_children():
            pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_worker_init)
            try:
                pending: set[Future] = {pool.submit(_run_task, task) for task in todo}
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        r = fut.result()
                        results[r.index] = r
                        if progress:
                            progress(1)
            except BaseException:  # Ctrl-C or a failed scene: stop now, not after the running scenes
                workers_alive = list((getattr(pool, "_processes", None) or {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                for proc in workers_alive:
                    proc.terminate()
                raise
            pool.shutdown(wait=True)
    return SimulationResult(config, [r for r in results if r is not None], time.perf_counter() - t0, workers)


# ---------------------------------------------------------------------------- command line


def parse_ks(text: str, n_cameras: int) -> tuple[int, ...]:
    """'3-9', '2,4,6', '5' or a mix ('2-4,7') -> sorted unique subset sizes, each in 1..n_cameras."""
    ks: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            if "-" in part:
                lo_s, hi_s = part.split("-", 1)
                lo, hi = int(lo_s), int(hi_s)
                if lo > hi:
                    raise UserError(f"empty range {part!r} (write LOW-HIGH)", source="--k")
                ks.update(range(lo, hi + 1))
            else:
                ks.add(int(part))
        except ValueError:
            raise UserError(f"expected sizes like 3-9 or 2,4,6, got {text!r}", source="--k") from None
    if not ks:
        raise UserError(f"expected sizes like 3-9 or 2,4,6, got {text!r}", source="--k")
    bad = [k for k in sorted(ks) if not 1 <= k <= n_cameras]
    if bad:
        raise UserError(f"k = {bad[0]} is outside 1..{n_cameras} (the number of cameras)", source="--k")
    return tuple(sorted(ks))


def parse_methods(text: str) -> tuple[str, ...]:
    out: list[str] = []
    for m in (p.strip() for p in text.split(",")):
        if not m:
            continue
        if m not in METHODS:
            raise UserError(f"unknown method {m!r} (expected some of {', '.join(METHODS)})", source="--methods")
        if m not in out:
            out.append(m)
    if not out:
        raise UserError(f"give at least one of {', '.join(METHODS)}", source="--methods")
    return tuple(out)


def _positive(value: int | None, flag: str) -> None:
    if value is not None and value < 1:
        raise UserError(f"must be >= 1, got {value}", source=flag)


def _output_path(path: str | None, flag: str, suffixes: tuple[str, ...]) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise UserError(f"{path}: expected a file name ending in {' or '.join(suffixes)}", source=flag)
    if p.exists() and p.is_dir():
        raise UserError(f"{path} is a directory", source=flag)
    return p


def config_from_args(args) -> SimulationConfig:
    """Validate the flags (UserError: one line, exit 2) and build the configuration."""
    from clusterhead.cli import check_quadrature_points
    from clusterhead.core.quadrature import DEFAULT_POINTS

    for flag in ("scenes", "drops", "workers"):
        _positive(getattr(args, flag), f"--{flag}")
    check_quadrature_points(args.quadrature_points)
    if args.scene is not None:
        from camnet.scene import load_scene

        scene = load_scene(args.scene)
        if args.scenes not in (None, 1):
            raise UserError("a scene file is one scene (its own priors); --scenes is for the presets",
                            source="--scenes")
        n = len(scene.cameras)
        ks = parse_ks(args.k, n) if args.k else tuple(range(min(2, n), min(7, n) + 1))
        model = args.occlusion_model or scene.selection.occlusion_model
        points = args.quadrature_points or scene.selection.quadrature_points or DEFAULT_POINTS
        return SimulationConfig(None, scene, 1, args.drops or SCENE_FILE_DROPS, ks, parse_methods(args.methods),
                                args.seed, MetricConfig(model, points))
    scenes, drops, default_ks = PRESET_DEFAULTS[args.preset]
    n = len(preset_scene(args.preset, np.random.default_rng(0)).cameras)
    ks = parse_ks(args.k, n) if args.k else default_ks
    config = MetricConfig(args.occlusion_model or "exact", args.quadrature_points or DEFAULT_POINTS)
    return SimulationConfig(args.preset, None, args.scenes or scenes, args.drops or drops, ks,
                            parse_methods(args.methods), args.seed, config)


def cmd_simulate(args) -> int:
    from camnet.files import atomic_write_text
    from clusterhead.simulate_report import format_report, plot_png, summary_json

    json_path = _output_path(args.json, "--json", (".json",))
    plot_path = _output_path(args.plot, "--plot", (".png",))
    config = config_from_args(args)
    from tqdm import tqdm

    bar = tqdm(total=config.scenes, desc=f"simulate {config.label}", unit="scene", file=sys.stderr,
               disable=None if not args.quiet else True, leave=False)
    try:
        result = run_simulation(config, args.workers, bar.update)
    finally:
        bar.close()
    summary = summary_json(result)
    if not args.quiet:
        print(format_report(summary))
    if json_path:
        import json

        atomic_write_text(json_path, json.dumps(summary, indent=1) + "\n")
    if plot_path:
        from camnet.files import atomic_write_bytes

        atomic_write_bytes(plot_path, plot_png(summary))
    return 0


def _one_line_errors(parser: argparse.ArgumentParser) -> None:
    """Flag errors (bad type, missing --preset/--scene) as one `error:` line with exit code 2."""

    def error(message: str):
        raise UserError(message, source="clusterhead simulate")

    parser.error = error  # type: ignore[method-assign]


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate", help="reproduce the paper's simulation study (Fig. 6) or experiment set-up (Fig. 9)",
        description="Monte-Carlo comparison of the selection methods: RMS localization error vs k, "
                    "measured with true geometric occlusions and predicted by the metric.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", choices=PRESETS, help="paper-fig6 (section 3.1) or paper-fig9 (section 3.2 set-up)")
    src.add_argument("--scene", metavar="SCENE.toml", help="your own room: one scene, priors from the file")
    p.add_argument("--scenes", type=int, default=None,
                   help="random scenes (fig6: 20, fig9: 100; a scene file is one scene)")
    p.add_argument("--drops", type=int, default=None,
                   help="target/occluder drops per scene (fig6: 5000, fig9: 1000, scene file: 5000)")
    p.add_argument("--k", default=None, metavar="K",
                   help="subset sizes: 3-9, 2,4,6 or a mix (fig6: 3-9, fig9 and scene files: 2-7)")
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated (default {','.join(METHODS)})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0); same seed, same numbers")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--occlusion-model", choices=("exact", "paper"), default=None,
                   help="the metric's moving-occluder model (default: exact, or the scene's [selection])")
    p.add_argument("--quadrature-points", type=int, default=None, help="metric quadrature size (default: converged)")
    p.add_argument("--json", metavar="OUT.json", default=None, help="write the results as JSON")
    p.add_argument("--plot", metavar="OUT.png", default=None, help="write a plot like the paper's Fig. 6")
    p.add_argument("--quiet", action="store_true", help="no table and no progress bar")
    p.set_defaults(func=cmd_simulate)
    _one_line_errors(p)
    return p
