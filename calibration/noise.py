"""The paper's noise model sigma_v^2 = sigma_o^2 + zeta * d^2, fitted to measurement residuals.

The measurement z_i of the paper is in length units: the target's lateral offset a_i . (x - c_i)
read from the image, as the cluster head reads it (`clusterhead.core.localization.column_measurement`,
`camnet.camera.PinholeCamera.lateral_offset`: the column's line on the target's plane, roll and
lens included; for a level camera depth * tan(bearing)), undistorted at the row where the target
appears. Its residual against the known floor point is v_i; d is the distance from the camera
to the point.

The fit is maximum likelihood for Gaussian v with a variance linear in (sigma_o^2, zeta); its
score equations are those of least squares of r^2 on [1, d^2] weighted by 1/sigma_v^4, which
starts the fit; Newton steps on the likelihood finish it (`calibration.variance`). The 95 %
intervals come from a seeded bootstrap that resamples placements (frames of one placement share
their error); a resample is a count per measurement (`ml_variance_fit_weighted`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calibration.pose import expected_rows, project_columns
from calibration.variance import ml_variance_fit, ml_variance_fit_weighted
from camnet.errors import UserError
from camnet.scene import Camera, Intrinsics
from clusterhead.core.localization import column_measurement

MIN_NOISE_POINTS = 8
"""Distinct floor points a camera must see to fit two noise parameters with a usable interval."""
DEFAULT_BOOTSTRAP = 300
DEFAULT_CLIP = 5.0
"""Residuals beyond this many sigma_v of a first fit are gross detection errors (another green
thing, a half-occluded marker), not the Gaussian noise the model describes; they are dropped."""


def lateral_residuals(points: np.ndarray, columns: np.ndarray, cam: Camera, intr: Intrinsics,
                      rows: np.ndarray | None = None,
                      target_height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(residual z_measured - a.(p - c), distance d) per measurement, both in length units.

    z is the cluster head's measurement of the column (`clusterhead.core.localization.column_measurement`:
    on the plane `target_height` above the floor, None: the camera's height; roll and lens
    included), linearized at the known point p, and a is the camera's a_i, so the noise fitted is
    that of what the localizers take. `rows` (pixels): where the target's centre appears, for
    undistorting its column; None: where the camera sees a target at its own height at these
    points (`expected_rows`).
    """
    points = np.asarray(points, float)
    rel = points - cam.position
    if rows is None:
        rows = expected_rows(points, cam.position, cam.theta, intr, cam.tilt, cam.height, None, cam.roll)
    z, _ = column_measurement(cam, columns, points, target_height, rows, intr)
    return z - rel @ cam.a, np.linalg.norm(rel, axis=1)


def robust_variance_fit(r: np.ndarray, d: np.ndarray, clip: float = DEFAULT_CLIP,
                        rounds: int = 4) -> tuple[float, float]:
    """ml_variance_fit after dropping residuals beyond `clip` sigma_v, repeated: a few wrong
    detections (hundreds of length units off) would otherwise set sigma_o alone."""
    r, d = np.asarray(r, float), np.asarray(d, float)
    # start from a scale the gross errors cannot move: the median absolute residual
    keep = np.abs(r) <= clip * 1.4826 * max(float(np.median(np.abs(r))), 1e-300)
    s2, zeta = ml_variance_fit(r[keep], d[keep]) if keep.sum() >= 2 else ml_variance_fit(r, d)
    for _ in range(rounds):
        new = np.abs(r) <= clip * np.sqrt(s2 + zeta * d ** 2)
        if new.sum() < 2 or np.array_equal(new, keep):
            break
        keep = new
        s2, zeta = ml_variance_fit(r[keep], d[keep])
    return s2, zeta


@dataclass(frozen=True)
class CameraResiduals:
    camera_id: str
    residuals: np.ndarray  # (M,) length units
    distances: np.ndarray  # (M,)
    groups: np.ndarray  # (M,) placement of each measurement
    n_edge: int  # measurements left out near the image edges


def camera_residuals(camera_id: str, points: np.ndarray, columns: np.ndarray, groups: np.ndarray, cam: Camera,
                     intr: Intrinsics, target_height: float | None = None,
                     edge_sigmas: float = 3.0) -> CameraResiduals:
    """Residuals of the frames where the camera saw the target, without those near the image edges.

    Near an edge only the errors pointing inward are seen (the others take the target out of the
    image), so those frames would make the noise look smaller: frames whose true column is within
    `edge_sigmas` sigma_v (from a first fit) of the edge are left out.
    """
    points = np.asarray(points, float)
    rows = expected_rows(points, cam.position, cam.theta, intr, cam.tilt, cam.height, target_height, cam.roll)
    r, d = lateral_residuals(points, columns, cam, intr, rows, target_height)
    keep = np.ones(len(r), bool)
    groups = np.asarray(groups)
    if edge_sigmas > 0 and len(r) >= 2:
        s2, zeta = robust_variance_fit(r, d)
        depth = np.maximum((points - cam.position) @ cam.axis, 1e-9)
        margin = edge_sigmas * intr.fx * np.sqrt(s2 + zeta * d ** 2) / depth
        cols = project_columns(points, cam.position, cam.theta, intr, cam.tilt, cam.height, target_height, cam.roll)
        keep = np.isfinite(cols) & (cols - margin >= 0) & (cols + margin <= intr.width - 1)
        if len(np.unique(groups[keep])) < MIN_NOISE_POINTS:
            keep[:] = True  # too few left: better slightly low than nothing (the count is reported)
    return CameraResiduals(camera_id, r[keep], d[keep], groups[keep], int((~keep).sum()))


@dataclass(frozen=True)
class NoiseFit:
    label: str  # camera id or "pooled"
    sigma_o: float
    zeta: float
    sigma_o_ci: tuple[float, float]  # 95 %
    zeta_ci: tuple[float, float]
    n_points: int  # distinct placements (groups)
    n_measurements: int
    bias: float  # mean residual (length units): a pose error shows here
    d_range: tuple[float, float]
    log_likelihood: float
    n_clipped: int = 0  # measurements dropped as gross errors

    def as_dict(self) -> dict:
        return {"camera": self.label, "sigma_o": self.sigma_o, "zeta": self.zeta,
                "sigma_o_ci95": list(self.sigma_o_ci), "zeta_ci95": list(self.zeta_ci),
                "points": self.n_points, "measurements": self.n_measurements, "bias": self.bias,
                "d_min": self.d_range[0], "d_max": self.d_range[1], "clipped": self.n_clipped}


def log_likelihood(r: np.ndarray, d: np.ndarray, s: float, zeta: float) -> float:
    var = np.maximum(s + zeta * np.asarray(d) ** 2, 1e-300)
    return float(-0.5 * np.sum(np.log(2 * np.pi * var) + np.asarray(r) ** 2 / var))


def fit_noise(label: str, r: np.ndarray, d: np.ndarray, groups: np.ndarray, *, bootstrap: int = DEFAULT_BOOTSTRAP,
              seed: int = 0, source: str | None = None, clip: float = DEFAULT_CLIP) -> NoiseFit:
    """Fit sigma_o and zeta with 95 % cluster-bootstrap intervals (seeded: reruns agree)."""
    r, d, groups = np.asarray(r, float), np.asarray(d, float), np.asarray(groups)
    uniq = np.unique(groups)
    if len(uniq) < MIN_NOISE_POINTS:
        raise UserError(f"{label}: {len(uniq)} distinct floor points with the target seen; fitting sigma_o and zeta "
                        f"needs at least {MIN_NOISE_POINTS}", source=source)
    n_clipped = 0
    if clip and clip > 0:
        s, zeta = robust_variance_fit(r, d, clip)
        keep = np.abs(r) <= clip * np.sqrt(s + zeta * d ** 2)
        n_clipped = int((~keep).sum())
        if n_clipped:
            r, d, groups = r[keep], d[keep], groups[keep]
    r2, d2 = r ** 2, d ** 2
    s, zeta = ml_variance_fit(r, d)
    uniq, inverse = np.unique(groups, return_inverse=True)
    rng = np.random.default_rng(seed)
    boot = []
    for _ in range(bootstrap):  # a resample of the groups is a count per measurement
        pick = rng.integers(0, len(uniq), len(uniq))
        counts = np.bincount(pick, minlength=len(uniq))[inverse]
        boot.append(ml_variance_fit_weighted(r2, d2, counts, (s, zeta)))
    if boot:
        b = np.array(boot)
        so_ci = tuple(float(x) for x in np.sqrt(np.percentile(b[:, 0], [2.5, 97.5])))
        z_ci = tuple(float(x) for x in np.percentile(b[:, 1], [2.5, 97.5]))
    else:
        so_ci = z_ci = (float("nan"), float("nan"))
    return NoiseFit(label, math.sqrt(s), zeta, so_ci, z_ci, len(uniq), len(r), float(np.mean(r)),
                    (float(d.min()), float(d.max())), log_likelihood(r, d, s, zeta), n_clipped)
