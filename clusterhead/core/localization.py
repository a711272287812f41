"""Localizers for the measurements of the selected cameras (numpy; the camera model is `camnet.camera`).

- `linear_estimate`: the paper's best linear estimator. A camera that did not see the target
  reports a_i^T mu (no information); the estimator's gain is the one the metric was built on,
  so its error covariance is exactly the metric's posterior covariance.
- `visibility_aware_estimate`: a linear-Gaussian update with only the cameras that actually saw
  the target (the others are dropped), as a Kalman measurement update.

Measurements z_i are in length units, as in eq. (1): z_i = a_i^T (x - c_i) + v_i, the target's
offset from camera i's optical axis, obtained from the image pixel by `column_measurement` (the one
camera geometry of `camnet.camera`: tilt, roll, lens, the target's height; docs/math.md) or, read
at the centre row as the paper does, by `measurement_from_column`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from camnet.camera import PinholeCamera
from camnet.scene import Camera, GaussianPrior
from clusterhead.core.metric import Metric, solve_psd


@dataclass(frozen=True)
class LinearEstimate:
    """A linear localizer's fix (scene units; not the wire's `camnet.protocol.Estimate`)."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2) error covariance
    cameras_used: tuple[int, ...]  # scene indices of the measurements that informed it
    gain: np.ndarray | None = None  # (2, len(subset)) d mean / d z (zero for a camera that did not see)


def pinhole(camera: Camera, intrinsics=None) -> PinholeCamera:
    """The scene camera as the one camera model (its tilt and roll; at height 0 when unknown, where
    the localizers then take the target at the lens's height)."""
    intr = intrinsics if intrinsics is not None else camera.intrinsics
    if intr is None:
        raise ValueError(f"camera {camera.id!r} has no intrinsics: calibrate it or give fx, cx")
    height = 0.0 if camera.height is None else camera.height
    return PinholeCamera.from_floor(camera.position, height, camera.theta, camera.tilt, intr, camera.roll)


def column_measurement(camera: Camera, column, at_xy, target_height: float | None = None, row=None,
                       intrinsics=None, model: PinholeCamera | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The paper's z_i (length units, (N,)) of a centre column (and row, pixels; None or NaN:
    unknown: the row at which the camera sees `at_xy`, clamped to its image) linearized at floor
    points `at_xy` (N, 2), and dz_i/d(at_xy) (N, 2):
    `camnet.camera.PinholeCamera.lateral_offset` with the target `target_height` above the floor
    (None, or a camera of unknown height: at the lens's height). Raises
    `camnet.camera.BeyondHorizonError` for a row whose ray never meets that plane. `model`: the
    camera's `pinhole` when the caller already has it (a localizer asks many times)."""
    h = None if camera.height is None else target_height
    intr = intrinsics if intrinsics is not None else camera.intrinsics
    rows = None if intr is None else (0.0, float(intr.height - 1))
    model = model if model is not None else pinhole(camera, intrinsics)
    return model.lateral_offset(column, row, at_xy, h, image_rows=rows)


def column_tangent(camera: Camera, column: float | np.ndarray, row: float | None = None) -> np.ndarray:
    """tan of the horizontal angle between the optical axis and the ray through image `column`
    (pixels), positive to the LEFT (the direction of a_i): `camnet.camera.PinholeCamera.column_tangent`
    (distortion removed, the downward tilt accounted for). The row defaults to the centre row."""
    return pinhole(camera).column_tangent(column, row)  # the height does not change a bearing


def measurement_from_column(camera: Camera, column: float | np.ndarray, depth: float,
                            row: float | None = None) -> np.ndarray:
    """The paper's z_i (length units) from a detected centre column: tan(bearing) x depth, where
    `depth` is the prior mean's distance along camera i's optical axis."""
    return column_tangent(camera, column, row) * depth


def axis_depth(camera: Camera, point: np.ndarray) -> float:
    return float(camera.axis @ (np.asarray(point, float) - camera.position))


def linear_estimate(metric: Metric, subset, z: np.ndarray, seen: np.ndarray) -> LinearEstimate:
    """The paper's linear estimator over `subset` (scene indices); z in length units (ignored
    where not seen)."""
    return linear_estimator(metric, subset, seen)(z)


def linear_estimator(metric: Metric, subset, seen: np.ndarray) -> Callable[[np.ndarray], LinearEstimate]:
    """`linear_estimate` as a function of z alone: its gain and covariance (which do not depend on
    z) made once, for a localizer that re-linearizes z at its own estimate."""
    idx = np.asarray(list(subset), int)
    mu = np.asarray(metric.target.mean, float)
    if len(idx) == 0:
        return lambda z: LinearEstimate(mu.copy(), metric.sigma_x.copy(), (), np.zeros((2, 0)))
    cams = metric.room.cameras
    seen = np.asarray(seen, bool)
    a = cams.a[idx]
    expected = ((mu - cams.position[idx]) * a).sum(1)  # a_i^T (mu - c_i)
    b = metric.cross_covariance(idx)
    k = metric.z_covariance(idx)
    gain = solve_psd(k, b)  # Sigma_z^-1 Sigma_xz^T
    offset = metric.z_mean_offset(idx)
    cov = metric.sigma_x - b.T @ gain
    cov = 0.5 * (cov + cov.T)
    used = tuple(int(i) for i in idx[seen])
    gain_seen = gain.T * seen[None, :]

    def estimate(z: np.ndarray) -> LinearEstimate:
        centred = np.where(seen, np.asarray(z, float) - expected, 0.0)
        return LinearEstimate(mu + gain.T @ (centred - offset), cov.copy(), used, gain_seen.copy())

    return estimate


def visibility_aware_estimate(positions: np.ndarray, a: np.ndarray, noise_variance: np.ndarray,
                              prior: GaussianPrior, z: np.ndarray, seen: np.ndarray,
                              indices=None) -> LinearEstimate:
    """Kalman update of `prior` with the cameras that saw the target: z_i = a_i^T (x - c_i) + v_i.

    positions, a: (n, 2); noise_variance: (n,) sigma_v^2; z, seen: (n,).
    """
    return visibility_aware_estimator(positions, a, noise_variance, prior, seen, indices)(z)


def visibility_aware_estimator(positions: np.ndarray, a: np.ndarray, noise_variance: np.ndarray,
                               prior: GaussianPrior, seen: np.ndarray,
                               indices=None) -> Callable[[np.ndarray], LinearEstimate]:
    """`visibility_aware_estimate` as a function of z alone (its gain and covariance made once)."""
    seen = np.asarray(seen, bool)
    mu = np.asarray(prior.mean, float)
    sigma = np.asarray(prior.cov, float)
    used = np.flatnonzero(seen)
    ids = tuple(int(i) for i in (used if indices is None else np.asarray(indices)[used]))
    if len(used) == 0:
        return lambda z: LinearEstimate(mu.copy(), sigma.copy(), (), np.zeros((2, len(seen))))
    h = a[used]
    expected = ((mu - positions[used]) * h).sum(1)
    s = h @ sigma @ h.T + np.diag(noise_variance[used])
    gain = np.linalg.solve(s, h @ sigma).T  # Sigma H^T S^-1
    cov = sigma - gain @ h @ sigma
    cov = 0.5 * (cov + cov.T)
    full = np.zeros((2, len(seen)))
    full[:, used] = gain

    def estimate(z: np.ndarray) -> LinearEstimate:
        innovation = np.asarray(z, float)[used] - expected
        return LinearEstimate(mu + gain @ innovation, cov.copy(), ids, full.copy())

    return estimate


RELINEARIZATIONS = 8
"""At most this many re-linearizations of a linear estimate at its own estimate (docs/math.md: with
the rows reported, or an undistorted lens, the second one only confirms the first)."""


def relinearized(estimate: Callable[[np.ndarray], LinearEstimate],
                 measure: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray] | None], start: np.ndarray,
                 first: tuple[np.ndarray, np.ndarray] | None = None, iterations: int = RELINEARIZATIONS,
                 tolerance: float = 1e-12, affine: bool = False) -> LinearEstimate:
    """A linear estimate whose measurements are linearized at that estimate itself.

    `measure(x0)` gives the z_i (NaN: not seen) linearized at x0 and their slopes dz_i/dx0 (zero
    where not seen), or None when x0 cannot be a linearization point (behind a camera that saw);
    `estimate(z)` is an estimator linear in z with its `gain`; `first`: the lines at `start`
    (default `measure(start)`), e.g. with clamped depths. Each step solves the fixed point
    x = estimate(z(x0) + slope (x − x0)) of the frozen-depth model exactly (a 2x2 system), then
    re-linearizes there; it stops when a step moves less than `tolerance` (relative) or after
    `iterations` steps, and keeps the last good point when a step would leave the cameras' front.
    `affine`: the lines are exactly affine in x0 (every row reported, or no lens): the first step
    is the fixed point and no second one is taken to confirm it.
    """
    x0 = np.asarray(start, float)
    lines = measure(x0) if first is None else first
    if lines is None:
        raise ValueError("the linearization point is behind a camera that saw the target")
    est = estimate(lines[0])
    for _ in range(iterations):
        system = np.eye(2) - est.gain @ lines[1]
        if not np.all(np.isfinite(system)) or np.linalg.cond(system) > 1e8:
            break  # the estimate cannot fix its own depths (one camera along its own axis, say)
        x1 = x0 + np.linalg.solve(system, est.mean - x0)
        new_lines = measure(x1) if np.all(np.isfinite(x1)) else None
        if new_lines is None:
            break
        done = affine or float(np.linalg.norm(x1 - x0)) <= tolerance * (1.0 + float(np.linalg.norm(x1)))
        x0, lines, est = x1, new_lines, estimate(new_lines[0])
        if done:
            break
    return est
