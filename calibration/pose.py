"""Room pose of a camera from its measured centre columns of a target at known floor points.

A measured column u becomes a horizontal bearing phi (radians, counter-clockwise = to the image's
left, 0 on the optical axis) once the intrinsics are applied and the lens distortion removed
(`cv2.undistortPoints`). A floor point p seen from a camera at c with yaw theta has the bearing
angle(p - c) - theta, so theta follows from the bearings by robust nonlinear least squares
(`scipy.optimize.least_squares`, soft-L1 loss by default: a few wrong detections do not pull it).
The position and the focal length can be refined too when there are enough well-spread points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration.variance import ml_variance_fit
from camnet.errors import UserError
from clusterhead.core.geometry import wrap_angle
from camnet.scene import Intrinsics

REFINABLE = ("position", "focal")
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
MIN_POINTS_THETA = 3
"""Distinct floor points a camera must see for theta alone (one would do in theory; three give
a residual to judge the fit by)."""
EXTRA_POINTS = {"position": 3, "focal": 2}


def undistort_normalized(columns: np.ndarray, rows: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Normalized, undistorted image coordinates (x right, y down) of pixel positions, (N, 2)."""
    pts = np.column_stack([np.asarray(columns, float), np.asarray(rows, float)]).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    dist = np.asarray(intr.distortion, float)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    out = cv2.undistortPoints(pts, intr.matrix, dist, criteria=criteria)
    return out.reshape(-1, 2)


def scale_focal(intr: Intrinsics, factor: float) -> Intrinsics:
    """The intrinsics with fx and fy multiplied by `factor` (a refined focal length)."""
    return intr if factor == 1.0 else replace(intr, fx=intr.fx * factor, fy=intr.fy * factor)


def horizontal_row(intr: Intrinsics, tilt: float) -> float:
    """The image row where a horizontal ray lands for a camera pitched down by `tilt` (radians).

    The scan-line gives only a column; calibration targets are set at about the cameras' height
    (docs/calibration.md), so their rays are horizontal and this row is where to undistort them.
    """
    return intr.cy - intr.fy * math.tan(tilt)


def bearings(columns, intr: Intrinsics, tilt: float = 0.0, rows=None) -> np.ndarray:
    """Horizontal bearings (radians, positive to the image's left) of measured centre columns."""
    u = np.asarray(columns, float).ravel()
    if rows is not None:
        xy = undistort_normalized(u, np.asarray(rows, float).ravel(), intr)
    else:
        # the row of a horizontal ray at this column: y_n = -tan(tilt) once undistorted; the lens
        # moves it, so alternate undistorting the column and distorting the row (converges in 2-3)
        v = np.full_like(u, horizontal_row(intr, tilt))
        dist = np.asarray(intr.distortion, float)
        for _ in range(4):
            xy = undistort_normalized(u, v, intr)
            if len(u) == 0 or not np.any(dist):
                break
            obj = np.column_stack([xy[:, 0], np.full(len(u), -math.tan(tilt)), np.ones(len(u))]).reshape(-1, 1, 3)
            v = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), intr.matrix, dist)[0].reshape(-1, 2)[:, 1]
        xy = np.column_stack([xy[:, 0], np.full(len(u), -math.tan(tilt))]) if len(u) else xy
    # camera ray (x, y, 1) pitched down by tilt: horizontal forward part cos t - y sin t, right part x
    forward = math.cos(tilt) - xy[:, 1] * math.sin(tilt)
    return np.arctan2(-xy[:, 0], forward)


def predicted_bearings(points: np.ndarray, position: np.ndarray, theta: float) -> np.ndarray:
    """Bearings at which a camera at `position` with yaw `theta` sees floor `points` (N, 2)."""
    d = np.asarray(points, float) - np.asarray(position, float)
    return wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - theta)


def project_image(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                  tilt: float = 0.0, height: float | None = None,
                  target_height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distorted image (columns, rows) of floor points (NaN behind the camera).

    With `height` or `target_height` unknown the target is taken at the camera's height.
    """
    p = np.asarray(points, float).reshape(-1, 2) - np.asarray(position, float)
    axis = np.array([math.cos(theta), math.sin(theta)])
    left = np.array([-math.sin(theta), math.cos(theta)])
    fwd, lat = p @ axis, p @ left
    up = np.zeros_like(fwd) if height is None or target_height is None else np.full_like(fwd, target_height - height)
    # world (forward, left, up) -> camera (x right, y down, z forward), pitched down by tilt
    ct, st = math.cos(tilt), math.sin(tilt)
    xc = -lat
    zc = fwd * ct - up * st
    yc = -fwd * st - up * ct
    cols = np.full(len(p), np.nan)
    rows = np.full(len(p), np.nan)
    front = zc > 1e-9
    if front.any():
        obj = np.column_stack([xc[front], yc[front], zc[front]]).reshape(-1, 1, 3)
        img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), intr.matrix, np.asarray(intr.distortion, float))
        cols[front], rows[front] = img.reshape(-1, 2).T
    return cols, rows


def project_columns(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                    tilt: float = 0.0, height: float | None = None, target_height: float | None = None) -> np.ndarray:
    """Distorted image columns of floor points (NaN behind the camera)."""
    return project_image(points, position, theta, intr, tilt, height, target_height)[0]


def expected_rows(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics, tilt: float,
                  height: float | None, target_height: float | None) -> np.ndarray | None:
    """Rows where the target's centre appears (for undistorting its column), None when unknown."""
    if height is None or target_height is None:
        return None
    rows = project_image(points, position, theta, intr, tilt, height, target_height)[1]
    return np.where(np.isfinite(rows), rows, horizontal_row(intr, tilt))


def in_view(points: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics, tilt: float = 0.0,
            margin_px: float = 0.0) -> np.ndarray:
    """True where a floor point projects inside the image width (with `margin_px` to spare)."""
    cols = project_columns(points, position, theta, intr, tilt)
    # a strongly distorted lens folds points far outside the FOV back into the image: check the bearing too
    half = horizontal_fov_edges(intr, tilt)
    phi = predicted_bearings(points, position, theta)
    ok = np.isfinite(cols) & (cols >= margin_px) & (cols <= intr.width - 1 - margin_px)
    return ok & (phi <= half[0] + 1e-9) & (phi >= half[1] - 1e-9)


def horizontal_fov_edges(intr: Intrinsics, tilt: float = 0.0) -> tuple[float, float]:
    """Bearings of the left (first) and right (last) image columns (radians)."""
    b = bearings([0.0, intr.width - 1.0], intr, tilt)
    return float(b[0]), float(b[1])


def horizontal_fov(intr: Intrinsics, tilt: float = 0.0) -> float:
    """Horizontal field of view (radians) with the distortion taken into account."""
    left, right = horizontal_fov_edges(intr, tilt)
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
    return MIN_POINTS_THETA + sum(EXTRA_POINTS[r] for r in refine)


def fit_pose(camera_id: str, points: np.ndarray, columns: np.ndarray, intr: Intrinsics,
             position: np.ndarray, theta0: float | None = None, tilt: float = 0.0,
             refine: tuple[str, ...] = (), loss: str = "soft_l1", height: float | None = None,
             target_height: float | None = None, source: str | None = None, weighted: bool = True,
             edge_sigmas: float = 3.0, groups: np.ndarray | None = None) -> PoseFit:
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
    points = np.asarray(points, float).reshape(-1, 2)
    columns = np.asarray(columns, float).ravel()
    position = np.asarray(position, float)
    refine = tuple(r for r in REFINABLE if r in refine)
    if loss not in LOSSES:
        raise UserError(f"unknown loss {loss!r} (one of {', '.join(LOSSES)})", source="--loss")
    n_distinct = distinct_points(points)
    need = min_points(refine)
    if n_distinct < need:
        what = "theta" + "".join(f" + {r}" for r in refine)
        raise UserError(f"camera {camera_id!r} saw the target at {n_distinct} distinct floor points; "
                        f"fitting {what} needs at least {need}", source=source)

    # the start: the scene's theta, or the circular mean of (direction to the point - bearing)
    # when that explains the bearings better (a scene theta far off, or none)
    phi_meas = bearings(columns, intr, tilt)
    d = points - position
    direction = np.arctan2(d[:, 1], d[:, 0])
    from_data = float(np.angle(np.mean(np.exp(1j * (direction - phi_meas)))))
    if theta0 is None or (np.median(np.abs(wrap_angle(direction - from_data - phi_meas)))
                          < np.median(np.abs(wrap_angle(direction - theta0 - phi_meas)))):
        theta0 = from_data

    def unpack(x):
        theta = x[0]
        pos = x[1:3] if "position" in refine else position
        fs = math.exp(x[-1]) if "focal" in refine else 1.0
        return theta, pos, fs

    far = 4.0 * intr.width

    def predicted_columns(x, idx):
        theta, pos, fs = unpack(x)
        k = scale_focal(intr, fs)
        cols = project_columns(points[idx], pos, theta, k, tilt, height, target_height)
        return np.where(np.isfinite(cols), cols, -far)  # behind the camera: a large residual

    def residual_px(x, idx):
        return columns[idx] - predicted_columns(x, idx)

    everything = np.arange(len(points))
    x0 = [theta0] + (list(position) if "position" in refine else []) + ([0.0] if "focal" in refine else [])
    x0 = np.array(x0, float)
    # pass 1: unweighted; the robust scale is the MAD of a plain fit's residuals
    plain = least_squares(residual_px, x0, args=(everything,), method="lm" if len(points) > len(x0) else "trf")
    r0 = plain.fun
    f_scale = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), 1e-3)
    sol = least_squares(residual_px, plain.x, args=(everything,), loss=loss, f_scale=f_scale, method="trf",
                        x_scale="jac")
    sigma_px = np.full(len(points), f_scale)
    used = np.ones(len(points), bool)
    if weighted or edge_sigmas > 0:
        theta, pos, fs = unpack(sol.x)
        rel = points - pos
        depth = np.maximum(rel @ np.array([math.cos(theta), math.sin(theta)]), 1e-9)
        fx = intr.fx * fs
        lat_res = sol.fun * depth / fx
        ok = np.abs(sol.fun) < 3 * 1.4826 * np.median(np.abs(sol.fun)) + 1e-300
        s2, zeta = ml_variance_fit(lat_res[ok], np.linalg.norm(rel[ok], axis=1))
        s_px = fx * np.sqrt(np.maximum(s2 + zeta * (rel ** 2).sum(axis=1), 1e-300)) / depth
        s_px = np.maximum(s_px, 0.05)  # the scan-line's own resolution floor
        if weighted:
            sigma_px = s_px
        if edge_sigmas > 0:
            cols = predicted_columns(sol.x, everything)
            margin = edge_sigmas * s_px
            inside = (cols - margin >= 0) & (cols + margin <= intr.width - 1)
            if distinct_points(points[inside]) >= need:
                used = inside
        idx = np.flatnonzero(used)
        norm = sigma_px[idx]
        sol = least_squares(lambda x: residual_px(x, idx) / norm, sol.x, loss=loss,
                            f_scale=2.0 if weighted else f_scale, method="trf", x_scale="jac")
    theta, pos, fs = unpack(sol.x)
    robust_sigma = max(1.4826 * float(np.median(np.abs(sol.fun))), 1e-12)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * robust_sigma ** 2
        if groups is not None and len(groups) == len(points):
            g = np.asarray(groups)[used]
            cov *= len(g) / max(len(np.unique(g)), 1)  # frames per placement: the design effect
    except np.linalg.LinAlgError:
        raise UserError(f"camera {camera_id!r}: the floor points do not constrain "
                        f"{', '.join(('theta',) + refine)} (spread them over the field of view)",
                        source=source) from None
    res_px = residual_px(sol.x, everything)
    norm_all = res_px / (sigma_px if weighted else 1.0)
    rows = expected_rows(points, pos, theta, intr, tilt, height, target_height)
    k_final = scale_focal(intr, fs)
    phi_final = bearings(columns, k_final, tilt, rows)
    rel = points - pos
    depth = rel @ np.array([math.cos(theta), math.sin(theta)])
    lateral = depth * np.tan(phi_final) - rel @ np.array([-math.sin(theta), math.cos(theta)])
    return PoseFit(
        camera_id=camera_id,
        theta=float(wrap_angle(theta)),
        position=np.asarray(pos, float).copy(),
        focal_scale=float(fs),
        theta_std=float(math.sqrt(max(cov[0, 0], 0.0))),
        position_std=np.sqrt(np.clip(np.diag(cov)[1:3], 0, None)) if "position" in refine else None,
        residuals=wrap_angle(phi_final - predicted_bearings(points, pos, theta)),
        lateral_residuals=lateral,
        outliers=np.abs(norm_all) > 3 * robust_sigma,
        edge=~used,
        n_points=n_distinct,
        n_measurements=len(points),
        refined=refine,
    )


# ---------------------------------------------------------------------------- missed detections


def missed_points(points: np.ndarray, seen: np.ndarray, position: np.ndarray, theta: float, intr: Intrinsics,
                  tilt: float = 0.0, blockers: np.ndarray | None = None, margin_px: float = 5.0) -> np.ndarray:
    """Indices of measurements where the camera should have seen the target but did not.

    "Should have": the point projects inside the image (with a margin), in front of the camera,
    and no line-of-sight blocker (segments (E, 2, 2), `clusterhead.core.geometry.scene_segments`: the
    scene's static occluders and walls) lies between them.
    """
    from clusterhead.core.geometry import segments_cross

    points = np.asarray(points, float).reshape(-1, 2)
    expected = in_view(points, position, theta, intr, tilt, margin_px)
    if blockers is not None and len(points):
        # a camera on a wall sees past it, also one the scene accepted a hair outside (Room.contains)
        eps = 1e-5 * max(float(np.ptp(np.asarray(blockers).reshape(-1, 2), axis=0).max()), 1.0)
        expected &= ~segments_cross(np.asarray(position, float)[None, :], points, blockers, eps)
    return np.flatnonzero(expected & ~np.asarray(seen, bool))
