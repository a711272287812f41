"""Localizers for the measurements of the selected cameras (numpy; the lens model compiled).

- `linear_estimate`: the paper's best linear estimator. A camera that did not see the target
  reports a_i^T mu (no information); the estimator's gain is the one the metric was built on,
  so its error covariance is exactly the metric's posterior covariance.
- `visibility_aware_estimate`: a linear-Gaussian update with only the cameras that actually saw
  the target (the others are dropped), as a Kalman measurement update.

Measurements z_i are in length units, as in eq. (1): z_i = a_i^T (x - c_i) + v_i, the target's
offset from camera i's optical axis, obtained from the image column by `measurement_from_column`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from clusterhead.core.metric import Metric, solve_psd
from camnet.scene import Camera, GaussianPrior


@dataclass(frozen=True)
class Estimate:
    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2) error covariance
    cameras_used: tuple[int, ...]  # scene indices of the measurements that informed it


def undistort_normalized(x: np.ndarray, y: np.ndarray, distortion) -> tuple[np.ndarray, np.ndarray]:
    """Invert OpenCV's lens model by fixed-point iteration: radial (k1, k2, k3 and the rational
    k4, k5, k6), tangential (p1, p2) and thin prism (s1..s4), i.e. 4, 5, 8 or 12 coefficients in
    OpenCV's order. A 14-coefficient (tilted-sensor) model goes to cv2.undistortPoints."""
    d = lens_coefficients(distortion)
    if d is None:
        import cv2  # only for tilted-sensor lenses: keeps the core free of OpenCV otherwise

        pts = np.stack([np.ravel(x), np.ravel(y)], axis=-1).astype(np.float64)[:, None, :]
        out = cv2.undistortPoints(pts, np.eye(3), np.array([float(c) for c in distortion])).reshape(-1, 2)
        return out[:, 0].reshape(np.shape(x)), out[:, 1].reshape(np.shape(y))
    if not d.any():
        return x, y
    xd, yd = np.asarray(x, float), np.asarray(y, float)
    xu, yu = xd.copy(), yd.copy()
    for _ in range(20):
        radial, dx, dy = _lens_terms(xu, yu, d)
        xu = (xd - dx) / radial
        yu = (yd - dy) / radial
    return xu, yu


def distort_normalized(x: np.ndarray, y: np.ndarray, distortion) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's lens model forward (undistorted to distorted normalized coordinates), for the same
    4, 5, 8 or 12 coefficients as `undistort_normalized` (tilted-sensor models via cv2)."""
    d = lens_coefficients(distortion)
    if d is None:
        import cv2

        obj = np.stack([np.ravel(x), np.ravel(y), np.ones(np.size(x))], axis=-1).astype(np.float64)
        img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), np.eye(3), np.array([float(c) for c in distortion]))
        img = img.reshape(-1, 2)
        return img[:, 0].reshape(np.shape(x)), img[:, 1].reshape(np.shape(y))
    if not d.any():
        return x, y
    radial, dx, dy = _lens_terms(np.asarray(x, float), np.asarray(y, float), d)
    return x * radial + dx, y * radial + dy


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _lens_terms(x, y, d):
    """Radial factor and tangential + thin-prism offsets of OpenCV's model at undistorted (x, y)
    (scalars or arrays); d: the 12 coefficients k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], \
        d[10], d[11]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
    return radial, dx, dy


def lens_coefficients(distortion) -> np.ndarray | None:
    """OpenCV distortion coefficients as the 12 that `_lens_terms` takes (None: a tilted-sensor
    14-coefficient model, which only cv2 handles)."""
    d = [float(c) for c in distortion]
    if len(d) > 12 and any(d[12:]):
        return None
    return np.array((d + [0.0] * 12)[:12])


@numba.njit(cache=True, error_model="numpy", nogil=True)
def project_floor(points, px, py, rot, dz, fx, cx, d, distorted, sigma_o2, zeta):
    """Image column, depth and column noise σ_u = f_x σ_v / depth of floor points (points (G, 2),
    camera at (px, py), `rot` world → camera, `dz` the target's height above the camera; d the 12
    lens coefficients of `lens_coefficients`): bayes.CameraModel.project and column_sigma in one
    compiled pass."""
    n = points.shape[0]
    u = np.empty(n)
    depth = np.empty(n)
    sigma = np.empty(n)
    for e in range(n):
        dx, dy = points[e, 0] - px, points[e, 1] - py
        z = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
        inv = 1.0 / (z if z > 1e-9 else 1e-9)
        xn = (rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz) * inv
        if distorted:
            yn = (rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz) * inv
            radial, off_x, _ = _lens_terms(xn, yn, d)
            xn = xn * radial + off_x
        u[e] = fx * xn + cx
        depth[e] = z
        sigma[e] = fx * math.sqrt(sigma_o2 + zeta * (dx * dx + dy * dy)) / max(z, 1e-9)
    return u, depth, sigma


def column_tangent(camera: Camera, column: float | np.ndarray, row: float | None = None) -> np.ndarray:
    """tan of the horizontal angle between the optical axis and the ray through image `column`,
    positive to the LEFT (the direction of a_i). Distortion is removed and the camera's downward
    tilt τ accounted for: a ray (x, y, 1) in the camera frame points x / (cos τ - y sin τ) to the
    right of the axis on the floor plane. The row defaults to the centre row."""
    if camera.intrinsics is None:
        raise ValueError(f"camera {camera.id!r} has no intrinsics: calibrate it or give fx, cx")
    k = camera.intrinsics
    x = (np.asarray(column, float) - k.cx) / k.fx
    y = np.full_like(x, 0.0 if row is None else (row - k.cy) / k.fy)
    xu, yu = undistort_normalized(x, y, k.distortion)
    return -xu / (np.cos(camera.tilt) - yu * np.sin(camera.tilt))


def measurement_from_column(camera: Camera, column: float | np.ndarray, depth: float,
                            row: float | None = None) -> np.ndarray:
    """The paper's z_i (length units) from a detected centre column: tan(bearing) x depth, where
    `depth` is the prior mean's distance along camera i's optical axis."""
    return column_tangent(camera, column, row) * depth


def axis_depth(camera: Camera, point: np.ndarray) -> float:
    return float(camera.axis @ (np.asarray(point, float) - camera.position))


def linear_estimate(metric: Metric, subset, z: np.ndarray, seen: np.ndarray) -> Estimate:
    """The paper's linear estimator over `subset` (scene indices); z in length units (ignored
    where not seen)."""
    idx = np.asarray(list(subset), int)
    mu = np.asarray(metric.target.mean, float)
    if len(idx) == 0:
        return Estimate(mu.copy(), metric.sigma_x.copy(), ())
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
    return Estimate(mean, 0.5 * (cov + cov.T), tuple(int(i) for i in idx[seen]))


def visibility_aware_estimate(positions: np.ndarray, a: np.ndarray, noise_variance: np.ndarray,
                              prior: GaussianPrior, z: np.ndarray, seen: np.ndarray,
                              indices=None) -> Estimate:
    """Kalman update of `prior` with the cameras that saw the target: z_i = a_i^T (x - c_i) + v_i.

    positions, a: (n, 2); noise_variance: (n,) sigma_v^2; z, seen: (n,).
    """
    seen = np.asarray(seen, bool)
    mu = np.asarray(prior.mean, float)
    sigma = np.asarray(prior.cov, float)
    used = np.flatnonzero(seen)
    ids = tuple(int(i) for i in (used if indices is None else np.asarray(indices)[used]))
    if len(used) == 0:
        return Estimate(mu.copy(), sigma.copy(), ())
    h = a[used]
    innovation = np.asarray(z, float)[used] - ((mu - positions[used]) * h).sum(1)
    s = h @ sigma @ h.T + np.diag(noise_variance[used])
    gain = np.linalg.solve(s, h @ sigma).T  # Sigma H^T S^-1
    mean = mu + gain @ innovation
    cov = sigma - gain @ h @ sigma
    return Estimate(mean, 0.5 * (cov + cov.T), ids)
