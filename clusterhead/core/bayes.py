"""Bayesian target localization: the posterior of the floor position on an adaptive grid.

The paper selects cameras with a linear model but says the queried measurements may then be fused
by "a Bayesian estimator, which can handle a more accurate camera model" (section 2). This is it:

- the prior is the tick's Gaussian target prior (clipped to the room);
- a camera that saw the target contributes the full pinhole bearing likelihood of its reported
  column: the floor point (at the target's height) is projected through the camera's yaw, tilt,
  intrinsics and lens distortion, and the column noise σ_u(x) = f_x · σ_v(x) / depth(x) follows from
  the camera's noise model σ_v² = σ_o² + ζ d(x)², times P(seen | x);
- a camera that was asked and did not see the target contributes P(not seen | x) =
  1 − (1 − miss) · I_i(x) · P(no moving occluder blocks | x): positions it should have seen (in its
  FOV, not behind a static occluder) become less likely, by as much as the moving occluders make a
  block unlikely (negative information).

Cameras are treated as conditionally independent given x (one occluder blocking several cameras at
once is ignored here; the selection metric models it). Pure functions over numpy arrays; the
visibility probabilities come in through a callable so the caller decides how they are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numba
import numpy as np

from camnet import camera as cam_model
from camnet.scene import Camera, GaussianPrior, Intrinsics

DEFAULT_IMAGE_WIDTH = 640
DEFAULT_IMAGE_HEIGHT = 480


@dataclass(frozen=True)
class CameraModel:
    """What the bearing likelihood needs about one camera (pixels, radians, scene units).

    The projection is `camnet.camera`'s (rotation and OpenCV's lens, all 14 coefficients); only
    the per-point geometry and the column noise run in this file's compiled kernel.
    """

    position: np.ndarray  # (2,)
    theta: float
    tilt: float
    height: float | None
    intrinsics: Intrinsics
    sigma_o: float
    zeta: float
    roll: float = 0.0  # radians, about the optical axis (camnet.camera's sign)

    @staticmethod
    def from_camera(camera: Camera, image_width: int | None = None, image_height: int | None = None) -> "CameraModel":
        intr = camera.intrinsics
        if intr is None:
            intr = Intrinsics.from_fov(image_width or DEFAULT_IMAGE_WIDTH, image_height or DEFAULT_IMAGE_HEIGHT,
                                       camera.fov)
        return CameraModel(np.asarray(camera.position, float), float(camera.theta), float(camera.tilt),
                           camera.height, intr, float(camera.sigma_o), float(camera.zeta), float(camera.roll))

    def __post_init__(self):
        # Used by every projection: camnet's rotation, and whether the lens does anything.
        object.__setattr__(self, "_rotation", cam_model.rotation(self.theta, self.tilt, self.roll))
        object.__setattr__(self, "_distorted", bool(cam_model.lens_coefficients(self.intrinsics.distortion).any()))

    def rotation(self) -> np.ndarray:
        """World (X, Y floor, Z up) to OpenCV camera frame (x right, y down, z forward): `camnet.camera.rotation`."""
        return self._rotation

    def project(self, points: np.ndarray, target_height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Image column u (pixels) and depth (scene units, along the optical axis) of floor points.

        A point behind the camera gets depth <= 0 (and a meaningless column).
        """
        u, depth, _ = self.project_with_sigma(points, target_height)
        return u, depth

    def project_with_sigma(self, points: np.ndarray, target_height: float | None = None):
        """(u, depth, σ_u) of floor points: `camnet.camera.PinholeCamera.project_floor`'s arithmetic
        and `column_sigma`, the geometry in one compiled pass and the lens by `camnet.camera.distort`."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, float)))
        cam_h = 0.0 if self.height is None else float(self.height)
        # a lens of unknown height: the target at it (as the linear localizers take it)
        dz = (cam_h if target_height is None or self.height is None else float(target_height)) - cam_h
        intr = self.intrinsics
        xn, yn, depth, sigma = _floor_geometry(pts, float(self.position[0]), float(self.position[1]), self._rotation,
                                               dz, float(intr.fx), float(self.sigma_o) ** 2, float(self.zeta),
                                               self._distorted)
        if self._distorted:
            xn, _ = cam_model.distort(xn, yn, intr.distortion)
        return float(intr.fx) * xn + float(intr.cx), depth, sigma

    def project_rows(self, points: np.ndarray, target_height: float | None, height_sd: float):
        """(v, σ_v) of floor points: the image row (pixels) at which the camera sees each point on
        the target's plane, and the row's noise: the noise model's σ_v(x) and the target height's
        spread `height_sd` (scene units) seen through ∂y/∂Z, at the point's depth (the lens's own
        slope left out: it is within a few per cent of 1 inside the image)."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, float)))
        cam_h = 0.0 if self.height is None else float(self.height)
        dz = (cam_h if target_height is None or self.height is None else float(target_height)) - cam_h
        intr, rot = self.intrinsics, self._rotation
        xn, yn, depth, sigma = _floor_geometry(pts, float(self.position[0]), float(self.position[1]), rot, dz,
                                               float(intr.fy), float(self.sigma_o) ** 2, float(self.zeta), True)
        slope = (rot[1, 2] - yn * rot[2, 2]) / np.maximum(depth, 1e-9)  # ∂(y/z)/∂Z: normalized rows per unit up
        if self._distorted:
            _, yn = cam_model.distort(xn, yn, intr.distortion)
        row_sigma = np.sqrt(sigma * sigma + (float(intr.fy) * height_sd * slope) ** 2)
        return float(intr.fy) * yn + float(intr.cy), row_sigma

    def column_sigma(self, points: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """σ_u(x) in pixels: the noise model's lateral σ_v(x) seen at depth(x)."""
        pts = np.atleast_2d(points)
        dx, dy = pts[:, 0] - self.position[0], pts[:, 1] - self.position[1]
        sigma_v = np.sqrt(self.sigma_o**2 + self.zeta * (dx * dx + dy * dy))
        return self.intrinsics.fx * sigma_v / np.maximum(depth, 1e-9)


# The compiled kernel calls nothing outside this file: numba's cache checks only the caller's file,
# so a kernel inlining `camnet.camera.lens_terms` would keep a stale lens after camera.py changed.
# The lens is applied afterwards by camnet.camera (numpy), which gives the same bits.
@numba.njit(cache=True, error_model="numpy", nogil=True)
def _floor_geometry(points, px, py, rot, dz, fx, sigma_o2, zeta, with_y):
    """Undistorted normalized x (and y when `with_y`, else 0), depth and column noise σ_u = f_x σ_v / depth
    of floor points (points (G, 2), camera at (px, py), `rot` world → camera, `dz` the target's
    height above the camera)."""
    n = points.shape[0]
    xn = np.empty(n)
    yn = np.zeros(n)
    depth = np.empty(n)
    sigma = np.empty(n)
    for e in range(n):
        dx, dy = points[e, 0] - px, points[e, 1] - py
        z = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
        inv = 1.0 / (z if z > 1e-9 else 1e-9)
        xn[e] = (rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz) * inv
        if with_y:
            yn[e] = (rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz) * inv
        depth[e] = z
        sigma[e] = fx * math.sqrt(sigma_o2 + zeta * (dx * dx + dy * dy)) / max(z, 1e-9)
    return xn, yn, depth, sigma


@dataclass(frozen=True)
class Observation:
    """One asked camera's answer: seen with a centre column (pixels), or not seen (None)."""

    camera: CameraModel
    column: float | None
    row: float | None = None  # pixels; weighed only with the target height's spread (`bayes_estimate`)

    @property
    def seen(self) -> bool:
        return self.column is not None


@dataclass(frozen=True)
class BayesConfig:
    """Grid and robustness parameters.

    grid: points per axis of each of the two grids (coarse over the prior, fine over the posterior).
    span_sigmas: the coarse grid covers ±span_sigmas prior standard deviations along each axis.
    miss: probability that a camera which sees the target does not detect it (or its answer is lost).
    false_seen: floor on P(seen | x): a detection where the model says none is possible (a wrong
        FOV edge, a false run) should not zero the posterior.

    gate_sigmas: a reported column farther than this many σ_u from every column the camera could
        see on the coarse grid is an outlier (a wrong detection): it is dropped and counted.
    smooth_nodes: lattice nodes per axis on which the smooth visibility factor is evaluated.
    resolved_cells: the second (fine) pass is skipped when the first grid resolves the posterior
        with at least this many grid steps per posterior σ along each axis.
    """

    grid: int = 41
    span_sigmas: float = 4.5
    miss: float = 0.05
    false_seen: float = 1e-3
    gate_sigmas: float = 8.0
    smooth_nodes: int = 7
    resolved_cells: float = 3.0


@dataclass(frozen=True)
class BayesResult:
    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)
    n_seen: int  # observations with a column that were used
    rejected: tuple[int, ...] = ()  # indices of observations dropped as outliers


VisibilityFn = Callable[[np.ndarray], np.ndarray]
"""points (G, 2) -> (n_obs, G): P(camera of observation j sees a target at x), FOV, walls, static
and moving occluders included; rows in the order of the observations."""


@dataclass(frozen=True)
class _Grid:
    points: np.ndarray  # (n*n, 2), row-major over (a, b)
    step: float  # cell area
    center: np.ndarray
    axes: np.ndarray  # (2, 2) columns: the unit axes, scaled by sd
    span: float
    n: int

    def lattice(self, m: int) -> np.ndarray:
        t = np.linspace(-self.span, self.span, m)
        a, b = np.meshgrid(t, t, indexing="ij")
        return self.center + np.column_stack([a.ravel(), b.ravel()]) @ self.axes.T

    def interpolation(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per axis: lower lattice index and weight of each grid coordinate (separable bilinear)."""
        t = np.linspace(0.0, m - 1.0, self.n)
        lo = np.minimum(np.floor(t).astype(int), m - 2)
        return lo, t - lo, np.arange(self.n)


def _grid(center: np.ndarray, cov: np.ndarray, n: int, span: float) -> _Grid:
    """n×n points over ±span σ of cov, in its eigenbasis."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    sd = np.sqrt(np.maximum(w, 1e-18))
    t = np.linspace(-span, span, n)
    a, b = np.meshgrid(t, t, indexing="ij")
    axes = v * sd  # columns: sd_k * e_k
    pts = center + np.column_stack([a.ravel(), b.ravel()]) @ axes.T
    step = (2 * span / (n - 1)) ** 2 * sd[0] * sd[1]
    return _Grid(pts, step, np.asarray(center, float), axes, span, n)


def _smooth_on_grid(grid: _Grid, fn: VisibilityFn, m: int) -> np.ndarray:
    """fn on an m×m lattice spanning the grid, bilinearly interpolated in log to the grid: (J, n*n)."""
    vals = fn(grid.lattice(m))  # (J, m*m)
    logv = np.log(np.maximum(vals, 1e-12)).reshape(len(vals), m, m)
    lo, w, _ = grid.interpolation(m)
    # along a (first axis), then b
    la = logv[:, lo, :] * (1 - w)[None, :, None] + logv[:, lo + 1, :] * w[None, :, None]  # (J, n, m)
    lb = la[:, :, lo] * (1 - w)[None, None, :] + la[:, :, lo + 1] * w[None, None, :]  # (J, n, n)
    return np.exp(lb.reshape(len(vals), -1))


def _projection(obs: Observation, points: np.ndarray, target_height: float | None):
    return obs.camera.project_with_sigma(points, target_height)


def _answers_log_posterior(prior_log: np.ndarray, observations: Sequence[Observation], p_seen: np.ndarray,
                           config: BayesConfig, projections: Sequence, row_projections: Sequence = ()) -> np.ndarray:
    """prior_log + Σ_j log p(answer_j | x): one compiled pass over the grid. `row_projections[j]`:
    (v, σ_v) of the grid for an answer whose row is weighed, else None."""
    n = len(prior_log)
    stack = np.ones((5, len(observations), n))  # u, depth, σ_u, v, σ_v of the seen ones (1s elsewhere)
    for j, o in enumerate(observations):
        if o.seen:
            stack[:3, j] = projections[j]
            if j < len(row_projections) and row_projections[j] is not None:
                stack[3:, j] = row_projections[j]
    columns = np.array([o.column if o.seen else 0.0 for o in observations], float)
    rows = np.array([o.row if j < len(row_projections) and row_projections[j] is not None else np.nan
                     for j, o in enumerate(observations)], float)
    seen = np.array([o.seen for o in observations], np.bool_)
    return _log_posterior_kernel(np.ascontiguousarray(prior_log, float), np.ascontiguousarray(p_seen, float),
                                 stack, columns, rows, seen, float(config.miss), float(config.false_seen))


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _log_posterior_kernel(prior_log, p_seen, stack, columns, rows, seen, miss, false_seen):
    """A camera that saw: P(seen | x) times the Gaussian likelihood of its column (−inf behind
    it), and of its row where one is weighed (`rows` not NaN); one that did not: P(not seen | x)."""
    n = prior_log.shape[0]
    out = np.empty(n)
    half_log_2pi = 0.5 * math.log(2 * math.pi)
    for g in range(n):
        lp = prior_log[g]
        for j in range(columns.shape[0]):
            if lp == -np.inf:
                break
            ps = min(max((1.0 - miss) * p_seen[j, g], 0.0), 1.0)
            if seen[j]:
                if not stack[1, j, g] > 0:
                    lp = -np.inf
                    break
                sig = stack[2, j, g]
                r = (columns[j] - stack[0, j, g]) / sig
                lp += math.log(max(ps, false_seen)) - 0.5 * r * r - math.log(sig) - half_log_2pi
                if rows[j] == rows[j]:  # not NaN
                    sig_v = stack[4, j, g]
                    r = (rows[j] - stack[3, j, g]) / sig_v
                    lp += -0.5 * r * r - math.log(sig_v) - half_log_2pi
            else:
                lp += math.log(max(1.0 - ps, 1e-300))
        out[g] = lp
    return out


def _plausible(obs: Observation, projection, config: BayesConfig) -> bool:
    u, depth, sig = projection
    ok = depth > 0
    if not ok.any():
        return False
    return bool(np.min(np.abs(obs.column - u[ok]) / sig[ok]) <= config.gate_sigmas)


def _resolved(grid: _Grid, mean: np.ndarray, cov: np.ndarray, cells: float) -> bool:
    """Whether the first grid already resolves the posterior: along each grid axis its σ spans
    `cells` grid steps and ±4 σ around its mean lies inside the grid (then a second pass would
    change nothing that matters; typical when the prior comes from the tracker)."""
    for k in range(2):
        axis = grid.axes[:, k]
        sd_k = float(np.linalg.norm(axis))  # the prior's σ along this axis
        unit = axis / sd_k
        h = 2 * grid.span * sd_k / (grid.n - 1)
        post_sd = math.sqrt(max(float(unit @ cov @ unit), 0.0))
        offset = abs(float(unit @ (mean - grid.center)))
        if post_sd < cells * h or offset + 4 * post_sd > grid.span * sd_k:
            return False
    return True


def _posterior(points, log_post, step):
    """Mean and covariance of the grid posterior (None if every point is ruled out); a grid cell
    is the resolution limit, so its own second moment (uniform cell, step / 12) is added."""
    ok, mean, cov = _grid_moments(np.ascontiguousarray(points, float), np.ascontiguousarray(log_post, float),
                                  float(step))
    return (mean, cov) if ok else None


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _grid_moments(points, log_post, step):
    top = -np.inf
    for g in range(log_post.shape[0]):
        if np.isfinite(log_post[g]) and log_post[g] > top:
            top = log_post[g]
    mean = np.zeros(2)
    cov = np.zeros((2, 2))
    if top == -np.inf:
        return False, mean, cov
    w = np.zeros(log_post.shape[0])
    total = 0.0
    for g in range(log_post.shape[0]):
        if np.isfinite(log_post[g]):
            w[g] = math.exp(log_post[g] - top)
            total += w[g]
    for g in range(w.shape[0]):
        w[g] /= total
        mean[0] += w[g] * points[g, 0]
        mean[1] += w[g] * points[g, 1]
    for g in range(w.shape[0]):
        dx, dy = points[g, 0] - mean[0], points[g, 1] - mean[1]
        cov[0, 0] += w[g] * dx * dx
        cov[0, 1] += w[g] * dx * dy
        cov[1, 1] += w[g] * dy * dy
    cov[1, 0] = cov[0, 1]
    cov[0, 0] += step / 12.0
    cov[1, 1] += step / 12.0
    return True, mean, cov


@dataclass(frozen=True)
class FirstPass:
    """What the first grid pass needs before any answer is in, for cameras `cameras` (in order):
    computed while waiting for the frames (`prepare_first_pass`), used by `bayes_estimate`."""

    cameras: tuple[CameraModel, ...]
    grid: _Grid
    prior_log: np.ndarray  # (G,) log prior density, -inf outside the room
    p_seen: np.ndarray  # (n_cams, G) P(camera sees a target at x)
    projections: tuple  # per camera: (u, depth, σ_u) on the grid


def prepare_first_pass(prior: GaussianPrior, cameras: Sequence[CameraModel], visibility: VisibilityFn,
                       config: BayesConfig | None = None, inside_room: Callable[[np.ndarray], np.ndarray] | None = None,
                       target_height: float | None = None, smooth_visibility: VisibilityFn | None = None) -> FirstPass:
    """The first pass's grid and tables for these cameras (rows of the visibility functions)."""
    cfg = config or BayesConfig()
    mu = np.asarray(prior.mean, float)
    sx = np.asarray(prior.cov, float)
    grid = _grid(mu, sx, cfg.grid, cfg.span_sigmas)
    prior_log = _prior_log(grid.points, mu, np.linalg.inv(sx), inside_room)
    p_seen = _seen_probability(grid, visibility, smooth_visibility, cfg) if cameras else np.zeros((0, len(grid.points)))
    projections = tuple(c.project_with_sigma(grid.points, target_height) for c in cameras)
    return FirstPass(tuple(cameras), grid, prior_log, p_seen, projections)


def _prior_log(points: np.ndarray, mu: np.ndarray, sx_inv: np.ndarray, inside_room) -> np.ndarray:
    dx, dy = points[:, 0] - mu[0], points[:, 1] - mu[1]
    lp = -0.5 * (sx_inv[0, 0] * dx * dx + (sx_inv[0, 1] + sx_inv[1, 0]) * dx * dy + sx_inv[1, 1] * dy * dy)
    if inside_room is not None:
        lp = np.where(inside_room(points), lp, -np.inf)
    return lp


def _rows_on(camera: CameraModel, points: np.ndarray, target_height: float | None, height_sd: float,
             first: bool) -> tuple[np.ndarray, np.ndarray]:
    """`camera.project_rows` of the points; those of a first pass's grid kept on the camera model
    (every subset scored on one prior shares that grid: the rows are the same numbers)."""
    if not first:
        return camera.project_rows(points, target_height, height_sd)
    kept = camera.__dict__.get("_first_rows")
    if kept is not None and kept[0] is points and kept[1] == target_height and kept[2] == height_sd:
        return kept[3]
    rows = camera.project_rows(points, target_height, height_sd)
    object.__setattr__(camera, "_first_rows", (points, target_height, height_sd, rows))
    return rows


def _seen_probability(g: _Grid, visibility: VisibilityFn, smooth_visibility: VisibilityFn | None,
                      cfg: BayesConfig) -> np.ndarray:
    p_seen = visibility(g.points)
    if smooth_visibility is not None:
        p_seen = p_seen * _smooth_on_grid(g, smooth_visibility, cfg.smooth_nodes)
    return p_seen


def bayes_estimate(prior: GaussianPrior, observations: Sequence[Observation], visibility: VisibilityFn,
                   config: BayesConfig | None = None, inside_room: Callable[[np.ndarray], np.ndarray] | None = None,
                   target_height: float | None = None, smooth_visibility: VisibilityFn | None = None,
                   first_pass: FirstPass | None = None, height_sd: float | None = None) -> BayesResult:
    """Posterior mean and covariance of the target position (scene units).

    `height_sd` (scene units, the scene's `[target] height_sd`): given, an observation's `row` is
    weighed too (`CameraModel.project_rows`: a tilted camera's row is a range); None: rows unused.

    `visibility` is evaluated at every grid point (sharp: FOV edges, static occluders);
    `smooth_visibility`, when given, multiplies it but is evaluated on a coarse lattice
    (`BayesConfig.smooth_nodes`² points) and interpolated bilinearly in log: the moving occluders'
    blocking probabilities vary slowly with x and are the expensive part.

    Two passes: a coarse grid over the prior, then a fine grid over the coarse posterior (skipped
    when the first already resolves it). With no
    camera seen, the result is the prior reshaped by the negative information. A column no point
    of the coarse grid explains is dropped as an outlier; if every grid point is ruled out, the
    prior is returned. `first_pass`: the first grid's tables, prepared by `prepare_first_pass`
    for these observations' cameras (in order) under the same prior and functions.
    """
    cfg = config or BayesConfig()
    mu = np.asarray(prior.mean, float)
    sx = np.asarray(prior.cov, float)
    if first_pass is not None and (len(first_pass.cameras) != len(observations)
                                   or any(c is not o.camera for c, o in zip(first_pass.cameras, observations))):
        first_pass = None
    if first_pass is None:
        first_pass = prepare_first_pass(prior, [o.camera for o in observations], visibility, cfg, inside_room,
                                        target_height, smooth_visibility)
    grid = first_pass.grid
    pts, step = grid.points, grid.step
    first_proj = [first_pass.projections[j] if o.seen else None for j, o in enumerate(observations)]
    rejected = tuple(j for j, o in enumerate(observations) if o.seen and not _plausible(o, first_proj[j], cfg))
    keep = [j for j in range(len(observations)) if j not in rejected]
    observations = [observations[j] for j in keep]
    first_proj = [first_proj[j] for j in keep]
    n_seen = sum(o.seen for o in observations)

    def log_post(points, prior_log, p_seen, projections=None):
        if not observations:
            return prior_log
        if projections is None:
            projections = [_projection(o, points, target_height) if o.seen else None for o in observations]
        row_proj = [_rows_on(o.camera, points, target_height, height_sd, points is grid.points)
                    if height_sd is not None and o.seen and o.row is not None else None for o in observations]
        return _answers_log_posterior(prior_log, observations, p_seen[keep], cfg, projections, row_proj)

    first = _posterior(pts, log_post(pts, first_pass.prior_log, first_pass.p_seen, first_proj), step)
    if first is None:
        return BayesResult(mu.copy(), sx.copy(), n_seen, rejected)
    mean, cov = first
    if _resolved(grid, mean, cov, cfg.resolved_cells):
        return BayesResult(mean, cov, n_seen, rejected)
    # Refine where the posterior is: ±5 of its σ, but never finer than needed to hold a coarse cell.
    w, v = np.linalg.eigh(cov)
    coarse_cell = math.sqrt(step)
    w = np.maximum(w, (coarse_cell / 2.0) ** 2)
    grid2 = _grid(mean, (v * w) @ v.T, cfg.grid, 5.0)
    p_seen2 = _seen_probability(grid2, visibility, smooth_visibility, cfg) if observations else None
    prior_log2 = _prior_log(grid2.points, mu, np.linalg.inv(sx), inside_room)
    second = _posterior(grid2.points, log_post(grid2.points, prior_log2, p_seen2), grid2.step)
    if second is None:
        return BayesResult(mean, cov, n_seen, rejected)
    mean2, cov2 = second
    return BayesResult(mean2, cov2, n_seen, rejected)
