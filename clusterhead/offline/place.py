"""`clusterhead place`'s driver: the candidate mounts from a file, the search of
`clusterhead.core.placement`, the report on the scene's own metric settings, the plan's plot and
Rerun view."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from camnet.errors import UserError, read_user_text
from camnet.files import atomic_write_bytes
from camnet.scene import Scene, save_scene
from camnet.polygons import point_in_polygon
from clusterhead.core import placement as pl
from clusterhead.core.geometry import DEFAULT_BEARING_RESOLUTION
from clusterhead.core.metric import MetricConfig
from clusterhead.core.quadrature import DEFAULT_POINTS

Parallel = tuple  # (map_chunks, chunks) of `placement.Objective`: a pool's map and its worker count
SERIAL: Parallel = (None, 1)
TARGET_SAMPLES = 48  # M: the expectation's sample (its standard error is printed beside it)
SEARCH_SAMPLES = 24  # the local searches score plans on the first this many samples (the report: on all)
HEAT_MAP_CELLS = 28  # along the room's longer side


@dataclass(frozen=True)
class PlaceSettings:
    n: int
    k: int | None  # None: all n cameras report
    mounts: np.ndarray | None  # candidate mount points (C, 2); None: anywhere on the boundary
    model: pl.PlannedLens
    seed: int = 0
    restarts: int = 3
    samples: int | None = None  # None: TARGET_SAMPLES


@dataclass(frozen=True)
class PlaceResult:
    scene: Scene  # the input scene with the plan's cameras
    plan: pl.Plan
    expected_mse: float
    expected_mse_se: float
    baselines: dict[str, float | None]
    samples: np.ndarray
    k: int  # the cameras selected at each sample (n: all)

    def as_json(self, elapsed_s: float) -> dict[str, Any]:
        return {"units": self.scene.units, "n": self.plan.n, "k": self.k,
                "expected_mse": self.expected_mse, "expected_mse_se": self.expected_mse_se,
                "expected_rms": math.sqrt(self.expected_mse), "baselines": self.baselines,
                "cameras": [{"id": c.id, "position": [float(v) for v in c.position],
                             "theta_deg": math.degrees(c.theta)} for c in self.scene.cameras],
                "target_samples": len(self.samples), "elapsed_s": elapsed_s}


def default_camera_model(scene: Scene, fov: float | None, height: float | None, tilt: float | None) -> pl.PlannedLens:
    """The flags' lens and mount, else the scene's first camera's (the paper's camera without one)."""
    first = scene.cameras[0] if scene.cameras else None
    return pl.PlannedLens(
        fov if fov is not None else (first.fov if first else math.radians(47.0)),
        first.sigma_o if first else 1.0, first.zeta if first else 0.0012,
        height if height is not None else (first.height if first else None),
        tilt if tilt is not None else (first.tilt if first else 0.0))


def read_mounts(path: str | Path, scene: Scene) -> np.ndarray:
    """A file of candidate mounts: one `x, y` (scene units) a line; blank lines and # comments
    skipped. A bad row or a mount outside the room is refused in one line naming it."""
    source = str(path)
    lines = read_user_text(path).splitlines()
    points = []
    for number, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.replace(",", " ").split()
        try:
            xy = [float(v) for v in parts]
        except ValueError:
            xy = []
        if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
            raise UserError(f"expected two numbers x, y (scene units), got {text!r}", source=source,
                            field=f"line {number}")
        if not scene.room.contains(np.array([xy]))[0]:
            raise UserError(f"mount {xy} is outside the room", source=source, field=f"line {number}")
        points.append(xy)
    if not points:
        raise UserError("no mounts in the file (one x, y a line)", source=source)
    return np.array(points, float)


def _planning_config(scene: Scene) -> MetricConfig:
    return MetricConfig(scene.selection.occlusion_model, pl.PLANNING_QUADRATURE_POINTS)


def _report_objective(scene: Scene, model: pl.PlannedLens, samples: np.ndarray, k: int | None,
                      parallel: Parallel) -> pl.Objective:
    config = MetricConfig(scene.selection.occlusion_model, scene.selection.quadrature_points or DEFAULT_POINTS)
    return pl.Objective(scene, model, samples, k, config, DEFAULT_BEARING_RESOLUTION, *parallel)


def _targets(scene: Scene, m: int, rng: np.random.Generator) -> np.ndarray:
    try:
        return pl.sample_targets(scene, m, rng)
    except pl.PlacementError as exc:
        raise UserError(str(exc), source=scene.source, field="target") from None


def place(scene: Scene, settings: PlaceSettings, progress: Callable[[int], object] | None = None,
          parallel: Parallel = SERIAL) -> PlaceResult:
    """Plan `settings.n` cameras for `scene`; the expected MSE of the plan and of the baselines on
    one target sample, on the scene's own metric settings. `parallel`: the samples' pool (the
    numbers are the same with or without it)."""
    k = None if settings.k is None or settings.k >= settings.n else settings.k
    rng = np.random.default_rng(settings.seed)
    samples = _targets(scene, settings.samples or TARGET_SAMPLES, rng)
    objective = pl.Objective(scene, settings.model, samples[:SEARCH_SAMPLES], k, _planning_config(scene),
                             pl.PLANNING_BEARING_RESOLUTION,
                             *parallel)
    boundary = pl.Boundary(scene.room.boundary)
    mounts = pl.Mounts(boundary, settings.mounts)
    even = pl.even_boundary_plan(scene, settings.n)
    starts = []
    if settings.mounts is None:  # the baselines as starts: a plan is never worse than they are where it started
        starts.append(even)
        if len(scene.cameras) == settings.n:
            starts.append(pl.plan_of_cameras(scene.cameras))
    try:
        found = pl.search(objective, mounts, settings.n, settings.restarts, rng, np.asarray(scene.target.mean, float),
                          starts, progress=progress)
    except pl.PlacementError as exc:
        raise UserError(str(exc), field="-n") from None
    report = _report_objective(scene, settings.model, samples, k, parallel)
    # The local searches' results and the baselines they started from, judged on the report's metric
    # (the searches ran on a coarser one), so the plan is never worse than a baseline it started at.
    scored = [(plan, *pl.mean_and_se(report.per_sample(plan))) for plan in [p for p, _ in found] + starts]
    plan, mse, se = min(scored, key=lambda r: r[1])
    baselines: dict[str, float | None] = {"even_boundary": report(even), "scene": None}
    if len(scene.cameras) == settings.n:
        baselines["scene"] = report.mean_of_cameras(scene.cameras)
    out = pl.scene_with_plan(scene, plan, settings.model)
    out = replace(out, selection=replace(out.selection, k=k or settings.n))  # what it was planned for
    return PlaceResult(out, plan, mse, se, baselines, samples, k or settings.n)


def evaluate(scene: Scene, k: int | None, seed: int = 0, samples: int | None = None,
             parallel: Parallel = SERIAL) -> PlaceResult:
    """A scene's own cameras scored as `place` scores a plan, on a fresh target sample (another
    stream of the seed than the plan's): what the printed expected MSE is checked against."""
    n = len(scene.cameras)
    k = None if k is None or k >= n else k
    points = _targets(scene, samples or TARGET_SAMPLES, np.random.default_rng([seed, 1]))
    model = default_camera_model(scene, None, None, None)
    report = _report_objective(scene, model, points, k, parallel)
    mse, se = pl.mean_and_se(report.per_sample_cameras(scene.cameras))
    baselines: dict[str, float | None] = {"even_boundary": report(pl.even_boundary_plan(scene, n)), "scene": mse}
    return PlaceResult(scene, pl.plan_of_cameras(scene.cameras), mse, se, baselines, points, k or n)


def heat_map(result: PlaceResult, model: pl.PlannedLens,
             parallel: Parallel = SERIAL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expected RMS (units) over a grid of the floor: at each cell the MSE with the prior re-centred
    there (planning settings); NaN outside the room and inside static occluders."""
    scene = result.scene
    lo, hi = scene.room.boundary.min(0), scene.room.boundary.max(0)
    step = float((hi - lo).max()) / HEAT_MAP_CELLS
    xs = np.arange(lo[0] + step / 2, hi[0], step)
    ys = np.arange(lo[1] + step / 2, hi[1], step)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    inside = point_in_polygon(pts, scene.room.boundary)
    for occ in scene.static_occluders:
        inside &= ~point_in_polygon(pts, occ.polygon)
    objective = pl.Objective(scene, model, pts[inside], result.k, _planning_config(scene),
                             pl.PLANNING_BEARING_RESOLUTION, *parallel)
    values = np.full(len(pts), np.nan)
    values[inside] = np.sqrt(objective.per_sample(result.plan))
    return xs, ys, values.reshape(gx.shape)


def write_outputs(result: PlaceResult, model: pl.PlannedLens, out: Path, rerun_sink: str | None,
                  parallel: Parallel = SERIAL) -> Path:
    """OUT.toml (atomically), OUT.png beside it, and the Rerun view when asked; returns the PNG's path."""
    save_scene(result.scene, out, header=f"Cameras planned by `clusterhead place`: expected RMS "
                                         f"{math.sqrt(result.expected_mse):.4g} {result.scene.units}.")
    grid = heat_map(result, model, parallel)
    png = out.with_suffix(".png")
    atomic_write_bytes(png, plan_png(result, grid))
    if rerun_sink is not None:
        log_plan(result, grid, rerun_sink)
    return png


def plan_png(result: PlaceResult, grid: tuple[np.ndarray, np.ndarray, np.ndarray]) -> bytes:
    """The room, its occluders, the cameras with their FOVs and the expected RMS as a heat map."""
    import matplotlib  # ~0.3 s to import: only when a plot is written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    scene = result.scene
    xs, ys, rms = grid
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    mesh = ax.pcolormesh(xs, ys, rms, shading="nearest", cmap="magma_r")
    fig.colorbar(mesh, ax=ax, label=f"expected RMS error ({scene.units})")
    walls = np.vstack([scene.room.boundary, scene.room.boundary[:1]])
    ax.plot(walls[:, 0], walls[:, 1], "k-", lw=1.5)
    for occ in scene.static_occluders:
        ax.fill(occ.polygon[:, 0], occ.polygon[:, 1], color="0.35")
    reach = 0.25 * float(np.ptp(scene.room.boundary, axis=0).max())
    for cam in scene.cameras:
        cone = [cam.position + reach * np.array([math.cos(a), math.sin(a)])
                for a in np.linspace(cam.theta - cam.fov / 2, cam.theta + cam.fov / 2, 12)]
        cone = np.vstack([cam.position, *cone, cam.position])
        ax.plot(cone[:, 0], cone[:, 1], "-", color="tab:blue", lw=0.8)
        ax.plot(*cam.position, "o", color="tab:blue")
        ax.annotate(cam.id, cam.position, fontsize=7, xytext=(3, 3), textcoords="offset points")
    lo, hi = scene.room.boundary.min(0), scene.room.boundary.max(0)
    margin = 0.04 * float((hi - lo).max())
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_aspect("equal")
    ax.set_title(f"{scene.room.name}: {result.plan.n} cameras, k = {result.k}, expected RMS "
                 f"{math.sqrt(result.expected_mse):.3g} {scene.units}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def log_plan(result: PlaceResult, grid: tuple[np.ndarray, np.ndarray, np.ndarray], sink: str) -> None:
    """The plan in Rerun: the room view of `clusterhead.views` and the heat map as coloured points."""
    import rerun as rr  # ~0.5 s to import: only for --rerun

    from clusterhead.views.viz import RoomViz  # imports rerun: only for --rerun

    xs, ys, rms = grid
    gx, gy = np.meshgrid(xs, ys)
    ok = np.isfinite(rms)
    scaled = (rms[ok] - np.nanmin(rms)) / max(float(np.nanmax(rms) - np.nanmin(rms)), 1e-12)
    colours = np.column_stack([255 * scaled, 80 * (1 - scaled), 255 * (1 - scaled)]).astype(np.uint8)
    viz = RoomViz(result.scene, sink)
    try:
        viz.log_priors(result.scene.target, result.scene.moving_occluders.priors)
        viz.rec.log("map/room/expected_rms", rr.Points2D(np.column_stack([gx[ok], gy[ok]]), colors=colours,
                                                         radii=[float(xs[1] - xs[0]) / 2 if len(xs) > 1 else 1.0],
                                                         draw_order=0.2), static=True)
        viz.log_event(f"expected RMS {math.sqrt(result.expected_mse):.4g} {result.scene.units} "
                      f"(even boundary {math.sqrt(result.baselines['even_boundary']):.4g})")
    finally:
        viz.close()
