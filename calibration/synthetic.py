"""Synthetic calibration measurements with known truth, for tests, docs and benchmarks.

Each camera sees each floor point inside its image with a lateral error v ~ N(0, sigma_o^2 +
zeta d^2) in length units (the paper's model; one draw per placement, as a real detection of a
still target is the same in every frame), then the point goes through the pinhole model with lens
distortion, and every frame adds its own pixel noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from calibration.measurements import CameraMeasurements
from calibration.pose import in_view, project_columns
from camnet.presets import paper_fig9_room
from camnet.scene import Camera, Intrinsics


@dataclass(frozen=True)
class TrueNoise:
    sigma_o: float
    zeta: float


def lab_intrinsics(width: int = 640, height: int = 480, fov_deg: float = 47.0) -> Intrinsics:
    """A webcam-like lens: principal point off centre, barrel distortion."""
    base = Intrinsics.from_fov(width, height, math.radians(fov_deg))
    return replace(base, cx=base.cx + 0.02 * width, cy=base.cy - 0.01 * height,
                   distortion=(-0.25, 0.08, 0.0005, -0.0003, 0.0))


def fig9_cameras(every: int = 4, tilt_deg: float = 3.0) -> tuple[Camera, ...]:
    """Every `every`-th camera of the paper's lab (inches) with `lab_intrinsics` and a downward tilt."""
    _, cams = paper_fig9_room()
    intr = lab_intrinsics()
    return tuple(replace(c, intrinsics=intr, tilt=math.radians(tilt_deg)) for c in cams[::every])


def grid_points(xmin: float, xmax: float, ymin: float, ymax: float, n: int) -> np.ndarray:
    """About n floor points on a regular grid over the rectangle."""
    aspect = (xmax - xmin) / (ymax - ymin)
    nx = max(2, int(round(np.sqrt(n * aspect))))
    ny = max(2, int(round(n / nx)))
    xs, ys = np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny)
    return np.array([[x, y] for y in ys for x in xs])


def synthetic_measurements(cameras: tuple[Camera, ...], noise: dict[str, TrueNoise], points: np.ndarray,
                           rng: np.random.Generator, frames_per_point: int = 1,
                           pixel_noise: float = 0.3) -> dict[str, CameraMeasurements]:
    """Measurements of every camera (which must have intrinsics) for the target at `points`."""
    points = np.asarray(points, float)
    out = {}
    for cam in cameras:
        intr = cam.intrinsics
        assert intr is not None, "synthetic cameras need intrinsics"
        nz = noise[cam.id]
        d = np.linalg.norm(points - cam.position, axis=1)
        v = rng.normal(size=len(points)) * np.sqrt(nz.sigma_o ** 2 + nz.zeta * d ** 2)
        shifted = points + v[:, None] * cam.a  # the lateral error moves the point along a_i at its depth
        # seen where the (noisy) image of the target is in the frame, as with a real camera: using
        # the true point instead would keep only inward errors at the edges (a bias)
        visible = in_view(shifted, cam.position, cam.theta, intr, cam.tilt, margin_px=1.0)
        cols = project_columns(shifted, cam.position, cam.theta, intr, cam.tilt)
        idx = np.repeat(np.arange(len(points)), frames_per_point)
        col = cols[idx] + rng.normal(scale=pixel_noise, size=len(idx))
        seen = visible[idx] & np.isfinite(col) & (col >= 0) & (col <= intr.width - 1)
        col = np.where(seen, col, np.nan)
        out[cam.id] = CameraMeasurements(cam.id, np.arange(len(idx)), points[idx], col, seen, idx)
    return out
