"""What happens in a synthetic session, frame by frame (`FrameSchedule`): the target placed at points
(placements, calibration grids) or moving along a trajectory; floor positions in scene units."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camnet.errors import UserError
from camnet.scene import Scene
from camnet.polygons import distance_to_polygon_edges, point_in_polygon
from recordings.session import GroundTruth


@dataclass(frozen=True)
class FrameSchedule:
    """What happens in the session: the target position per frame (NaN: no target)."""

    kind: str  # a session kind (recordings.session.KINDS)
    placements: np.ndarray  # (P, 2)
    frame_placement: np.ndarray  # (F,)
    positions: np.ndarray  # (F, 2)



def placement_plan(placements: np.ndarray, frames_per_placement: int, background_frames: int,
                   kind: str = "placements") -> FrameSchedule:
    placements = np.asarray(placements, float).reshape(-1, 2)
    fp = np.concatenate([np.full(background_frames, -1),
                         np.repeat(np.arange(len(placements)), frames_per_placement)]).astype(np.int64)
    gt = GroundTruth.from_placements(placements, fp)
    return FrameSchedule(kind, placements, fp, gt.positions)


MAX_DRAWS_PER_PLACEMENT = 1000
"""A prior (with its margin) that puts under 1 draw in 1000 on the floor is refused, not drawn forever."""


def prior_placements(scene: Scene, n: int, rng: np.random.Generator, margin: float) -> np.ndarray:
    """n draws from the scene's target prior, redrawn when closer than `margin` to a wall."""
    out = []
    for _ in range(MAX_DRAWS_PER_PLACEMENT * n):
        p = rng.multivariate_normal(scene.target.mean, scene.target.cov)
        if inside_with_margin(scene, p, margin):
            out.append(p)
            if len(out) == n:
                return np.array(out)
    raise UserError(f"the target prior puts {len(out)} of {MAX_DRAWS_PER_PLACEMENT * n} draws in the room at "
                    f"{margin:g} {scene.units} from the walls; check [target] and the margin", source=scene.source,
                    field="target")


def grid_points(scene: Scene, nx: int, ny: int, margin: float) -> np.ndarray:
    lo = scene.room.boundary.min(axis=0) + margin
    hi = scene.room.boundary.max(axis=0) - margin
    xs, ys = np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny)
    pts = np.array([[x, y] for y in ys for x in xs])
    return pts[[inside_with_margin(scene, p, margin * 0.99) for p in pts]]


def trajectory_plan(times: np.ndarray, xy: np.ndarray, fps: float) -> FrameSchedule:
    n = int(math.floor((times[-1] - times[0]) * fps)) + 1
    t = times[0] + np.arange(n) / fps
    pos = np.column_stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])])
    return FrameSchedule("tracking", np.zeros((0, 2)), np.full(n, -1, np.int64), pos)


def inside_with_margin(scene: Scene, p: np.ndarray, margin: float) -> bool:
    b = scene.room.boundary
    return bool(point_in_polygon(p[None], b)[0] and distance_to_polygon_edges(p[None], b)[0] >= margin)


def read_points(path: str, columns: int) -> np.ndarray:
    """A CSV of `columns` numbers per line (a header line and # comments are skipped)."""
    rows = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise UserError(f"cannot read ({exc.strerror})", source=path) from None
    for i, line in enumerate(lines):
        line = line.split("#")[0].strip()
        if not line:
            continue
        parts = [p for p in line.replace(",", " ").split()]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows:
                continue  # header
            raise UserError(f"row {i + 1}: not numbers: {line!r}", source=path) from None
        if len(vals) != columns:
            raise UserError(f"row {i + 1}: expected {columns} numbers, got {len(vals)}: {line!r}", source=path)
        bad = [j for j, v in enumerate(vals) if not math.isfinite(v)]
        if bad:
            raise UserError(f"row {i + 1}, column {bad[0] + 1}: must be finite, got {parts[bad[0]]!r}", source=path)
        rows.append(vals)
    if not rows:
        raise UserError("no points", source=path)
    return np.array(rows)
