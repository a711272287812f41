"""What ideal nodes would answer for several people standing in a scene (tests and benchmarks of the
crowd head, clusterhead.core.crowd_head): per camera, every person a vertical cylinder of the
scene's `[people]` radius and height; the foreground runs are the union of their column intervals,
each run's bottom row its lowest foot row; the colour-marked person's `center_col` is its axis at
the scene's target height, seen unless a nearer person covers that column. Pure; no noise (the
synthetic sessions, recordings.synth, bring pixels and noise)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from camnet import protocol as P
from camnet.camera import PinholeCamera
from camnet.scene import Scene

RIM_POINTS = 8  # points around the cylinder's rims: its silhouette


def _intervals(model: PinholeCamera, xy: np.ndarray, radius: float, height: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per person: left and right columns (px), foot row (px), depth (scene units; <= 0: behind)."""
    m = len(xy)
    angles = np.linspace(0.0, 2 * math.pi, RIM_POINTS, endpoint=False)
    ring = xy[None, :, :] + radius * np.column_stack([np.cos(angles), np.sin(angles)])[:, None, :]  # (A, M, 2)
    rims = np.concatenate([np.concatenate([ring, np.full((RIM_POINTS, m, 1), z)], axis=2) for z in (0.0, height)])
    pts = np.concatenate([rims.reshape(-1, 3), np.column_stack([xy, np.zeros(m)])])  # the rims, then the feet
    uv, depth = model.project(pts)
    cols = uv[:-m, 0].reshape(-1, m)
    near = depth[:-m].reshape(-1, m).min(axis=0)
    return cols.min(axis=0), cols.max(axis=0), uv[-m:, 1], np.where(near > 1e-6, depth[-m:], -1.0)


def ideal_answers(scene: Scene, people_xy: np.ndarray, marked: int | None, frame_index: int = 0,
                  timestamp: float = 1.0, cameras: Sequence[str] | None = None) -> dict[str, P.Measurement]:
    """Camera id -> the measurement an ideal node sends with people at `people_xy` ((M, 2), scene
    units), person `marked` wearing the colour (None: nobody)."""
    xy = np.asarray(people_xy, float).reshape(-1, 2)
    radius, height = scene.people.radius, scene.people.height
    out = {}
    for cam in scene.cameras:
        if cameras is not None and cam.id not in cameras:
            continue
        model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
        w, h = cam.intrinsics.width, cam.intrinsics.height
        left, right, foot, depth = _intervals(model, xy, radius, height)
        lo, hi = np.clip(left, 0, w), np.clip(right, 0, w)
        inview = (depth > 0) & (hi - lo >= 1.0)
        spans = sorted((float(lo[i]), float(hi[i]), float(min(foot[i], h - 1.0)), i) for i in np.flatnonzero(inview))
        runs: list[list[float]] = []
        for a, b, f, _ in spans:
            if runs and a <= runs[-1][1]:
                runs[-1] = [runs[-1][0], max(runs[-1][1], b), max(runs[-1][2], f)]
            else:
                runs.append([a, b, f])
        seen, col = False, None
        if marked is not None and inview[marked]:
            uv, d = model.project(np.array([[xy[marked, 0], xy[marked, 1], scene.target_centre_height or height / 2]]))
            c = float(uv[0, 0])
            covered = [i for i in np.flatnonzero(inview) if i != marked and depth[i] < depth[marked]
                       and left[i] <= c <= right[i]]
            if 0 <= c <= w - 1 and d[0] > 0 and not covered:
                seen, col = True, c
        width_px = float(hi[marked] - lo[marked]) if seen else 0.0
        out[cam.id] = P.Measurement(scene.room.name, cam.id, frame_index, timestamp, seen, col, width_px, int(w),
                                    runs=tuple(P.ForegroundRun(a, b, f) for a, b, f in runs))
    return out
