"""Room pose of a camera from its measured centre columns of a target at known floor points.

The camera model is `camnet.camera` (one model for the head, the recordings and calibration):
a floor point is projected with `PinholeCamera.project`, and a measured column u becomes the tan
of its horizontal bearing phi (radians, counter-clockwise = to the image's left, 0 on the optical
axis) with `PinholeCamera.column_tangent`, the head's own conversion, undistorted at the row where
the target's centre appears (`expected_rows`: the marker's height when known, else the camera's
height, i.e. a horizontal ray). A floor point p seen from a camera at c with yaw theta has the
bearing angle(p - c) - theta, so theta follows by robust nonlinear least squares on the columns
(`scipy.optimize.least_squares`, soft-L1 loss by default: a few wrong detections do not pull it).
The position and the focal length can be refined too when there are enough well-spread points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from calibration.errors import BadInput
from calibration.variance import ml_variance_fit
from camnet.camera import PinholeCamera, distort, rotation, undistort
from camnet.errors import UserError
from camnet.scene import Intrinsics
from clusterhead.core.geometry import segments_cross, wrap_angle

REFINABLE = ("position", "focal")
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
MIN_POINTS_THETA = 3
"""Distinct floor points a camera must see for theta alone (one would do in theory; three give
a residual to judge the fit by)."""
EXTRA_POINTS = {"position": 3, "focal": 2}
HORIZONTAL_ROW_ROUNDS = 6
"""Rounds of undistort-the-column, distort-the-row that find where a horizontal ray lands (the
lens couples the row to the column only weakly: each round gains about two digits)."""
BEHIND_CAMERA = 1e-9
"""Depth (scene units, along the optical axis) at or below which a point is behind the camera."""


# ---------------------------------------------------------------------------- the camera model


def floor_camera(position, theta: float, intr: Intrinsics, tilt: float = 0.0,
                 height: float | None = None, roll: float = 0.0) -> PinholeCamera:
    """The `camnet.camera` model of a camera at floor `position` (scene units) with yaw `theta`,
    downward `tilt` and `roll` (radians), its centre `height` above the floor (0 when unknown: only
    heights relative to the camera's then matter)."""
    return PinholeCamera.from_floor(np.asarray(position, float), 0.0 if height is None else float(height),
                                    float(theta), float(tilt), intr, float(roll))


def scale_focal(intr: Intrinsics, factor: float) -> Intrinsics:
    """The intrinsics with fx and fy multiplied by `factor` (a refined focal length)."""
    return intr if factor == 1.0 else replace(intr, fx=intr.fx * factor, fy=intr.fy * factor)


def horizontal_row(intr: Intrinsics, tilt: float) -> float:
    """The image row (pixels, undistorted) where a horizontal ray lands for a camera pitched down
    by `tilt` (radians): the fallback row of a target at the camera's height."""
    return intr.cy - intr.fy * math.tan(tilt)


def horizontal_rows(columns, intr: Intrinsics, tilt: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Distorted image rows (pixels) where horizontal rays land at these distorted `columns`.

    Undistorted, a horizontal ray has y_n = -tan(tilt) (a rolled camera: the y_n at which the ray
    through x_n has no vertical part, a slanted line); the lens moves it by an amount that depends
    on the column, so undistorting the column and distorting the row alternate until they agree.
    """
    u = np.asarray(columns, float).ravel()
    v = np.full_like(u, horizontal_row(intr, tilt))
    lens = bool(np.any(intr.distortion))
    if len(u) == 0 or (not lens and roll == 0.0):
        return v
    r = rotation(0.0, tilt, roll)
    y_horizontal = np.full_like(u, -math.tan(tilt))
    for _ in range(HORIZONTAL_ROW_ROUNDS if lens else 1):
        xu, _ = undistort((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, intr.distortion)
        if roll != 0.0:
            y_horizontal = -(xu * r[0, 2] + r[2, 2]) / r[1, 2]
        _, yd = distort(xu, y_horizontal, intr.distortion)
        v = intr.fy * yd + intr.cy
    return v


def column_tangents(columns, intr: Intrinsics, tilt: float = 0.0, rows=None, roll: float = 0.0) -> np.ndarray:
    """tan of the horizontal bearings (positive to the image's left) of measured centre columns:
    `PinholeCamera.column_tangent`, undistorted at `rows` (pixels; None: where a horizontal ray
    lands, `horizontal_rows`)."""
    u = np.asarray(columns, float).ravel()
    v = horizontal_rows(u, intr, tilt, roll) if rows is None else np.asarray(rows, float).ravel()
    return floor_camera((0.0, 0.0), 0.0, intr, tilt, None, roll).column_tangent(u, v)


def bearings(columns, intr: Intrinsics, tilt: float = 0.0, rows=None, roll: float = 0.0) -> np.ndarray:
    """Horizontal bearings (radians, positive to the image's left) of measured centre columns."""
    return np.arctan(column_tangents(columns, intr, tilt, rows, roll))


def predicted_bearings(points: np.ndarray, position: np.ndarray, theta: float) -> np.ndarray:
    """Bearings at which a camera at `position` with yaw `theta` sees floor `points` (N, 2)."""
    d = np.asarray(points, float) - np.asarray(position, float)
    return wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - theta)


def project_image(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                  tilt: float = 0.0, height: float | None = None,
                  target_height: float | None = None, roll: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Distorted image (columns, rows), pixels, of the target at floor points (NaN behind the camera).

    With `height` or `target_height` unknown the target is taken at the camera's height.
    """
    cam = floor_camera(position, theta, intr, tilt, height, roll)
    pts = np.asarray(points, float).reshape(-1, 2)
    z = cam.centre[2] if height is None or target_height is None else float(target_height)
    world = np.column_stack([pts, np.full(len(pts), z)])
    front = (world - cam.centre) @ cam.rotation[2] > BEHIND_CAMERA
    cols = np.full(len(pts), np.nan)
    rows = np.full(len(pts), np.nan)
    if front.any():
        uv, _ = cam.project(world[front])
        cols[front], rows[front] = uv.T
    return cols, rows


def project_columns(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                    tilt: float = 0.0, height: float | None = None, target_height: float | None = None,
                    roll: float = 0.0) -> np.ndarray:
    """Distorted image columns (pixels) of floor points (NaN behind the camera)."""
    return project_image(points, position, theta, intr, tilt, height, target_height, roll)[0]


def expected_rows(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics, tilt: float,
                  height: float | None, target_height: float | None, roll: float = 0.0) -> np.ndarray:
    """Rows (pixels) where the target's centre appears at these floor points: the row its column
    is undistorted at. The marker at `target_height` when both heights are known, else at the
    camera's height (a horizontal ray); behind the camera, the horizontal ray's undistorted row."""
    rows = project_image(points, position, theta, intr, tilt, height, target_height, roll)[1]
    return np.where(np.isfinite(rows), rows, horizontal_row(intr, tilt))


def in_view(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics, tilt: float = 0.0,
            margin_px: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """True where a floor point projects inside the image width (with `margin_px` to spare)."""
    cols = project_columns(points, position, theta, intr, tilt, roll=roll)
    # a strongly distorted lens folds points far outside the FOV back into the image: check the bearing too
    half = horizontal_fov_edges(intr, tilt, roll)
    phi = predicted_bearings(points, position, theta)
    ok = np.isfinite(cols) & (cols >= margin_px) & (cols <= intr.width - 1 - margin_px)
    return ok & (phi <= half[0] + 1e-9) & (phi >= half[1] - 1e-9)


def horizontal_fov_edges(intr: Intrinsics, tilt: float = 0.0, roll: float = 0.0) -> tuple[float, float]:
    """Bearings (radians) of horizontal rays through the left (first) and right (last) image columns."""
    b = bearings([0.0, intr.width - 1.0], intr, tilt, None, roll)
    return float(b[0]), float(b[1])


def horizontal_fov(intr: Intrinsics, tilt: float = 0.0, roll: float = 0.0) -> float:
    """Horizontal field of view (radians) with the distortion taken into account."""
    left, right = horizontal_fov_edges(intr, tilt, roll)
    return left - right


# ---------------------------------------------------------------------------- the fit


@dataclass(frozen=True)
class PoseFit:
    camera_id: str
    theta: float  # radians
    position: np.ndarray  # (2,)
    focal_scale: float  # multiply fx and fy by this
    theta_std: float  # radians, from the Jacobian at the solution and the robust residual scale
    position_std: np.ndarray | None  # (2,) when refined
    residuals: np.ndarray  # (N,) bearing residuals, radians (measured - predicted)
    lateral_residuals: np.ndarray  # (N,) the paper's z residual (length units): depth * (tan measured - tan predicted)
    outliers: np.ndarray  # (N,) bool, beyond 3 robust sigmas
    edge: np.ndarray  # (N,) bool, left out: so near the image edge that its error could take it out of view
    n_points: int  # distinct floor points used
    n_measurements: int
    refined: tuple[str, ...]

    @property
    def rms_deg(self) -> float:
        r = self.residuals[~self.outliers]
        return math.degrees(float(np.sqrt(np.mean(r ** 2)))) if len(r) else float("nan")

    @property
    def rms_lateral(self) -> float:
        r = self.lateral_residuals[~self.outliers]
        return float(np.sqrt(np.mean(r ** 2))) if len(r) else float("nan")


def distinct_points(points: np.ndarray, tolerance: float = 1e-6) -> int:
    """How many distinct floor points (repeated placements count once)."""
    if len(points) == 0:
        return 0
    scale = max(float(np.abs(points).max()), 1.0)
    return len(np.unique(np.round(np.asarray(points) / (tolerance * scale)), axis=0))


def min_points(refine: tuple[str, ...]) -> int:
    """Distinct floor points a fit of theta plus the `refine`d parameters needs."""
    return MIN_POINTS_THETA + sum(EXTRA_POINTS[r] for r in refine)


@dataclass(frozen=True)
class _PoseProblem:
    """The measurements and the fixed part of the camera; x = [theta, (x, y), (log focal scale)]."""

    points: np.ndarray  # (N, 2) scene units
    columns: np.ndarray  # (N,) pixels, measured
    intr: Intrinsics
    position: np.ndarray  # (2,) the scene's
    tilt: float
    refine: tuple[str, ...]
    height: float | None
    target_height: float | None
    roll: float = 0.0

    def unpack(self, x) -> tuple[float, np.ndarray, float]:
        """(theta, position, focal scale) of a parameter vector."""
        theta = x[0]
        pos = x[1:3] if "position" in self.refine else self.position
        fs = math.exp(x[-1]) if "focal" in self.refine else 1.0
        return theta, pos, fs

    def start(self, theta0: float) -> np.ndarray:
        return np.array([theta0] + (list(self.position) if "position" in self.refine else [])
                        + ([0.0] if "focal" in self.refine else []), float)

    def predicted_columns(self, x, idx) -> np.ndarray:
        theta, pos, fs = self.unpack(x)
        cols = project_columns(self.points[idx], pos, theta, scale_focal(self.intr, fs), self.tilt, self.height,
                               self.target_height, self.roll)
        return np.where(np.isfinite(cols), cols, -4.0 * self.intr.width)  # behind the camera: a large residual

    def residual_px(self, x, idx) -> np.ndarray:
        return self.columns[idx] - self.predicted_columns(x, idx)


def _check_fit(camera_id: str, points: np.ndarray, refine: tuple[str, ...], loss: str,
               source: str | None) -> tuple[int, int]:
    """(distinct points, points needed); refuses an unknown loss or too few points."""
    if loss not in LOSSES:
        raise BadInput(f"unknown loss {loss!r} (one of {', '.join(LOSSES)})", parameter="loss")
    n_distinct = distinct_points(points)
    need = min_points(refine)
    if n_distinct < need:
        what = "theta" + "".join(f" + {r}" for r in refine)
        raise UserError(f"camera {camera_id!r} saw the target at {n_distinct} distinct floor points; "
                        f"fitting {what} needs at least {need}", source=source)
    return n_distinct, need


def _start_theta(p: _PoseProblem, theta0: float | None) -> float:
    """The scene's theta, or the circular mean of (direction to the point - bearing) when that
    explains the bearings better (a scene theta far off, or none)."""
    phi_meas = bearings(p.columns, p.intr, p.tilt, None, p.roll)
    d = p.points - p.position
    direction = np.arctan2(d[:, 1], d[:, 0])
    from_data = float(np.angle(np.mean(np.exp(1j * (direction - phi_meas)))))
    if theta0 is None or (np.median(np.abs(wrap_angle(direction - from_data - phi_meas)))
                          < np.median(np.abs(wrap_angle(direction - theta0 - phi_meas)))):
        return from_data
    return theta0


def _column_sigmas(p: _PoseProblem, sol) -> np.ndarray:
    """Each point's column noise (pixels) from the noise model fitted to a fit's residuals."""
    theta, pos, fs = p.unpack(sol.x)
    rel = p.points - pos
    depth = np.maximum(rel @ np.array([math.cos(theta), math.sin(theta)]), 1e-9)
    fx = p.intr.fx * fs
    lat_res = sol.fun * depth / fx
    ok = np.abs(sol.fun) < 3 * 1.4826 * np.median(np.abs(sol.fun)) + 1e-300
    s2, zeta = ml_variance_fit(lat_res[ok], np.linalg.norm(rel[ok], axis=1))
    s_px = fx * np.sqrt(np.maximum(s2 + zeta * (rel ** 2).sum(axis=1), 1e-300)) / depth
    return np.maximum(s_px, 0.05)  # the scan-line's own resolution floor


def _away_from_edges(p: _PoseProblem, x, s_px: np.ndarray, edge_sigmas: float, need: int) -> np.ndarray:
    """True for points whose predicted column is `edge_sigmas` column sigmas inside the image
    (all of them when too few distinct points would be left)."""
    cols = p.predicted_columns(x, np.arange(len(p.points)))
    margin = edge_sigmas * s_px
    inside = (cols - margin >= 0) & (cols + margin <= p.intr.width - 1)
    return inside if distinct_points(p.points[inside]) >= need else np.ones(len(p.points), bool)


def _first_pass(p: _PoseProblem, theta0: float, loss: str):
    """Unweighted: a plain fit sets the robust scale (the MAD of its residuals), then the robust one."""
    everything = np.arange(len(p.points))
    x0 = p.start(theta0)
    plain = least_squares(p.residual_px, x0, args=(everything,), method="lm" if len(p.points) > len(x0) else "trf")
    r0 = plain.fun
    f_scale = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), 1e-3)
    sol = least_squares(p.residual_px, plain.x, args=(everything,), loss=loss, f_scale=f_scale, method="trf",
                        x_scale="jac")
    return sol, f_scale


def _second_pass(p: _PoseProblem, sol, f_scale: float, loss: str, weighted: bool, edge_sigmas: float,
                 need: int):
    """(solution, column sigmas, used): weighted by the noise model and without the edge points."""
    sigma_px = np.full(len(p.points), f_scale)
    used = np.ones(len(p.points), bool)
    if not (weighted or edge_sigmas > 0):
        return sol, sigma_px, used
    s_px = _column_sigmas(p, sol)
    if weighted:
        sigma_px = s_px
    if edge_sigmas > 0:
        used = _away_from_edges(p, sol.x, s_px, edge_sigmas, need)
    idx = np.flatnonzero(used)
    norm = sigma_px[idx]
    sol = least_squares(lambda x: p.residual_px(x, idx) / norm, sol.x, loss=loss,
                        f_scale=2.0 if weighted else f_scale, method="trf", x_scale="jac")
    return sol, sigma_px, used


def _covariance(sol, groups: np.ndarray | None, used: np.ndarray, camera_id: str, refine: tuple[str, ...],
                source: str | None) -> tuple[np.ndarray, float]:
    """(covariance of the parameters, robust residual scale); frames of one placement count once."""
    robust_sigma = max(1.4826 * float(np.median(np.abs(sol.fun))), 1e-12)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * robust_sigma ** 2
    except np.linalg.LinAlgError:
        raise UserError(f"camera {camera_id!r}: the floor points do not constrain "
                        f"{', '.join(('theta',) + refine)} (spread them over the field of view)",
                        source=source) from None
    if groups is not None and len(groups) == len(used):
        g = np.asarray(groups)[used]
        cov *= len(g) / max(len(np.unique(g)), 1)  # frames per placement: the design effect
    return cov, robust_sigma


def fit_pose(camera_id: str, points: np.ndarray, columns: np.ndarray, intr: Intrinsics,
             position: np.ndarray, theta0: float | None = None, tilt: float = 0.0,
             refine: tuple[str, ...] = (), loss: str = "soft_l1", height: float | None = None,
             target_height: float | None = None, source: str | None = None, weighted: bool = True,
             edge_sigmas: float = 3.0, groups: np.ndarray | None = None, roll: float = 0.0) -> PoseFit:
    """Fit theta (and, if asked, position and focal length) to measured columns of known floor points.

    `points` (N, 2) are the target's floor positions where the camera saw it and `columns` (N,)
    the measured (distorted) centre columns. The residual is the reprojection error in pixels
    (the measurement's own domain: a residual in bearings would scale its noise with the focal
    length, and the fit would lengthen the focal length to shrink it). Pass 1 is unweighted;
    pass 2 (`weighted`) weights each point by the noise model sigma_o^2 + zeta d^2 fitted to
    pass 1's residuals, and leaves out points whose predicted column lies within `edge_sigmas`
    of the image edge (there only the errors pointing inward are seen: a bias). `groups` (N,):
    the placement of each measurement; frames of one still placement share their error, so the
    reported standard deviations count placements, not frames.
    """
    refine = tuple(r for r in REFINABLE if r in refine)
    p = _PoseProblem(np.asarray(points, float).reshape(-1, 2), np.asarray(columns, float).ravel(), intr,
                     np.asarray(position, float), tilt, refine, height, target_height, roll)
    n_distinct, need = _check_fit(camera_id, p.points, refine, loss, source)
    sol, f_scale = _first_pass(p, _start_theta(p, theta0), loss)
    sol, sigma_px, used = _second_pass(p, sol, f_scale, loss, weighted, edge_sigmas, need)
    cov, robust_sigma = _covariance(sol, groups, used, camera_id, refine, source)
    theta, pos, fs = p.unpack(sol.x)
    norm_all = p.residual_px(sol.x, np.arange(len(p.points))) / (sigma_px if weighted else 1.0)
    # the measured columns as the head converts them, at the rows where the fitted camera sees the target
    fitted = scale_focal(intr, fs)
    rows = expected_rows(p.points, pos, theta, fitted, tilt, height, target_height, roll)
    tangent = column_tangents(p.columns, fitted, tilt, rows, roll)
    rel = p.points - pos
    depth = rel @ np.array([math.cos(theta), math.sin(theta)])
    return PoseFit(
        camera_id=camera_id,
        theta=float(wrap_angle(theta)),
        position=np.asarray(pos, float).copy(),
        focal_scale=float(fs),
        theta_std=float(math.sqrt(max(cov[0, 0], 0.0))),
        position_std=np.sqrt(np.clip(np.diag(cov)[1:3], 0, None)) if "position" in refine else None,
        residuals=wrap_angle(np.arctan(tangent) - predicted_bearings(p.points, pos, theta)),
        lateral_residuals=depth * tangent - rel @ np.array([-math.sin(theta), math.cos(theta)]),
        outliers=np.abs(norm_all) > 3 * robust_sigma,
        edge=~used,
        n_points=n_distinct,
        n_measurements=len(p.points),
        refined=refine,
    )


# ---------------------------------------------------------------------------- missed detections


def missed_points(points: np.ndarray, seen: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                  tilt: float = 0.0, blockers: np.ndarray | None = None, margin_px: float = 5.0,
                  roll: float = 0.0) -> np.ndarray:
    """Indices of measurements where the camera should have seen the target but did not.

    "Should have": the point projects inside the image (with a margin), in front of the camera,
    and no line-of-sight blocker (segments (E, 2, 2), `clusterhead.core.geometry.scene_segments`: the
    scene's static occluders and walls) lies between them.
    """
    points = np.asarray(points, float).reshape(-1, 2)
    expected = in_view(points, position, theta, intr, tilt, margin_px, roll)
    if blockers is not None and len(points):
        # a camera on a wall sees past it, also one the scene accepted a hair outside (Room.contains)
        eps = 1e-5 * max(float(np.ptp(np.asarray(blockers).reshape(-1, 2), axis=0).max()), 1.0)
        expected &= ~segments_cross(np.asarray(position, float)[None, :], points, blockers, eps)
    return np.flatnonzero(expected & ~np.asarray(seen, bool))
