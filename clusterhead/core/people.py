"""Several people from the runs the nodes send: occupancy of a floor grid (docs/math-people.md, section 9).

The generative model, Fleuret et al.'s Probabilistic Occupancy Map (PAMI 2008) brought down to the
1-D scan-line: a person is a vertical cylinder (the scene's `[people]` radius and height) standing
on a floor cell; in each camera that sees the cell it covers a column interval, and its feet are at
one image row. A camera's foreground columns should be the union of the intervals of the people it
sees; each run's bottom row the foot row of its lowest person, and its left and right ends the
outermost silhouette edges of the people in it. The set of occupied cells is the one of least
mismatch cost (background covered, foreground unexplained, foot rows and run ends missed, a price
per person), found by a lazy greedy and passes of moves, compiled (clusterhead.core.people_kernel).
Pure, no I/O; the grid's projections are computed once per scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from camnet.camera import PinholeCamera
from camnet.errors import UserError
from camnet.scene import Scene
from clusterhead.core import people_kernel as kernel

RunWithFoot = tuple[float, float, "float | None"]  # (start, end) columns px, end exclusive; bottom row px or None
MAX_PEOPLE = 512  # per frame: a bound of the search, far above any room's crowd


@dataclass(frozen=True)
class DetectorConfig:
    """The cost's weights; defaults tuned on WILDTRACK's even half (docs/results.md, "Several people").

    `background_cost` per pixel of a person's silhouette core on background columns,
    `unexplained_cost` per foreground pixel no silhouette covers; `foot_cost` times the squared
    foot-row residual in units of `foot_tolerance` (a fraction of the person's height in pixels,
    at least 2 px), capped at `foot_cap`; `edge_cost` the same for a run's two ends against its
    outermost people's silhouette edges (`edge_tolerance`: a fraction of the width). A person costs
    `min_gain`: a cell is added while it lowers the rest by more than that. `grid_step` is the
    cell size as a fraction of the radius, `column_bin_px` the column resolution; the silhouette
    explains foreground out to `outer_radius` radii and is charged for background inside 1 radius.
    Two people are at least `separation` radii apart; `refine_passes` passes of moves (each person
    put back on the best free cell within `move_radius` radii) follow the greedy. A track's
    prediction (`detect(..., priors=)`) lowers a person's price by up to `prior_gain`.
    """

    background_cost: float = 0.2
    unexplained_cost: float = 0.01875
    foot_cost: float = 2.0
    foot_tolerance: float = 0.01
    foot_cap: float = 4.0
    edge_cost: float = 0.5
    edge_tolerance: float = 0.1
    edge_cap: float = 4.0
    min_gain: float = 5.0
    grid_step: float = 0.4
    column_bin_px: float = 4.0
    separation: float = 1.6
    outer_radius: float = 1.0
    refine_passes: int = 0
    move_radius: float = 1.2
    prior_gain: float = 3.0


@dataclass(frozen=True)
class DetectedPerson:
    """One detected person: floor position (scene units) and its covariance (scene units²)."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)
    gain: float  # its evidence: what the cost would rise by without it, the others kept (dimensionless)
    cameras: tuple[int, ...]  # scene indices of the cameras whose runs it explains


@dataclass(frozen=True)
class _Tables:
    """Every camera's view of every grid cell, (C, G): silhouette bins [lo, hi) of the core (1 radius)
    and of the outer silhouette, the centre bin, foot row, height and core edges in pixels, seen."""

    lo_core: np.ndarray
    hi_core: np.ndarray
    lo_outer: np.ndarray
    hi_outer: np.ndarray
    col: np.ndarray
    seen: np.ndarray
    foot: np.ndarray
    height_px: np.ndarray
    left: np.ndarray
    right: np.ndarray


class PeopleDetector:
    """Floor positions of the people explaining one frame's runs from any subset of the scene's cameras."""

    def __init__(self, scene: Scene, area: tuple[float, float, float, float] | None = None,
                 config: DetectorConfig | None = None):
        """`area` (xmin, xmax, ymin, ymax; scene units): where people are looked for (default the room's bounds)."""
        self.scene = scene
        self.config = config or DetectorConfig()
        model = scene.people
        self.radius, self.height = float(model.radius), float(model.height)
        if area is None:
            b = scene.room.boundary
            area = (float(b[:, 0].min()), float(b[:, 0].max()), float(b[:, 1].min()), float(b[:, 1].max()))
        step = self.config.grid_step * self.radius
        xs = np.arange(area[0] + step / 2, area[1], step)
        ys = np.arange(area[2] + step / 2, area[3], step)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        cells = np.column_stack([gx.ravel(), gy.ravel()])
        inside = scene.room.contains(cells)
        self.cells = np.ascontiguousarray(cells[inside])
        self._grid_origin, self._grid_shape = (float(xs[0]) if len(xs) else 0.0, float(ys[0]) if len(ys) else 0.0), \
            (len(xs), len(ys))
        self._cell_of = np.full(len(cells), -1, np.int64)  # grid (ix * ny + iy) -> cell index, -1 outside the room
        self._cell_of[np.flatnonzero(inside)] = np.arange(int(inside.sum()))
        self.step = step
        self.bins = [int(math.ceil(c.intrinsics.width / self.config.column_bin_px)) if c.intrinsics else 1
                     for c in scene.cameras]
        self._tables = self._project_cells()
        self._weights = self._weight_vector()

    # ------------------------------------------------------------------ the grid, once per scene

    def _project_cells(self) -> _Tables:
        per_camera = [self._camera_table(i) for i in range(len(self.scene.cameras))]
        return _Tables(*(np.ascontiguousarray(np.stack([t[k] for t in per_camera])) for k in range(10)))

    def _camera_table(self, index: int) -> tuple[np.ndarray, ...]:
        cam = self.scene.cameras[index]
        if cam.intrinsics is None or cam.height is None:
            raise UserError(f"camera {cam.id!r} needs intrinsics and a height to see people",
                            source=self.scene.source, field=f"cameras[{index}]")
        model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
        width, height = cam.intrinsics.width, cam.intrinsics.height
        binw, bins = self.config.column_bin_px, self.bins[index]
        feet, feet_depth = model.project(np.column_stack([self.cells, np.zeros(len(self.cells))]))
        head, head_depth = model.project(np.column_stack([self.cells, np.full(len(self.cells), self.height)]))
        seen = (feet_depth > 1e-6) & (head_depth > 1e-6) & (head[:, 1] < height) & (feet[:, 1] > 0)
        edges = []
        for radius in (self.radius, self.radius * self.config.outer_radius):
            left, right, ok = self._silhouette(model, radius)
            left, right = np.clip(left, 0, width), np.clip(right, 0, width)
            seen &= ok & (right - left >= 1.0)
            lo = np.clip(np.floor(left / binw).astype(np.int64), 0, bins - 1)
            hi = np.clip(np.maximum(np.ceil(right / binw).astype(np.int64), lo + 1), 1, bins)
            edges.append((lo, hi, left, right))
        (lo_c, hi_c, left, right), (lo_o, hi_o, _, _) = edges
        col = np.clip(((left + right) / 2 / binw).astype(np.int64), 0, bins - 1)
        return (lo_c, hi_c, lo_o, hi_o, col, seen, np.minimum(feet[:, 1], height - 1.0),
                np.maximum(feet[:, 1] - head[:, 1], 1.0), left, right)

    def _silhouette(self, model: PinholeCamera, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cylinder's column extent: its two rims' projections, 8 points each."""
        cols, ok = [], np.ones(len(self.cells), bool)
        for angle in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
            ring = self.cells + radius * np.array([math.cos(angle), math.sin(angle)])
            for z in (0.0, self.height):
                uv, depth = model.project(np.column_stack([ring, np.full(len(self.cells), z)]))
                cols.append(uv[:, 0])
                ok &= depth > 1e-6
        cols = np.array(cols)
        return cols.min(axis=0), cols.max(axis=0), ok

    def _weight_vector(self) -> np.ndarray:
        cfg, w = self.config, np.zeros(kernel.N_WEIGHTS)
        w[kernel.BACKGROUND] = cfg.background_cost * cfg.column_bin_px
        w[kernel.UNEXPLAINED] = cfg.unexplained_cost * cfg.column_bin_px
        w[kernel.FOOT], w[kernel.FOOT_TOL], w[kernel.FOOT_CAP] = cfg.foot_cost, cfg.foot_tolerance, cfg.foot_cap
        w[kernel.EDGE], w[kernel.EDGE_TOL], w[kernel.EDGE_CAP] = cfg.edge_cost, cfg.edge_tolerance, cfg.edge_cap
        w[kernel.PERSON] = cfg.min_gain
        w[kernel.SEPARATION] = cfg.separation * self.radius
        w[kernel.MOVE_RADIUS] = cfg.move_radius * self.radius
        w[kernel.PASSES] = cfg.refine_passes
        return w

    # ------------------------------------------------------------------ one frame

    def detect(self, runs: Mapping[int, Sequence[RunWithFoot]],
               priors: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> list[DetectedPerson]:
        """People of one frame; `runs`: scene camera index -> every foreground run of that camera
        (a camera not in it did not report; one with an empty list saw nobody). `priors`: the
        tracks' predicted (mean, cov) floor positions, which make a person cheaper where one is
        expected (`prior_gain`)."""
        fg, run_of_bin, ends, active = self._frame(runs)
        t = self._tables
        bonus = self._prior_bonus(priors)
        chosen, evidence = kernel.solve(fg, run_of_bin, ends, active, t.lo_core, t.hi_core, t.lo_outer, t.hi_outer,
                                        t.col, t.seen, t.foot, t.height_px, t.left, t.right, self.cells, bonus,
                                        self._weights, MAX_PEOPLE)
        cov = self._cov()
        return [DetectedPerson(self.cells[g].copy(), cov.copy(), float(e),
                               tuple(int(c) for c in np.flatnonzero(active & t.seen[:, g])))
                for g, e in zip(chosen, evidence)]

    def _frame(self, runs: Mapping[int, Sequence[RunWithFoot]]):
        """The kernel's per-frame arrays: foreground bins, each bin's run, the runs' (left, right,
        bottom) pixels (bottom NaN when unknown), and which cameras reported."""
        n_cams, n_bins = len(self.scene.cameras), max(self.bins)
        binw = self.config.column_bin_px
        fg = np.zeros((n_cams, n_bins), np.bool_)
        run_of_bin = np.full((n_cams, n_bins), -1, np.int64)
        ends = np.full((n_cams, max([len(r) for r in runs.values()] + [1]), 3), np.nan)
        active = np.zeros(n_cams, np.bool_)
        for c, camera_runs in runs.items():
            active[c] = True
            width = self.scene.cameras[c].intrinsics.width
            for j, run in enumerate(camera_runs):
                start, end = float(run[0]), float(run[1])
                if not (0 <= start < end <= width):
                    raise UserError(f"camera {self.scene.cameras[c].id!r}: run [{start:g}, {end:g}) is outside "
                                    f"its image (0 to {width:g} px)")
                a, b = int(start // binw), min(int(math.ceil(end / binw)), self.bins[c])
                fg[c, a:b] = True
                run_of_bin[c, a:b] = j
                ends[c, j, 0], ends[c, j, 1] = start, end
                if len(run) > 2 and run[2] is not None:
                    ends[c, j, 2] = float(run[2])
        return fg, run_of_bin, ends, active

    def _prior_bonus(self, priors: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Per cell: `prior_gain` × the largest prior density there relative to its peak (3-sigma
        windows), faded for a prior wider than a person's footprint (sqrt det cov > (2 r)²): a
        track unseen for long says little about where its person is now."""
        bonus = np.zeros(len(self.cells))
        gain = self.config.prior_gain
        if gain <= 0 or not priors:
            return bonus
        means = np.array([m for m, _ in priors], float).reshape(-1, 2)
        covs = np.array([c for _, c in priors], float).reshape(-1, 2, 2) + np.eye(2) * (self.step ** 2 / 12.0)
        dets = np.maximum(covs[:, 0, 0] * covs[:, 1, 1] - covs[:, 0, 1] * covs[:, 1, 0], 1e-12)
        inv = np.stack([np.stack([covs[:, 1, 1], -covs[:, 0, 1]], -1), np.stack([-covs[:, 1, 0], covs[:, 0, 0]], -1)],
                       1) / dets[:, None, None]
        halves = 3.0 * np.sqrt(np.stack([covs[:, 0, 0], covs[:, 1, 1]], -1))
        gains = gain * np.minimum(1.0, (2.0 * self.radius) ** 2 / np.sqrt(dets))
        (nx, ny), (x0, y0) = self._grid_shape, self._grid_origin
        kernel.prior_bonus(self._cell_of, nx, ny, x0, y0, self.step, self.cells, means, inv, halves, gains, bonus)
        return bonus

    def views(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """How every camera sees a person standing at each of `points` ((T, 2), scene units), from
        the nearest grid cell: (seen, left px, right px, foot row px), each (C, T); a point off the
        grid is seen by no camera."""
        pts = np.asarray(points, float).reshape(-1, 2)
        nx, ny = self._grid_shape
        ix = np.rint((pts[:, 0] - self._grid_origin[0]) / self.step).astype(np.int64)
        iy = np.rint((pts[:, 1] - self._grid_origin[1]) / self.step).astype(np.int64)
        on = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        cell = np.full(len(pts), -1, np.int64)
        cell[on] = self._cell_of[ix[on] * ny + iy[on]]
        g = np.maximum(cell, 0)
        t = self._tables
        return t.seen[:, g] & (cell >= 0)[None, :], t.left[:, g], t.right[:, g], t.foot[:, g]

    def _cov(self) -> np.ndarray:
        """A detection's covariance: the grid's quantization plus a fraction of the radius (the
        cylinder's axis is not the feet's midpoint): an approximation, docs/math-people.md section 9."""
        s2 = self.step ** 2 / 12.0 + (0.25 * self.radius) ** 2
        return np.eye(2) * s2
