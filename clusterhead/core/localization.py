"""Localizers for the measurements of the selected cameras (numpy; the camera model is `camnet.camera`).

- `linear_estimate`: the paper's best linear estimator. A camera that did not see the target
  reports a_i^T mu (no information); the estimator's gain is the one the metric was built on,
  so its error covariance is exactly the metric's posterior covariance.
- `visibility_aware_estimate`: a linear-Gaussian update with only the cameras that actually saw
  the target (the others are dropped), as a Kalman measurement update.

Measurements z_i are in length units, as in eq. (1): z_i = a_i^T (x - c_i) + v_i, the target's
offset from camera i's optical axis, obtained from the image column by `measurement_from_column`.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def column_tangent(camera: Camera, column: float | np.ndarray, row: float | None = None) -> np.ndarray:
    """tan of the horizontal angle between the optical axis and the ray through image `column`
    (pixels), positive to the LEFT (the direction of a_i): `camnet.camera.PinholeCamera.column_tangent`
    (distortion removed, the downward tilt accounted for). The row defaults to the centre row."""
    if camera.intrinsics is None:
        raise ValueError(f"camera {camera.id!r} has no intrinsics: calibrate it or give fx, cx")
    height = 0.0 if camera.height is None else camera.height  # the height does not change a bearing
    pinhole = PinholeCamera.from_floor(camera.position, height, camera.theta, camera.tilt, camera.intrinsics)
    return pinhole.column_tangent(column, row)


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
    idx = np.asarray(list(subset), int)
    mu = np.asarray(metric.target.mean, float)
    if len(idx) == 0:
        return LinearEstimate(mu.copy(), metric.sigma_x.copy(), ())
    cams = metric.room.cameras
    seen = np.asarray(seen, bool)
    a = cams.a[idx]
    expected = ((mu - cams.position[idx]) * a).sum(1)  # a_i^T (mu - c_i)
    centred = np.where(seen, np.asarray(z, float) - expected, 0.0)
    b = metric.cross_covariance(idx)
    k = metric.z_covariance(idx)
    gain = solve_psd(k, b)  # Sigma_z^-1 Sigma_xz^T
    mean = mu + gain.T @ (centred - metric.z_mean_offset(idx))
    cov = metric.sigma_x - b.T @ gain
    return LinearEstimate(mean, 0.5 * (cov + cov.T), tuple(int(i) for i in idx[seen]))


def visibility_aware_estimate(positions: np.ndarray, a: np.ndarray, noise_variance: np.ndarray,
                              prior: GaussianPrior, z: np.ndarray, seen: np.ndarray,
                              indices=None) -> LinearEstimate:
    """Kalman update of `prior` with the cameras that saw the target: z_i = a_i^T (x - c_i) + v_i.

    positions, a: (n, 2); noise_variance: (n,) sigma_v^2; z, seen: (n,).
    """
    seen = np.asarray(seen, bool)
    mu = np.asarray(prior.mean, float)
    sigma = np.asarray(prior.cov, float)
    used = np.flatnonzero(seen)
    ids = tuple(int(i) for i in (used if indices is None else np.asarray(indices)[used]))
    if len(used) == 0:
        return LinearEstimate(mu.copy(), sigma.copy(), ())
    h = a[used]
    innovation = np.asarray(z, float)[used] - ((mu - positions[used]) * h).sum(1)
    s = h @ sigma @ h.T + np.diag(noise_variance[used])
    gain = np.linalg.solve(s, h @ sigma).T  # Sigma H^T S^-1
    mean = mu + gain @ innovation
    cov = sigma - gain @ h @ sigma
    return LinearEstimate(mean, 0.5 * (cov + cov.T), ids)
