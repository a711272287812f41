"""Several people from the runs the nodes send: occupancy of a floor grid, greedy (docs/math.md, section 9).

The generative model, Fleuret et al.'s Probabilistic Occupancy Map (PAMI 2008) brought down to the
1-D scan-line: a person is a vertical cylinder (the scene's `[people]` radius and height) standing
on a floor cell; in each camera that sees the cell it covers a column interval, and its feet are at
one image row. A camera's foreground columns should be the union of the intervals of the people
it sees, and each run's bottom row the foot row of the nearest (lowest in the image) person in it.
The set of occupied cells is found greedily: add the cell that lowers the mismatch cost most
(predicted foreground on background columns, foreground nobody explains, a run's bottom row far
from its lowest person's feet), stop when no cell lowers it by more than a threshold. Pure numpy,
no I/O; the grid's projections are computed once per scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from camnet.camera import PinholeCamera
from camnet.errors import UserError
from camnet.scene import Scene

RunWithFoot = tuple[float, float, "float | None"]  # (start, end) columns px, end exclusive; bottom row px or None


@dataclass(frozen=True)
class DetectorConfig:
    """The greedy's weights; defaults tuned on WILDTRACK's even half (docs/results.md).

    Costs are per person width in a camera: `background_cost` per covered background column,
    `unexplained_cost` per foreground column left unexplained, `foot_cost` times the squared foot-row
    residual in units of `foot_tolerance` (a fraction of the person's height in pixels), capped at
    `foot_cap`. A cell is added while it lowers the cost by more than `min_gain`. `grid_step` is
    the cell size as a fraction of the radius; `column_bin_px` the column resolution of the match.
    """

    background_cost: float = 2.0
    unexplained_cost: float = 1.0
    foot_cost: float = 1.0
    foot_tolerance: float = 0.01
    foot_cap: float = 4.0
    min_gain: float = 1.5
    grid_step: float = 0.4
    column_bin_px: float = 4.0
    separation: float = 1.6  # minimum distance of two people, in radii


@dataclass(frozen=True)
class DetectedPerson:
    """One detected person: floor position (scene units) and its covariance (scene units²)."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)
    gain: float  # the cost its addition removed (evidence, dimensionless)
    cameras: tuple[int, ...]  # scene indices of the cameras whose runs it explains


@dataclass(frozen=True)
class _CameraGrid:
    """One camera's view of every grid cell: column interval in bins [lo, hi), foot row, pixel height."""

    lo: np.ndarray  # (G,) int
    hi: np.ndarray  # (G,) int
    foot_row: np.ndarray  # (G,) px
    height_px: np.ndarray  # (G,) px
    seen: np.ndarray  # (G,) bool
    bins: int
    image_width: int
    image_height: int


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
        self.cells = cells[scene.room.contains(cells)]
        self.step = step
        self._grids = [self._camera_grid(i) for i in range(len(scene.cameras))]

    def _camera_grid(self, index: int) -> _CameraGrid:
        cam = self.scene.cameras[index]
        if cam.intrinsics is None or cam.height is None:
            raise UserError(f"camera {cam.id!r} needs intrinsics and a height to see people",
                            source=self.scene.source, field=f"cameras[{index}]")
        model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
        width, height = cam.intrinsics.width, cam.intrinsics.height
        cols, depth_ok = [], np.ones(len(self.cells), bool)
        for angle in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):  # the cylinder's rims: its silhouette
            ring = self.cells + self.radius * np.array([math.cos(angle), math.sin(angle)])
            for z in (0.0, self.height):
                uv, depth = model.project(np.column_stack([ring, np.full(len(self.cells), z)]))
                cols.append(uv[:, 0])
                depth_ok &= depth > 1e-6
        cols = np.array(cols)
        feet, _ = model.project(np.column_stack([self.cells, np.zeros(len(self.cells))]))
        head, _ = model.project(np.column_stack([self.cells, np.full(len(self.cells), self.height)]))
        left, right = np.clip(cols.min(axis=0), 0, width), np.clip(cols.max(axis=0), 0, width)
        binw = self.config.column_bin_px
        bins = int(math.ceil(width / binw))
        lo = np.floor(left / binw).astype(int)
        hi = np.maximum(np.ceil(right / binw).astype(int), lo + 1)
        seen = depth_ok & (right - left >= 1.0) & (head[:, 1] < height) & (feet[:, 1] > 0)
        return _CameraGrid(np.clip(lo, 0, bins - 1), np.clip(hi, 1, bins), feet[:, 1],
                           np.maximum(feet[:, 1] - head[:, 1], 1.0), seen, bins, int(width), int(height))

    # ------------------------------------------------------------------ one frame

    def detect(self, runs: Mapping[int, Sequence[RunWithFoot]]) -> list[DetectedPerson]:
        """People of one frame; `runs`: scene camera index -> every foreground run of that camera
        (a camera not in it did not report; one with an empty list saw nobody)."""
        cfg = self.config
        views = [_View.of(self._grids[c], rs, cfg, self.scene.cameras[c].id) for c, rs in runs.items()]
        cams = list(runs)
        gains = self._gains(views)
        cand = np.flatnonzero(gains < -0.5 * cfg.min_gain)  # gains only shrink as people are added (docs/math.md)
        stale = gains[cand]  # each candidate's gain when last computed: a lower bound of its gain now
        people: list[DetectedPerson] = []
        min_d2 = (cfg.separation * self.radius) ** 2
        while cand.size:
            pick = self._lazy_best(views, cand, stale)
            if pick is None:
                break
            best, gain = pick
            cell = int(cand[best])
            explained = tuple(cams[k] for k, v in enumerate(views) if v.add(cell))
            people.append(DetectedPerson(self.cells[cell].copy(), self._cov(), float(-gain), explained))
            d2 = ((self.cells[cand] - self.cells[cell]) ** 2).sum(axis=1)
            keep = (d2 >= min_d2) & (stale < -0.5 * cfg.min_gain)
            cand, stale = cand[keep], stale[keep]
        return people

    def _lazy_best(self, views: list[_View], cand: np.ndarray, stale: np.ndarray,
                   batch: int = 1024) -> tuple[int, float] | None:
        """The candidate of least gain now, by lazy evaluation: refresh the `batch` best stale
        gains; the best refreshed one wins when no stale gain left is below it (stale gains are
        lower bounds). None when the best gain no longer pays (above −min_gain). Updates `stale`."""
        while True:
            if stale.size > batch:
                top = np.argpartition(stale, batch)[:batch]
                rest = np.ones(stale.size, bool)
                rest[top] = False
                floor = float(stale[rest].min())
            else:
                top, floor = np.arange(stale.size), np.inf
            stale[top] = self._gains(views, cand[top])
            j = int(top[np.argmin(stale[top])])
            if stale[j] <= floor:
                return (j, float(stale[j])) if stale[j] <= -self.config.min_gain else None

    def _cov(self) -> np.ndarray:
        """A detection's covariance: the grid's quantization plus a fraction of the radius (the
        cylinder's axis is not the feet's midpoint): an approximation, docs/math.md section 9."""
        s2 = self.step ** 2 / 12.0 + (0.25 * self.radius) ** 2
        return np.eye(2) * s2

    def _gains(self, views: list[_View], cand: np.ndarray | None = None) -> np.ndarray:
        n = len(self.cells) if cand is None else len(cand)
        total = np.zeros(n)
        for v in views:
            total += v.delta(cand)
        return total


class _View:
    """One camera's observed runs and the current explanation of them (mutable, one frame)."""

    def __init__(self, grid: _CameraGrid, fg: np.ndarray, run_of_bin: np.ndarray, bottoms: np.ndarray,
                 cfg: DetectorConfig):
        self.grid, self.fg, self.run_of_bin, self.bottoms, self.cfg = grid, fg, run_of_bin, bottoms, cfg
        self.covered = np.zeros(grid.bins, bool)
        self.pred = np.full(len(bottoms), -np.inf)  # per run: the lowest predicted foot row
        self.pred_scale = np.ones(len(bottoms))
        self._prefix()
        centre = (grid.lo + grid.hi) // 2
        self.cell_run = np.where(grid.seen, run_of_bin[np.clip(centre, 0, grid.bins - 1)], -1)

    @staticmethod
    def of(grid: _CameraGrid, runs: Sequence[RunWithFoot], cfg: DetectorConfig, camera_id: str) -> _View:
        fg = np.zeros(grid.bins, bool)
        run_of_bin = np.full(grid.bins, -1)
        bottoms = np.full(len(runs), np.nan)
        width = grid.image_width
        for j, run in enumerate(runs):
            start, end = float(run[0]), float(run[1])
            if not (0 <= start < end <= width):
                raise UserError(f"camera {camera_id!r}: run [{start:g}, {end:g}) is outside its image "
                                f"(0 to {width:g} px)")
            a, b = int(start // cfg.column_bin_px), min(int(math.ceil(end / cfg.column_bin_px)), grid.bins)
            fg[a:b] = True
            run_of_bin[a:b] = j
            if len(run) > 2 and run[2] is not None:
                bottoms[j] = float(run[2])
        return _View(grid, fg, run_of_bin, bottoms, cfg)

    def _prefix(self) -> None:
        open_fg = self.fg & ~self.covered
        open_bg = ~self.fg & ~self.covered
        self.p_fg = np.concatenate(([0], np.cumsum(open_fg)))
        self.p_bg = np.concatenate(([0], np.cumsum(open_bg)))

    def _foot_cost(self, residual_rows: np.ndarray, scale: np.ndarray) -> np.ndarray:
        return np.minimum((residual_rows / scale) ** 2, self.cfg.foot_cap)

    def delta(self, cand: np.ndarray | None) -> np.ndarray:
        """The cost change of adding each candidate cell (negative: it explains this camera's runs)."""
        g, cfg = self.grid, self.cfg
        sl = slice(None) if cand is None else cand
        lo, hi, seen = g.lo[sl], g.hi[sl], g.seen[sl]
        width = (hi - lo).astype(float)
        new_fg = self.p_fg[hi] - self.p_fg[lo]
        new_bg = self.p_bg[hi] - self.p_bg[lo]
        out = (cfg.background_cost * new_bg - cfg.unexplained_cost * new_fg) / width
        run = self.cell_run[sl]
        has = (run >= 0) & seen
        if has.any():
            r = run[has]
            b = self.bottoms[r]
            known = np.isfinite(b)
            if known.any():
                r, b = r[known], b[known]
                idx = np.flatnonzero(has)[known]
                foot = np.minimum(g.foot_row[sl][idx], g.image_height - 1.0)
                scale = np.maximum(cfg.foot_tolerance * g.height_px[sl][idx], 2.0)
                old_pred = self.pred[r]
                old = np.where(np.isfinite(old_pred),
                               self._foot_cost(b - np.where(np.isfinite(old_pred), old_pred, 0.0), self.pred_scale[r]),
                               cfg.foot_cap)
                lower = foot > old_pred
                new = np.where(lower, self._foot_cost(b - foot, scale), old)
                out[idx] += cfg.foot_cost * (new - old)
        return np.where(seen, out, 0.0)

    def add(self, cell: int) -> bool:
        """Put a person on `cell`: its columns are explained; True when this camera sees it."""
        g = self.grid
        if not g.seen[cell]:
            return False
        self.covered[g.lo[cell]:g.hi[cell]] = True
        self._prefix()
        r = self.cell_run[cell]
        foot = min(g.foot_row[cell], g.image_height - 1.0)
        if r >= 0 and foot > self.pred[r]:
            self.pred[r] = foot
            self.pred_scale[r] = max(self.cfg.foot_tolerance * g.height_px[cell], 2.0)
        return True


def body_columns(detector: PeopleDetector, camera: int, xy: np.ndarray) -> tuple[float, float] | None:
    """The column interval (px, at the detector's column bins) that a person standing on the grid
    cell nearest `xy` covers in scene camera `camera`; None when that camera does not see the cell."""
    cell = int(np.argmin(((detector.cells - np.asarray(xy, float)) ** 2).sum(axis=1)))
    g = detector._grids[camera]
    if not g.seen[cell]:
        return None
    binw = detector.config.column_bin_px
    return float(g.lo[cell] * binw), float(g.hi[cell] * binw)
