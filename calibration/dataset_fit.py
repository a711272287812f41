"""A dataset (recordings.dataset: boxes and ground truth) measured against its scene's cameras:
the noise model's residuals, and how well the calibration puts the people's feet on their boxes.

A camera's measurement of a person is its box's centre column, read at the box centre's row
(`camnet.camera.PinholeCamera.column_tangent`, roll included): the tangent of the ray's bearing
on the floor. As in `calibration.noise`, z = depth * tan(bearing) is the paper's measurement in
length units, its residual against a_i . (x - c_i) at the ground truth x is v_i, and d = |x - c_i|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.noise import CameraResiduals
from camnet.camera import PinholeCamera
from camnet.errors import UserError
from camnet.scene import Camera, Scene
from recordings.dataset import Dataset


def pinhole(cam: Camera, source: str) -> PinholeCamera:
    """The scene camera's full model; a dataset's boxes need its intrinsics and height."""
    if cam.intrinsics is None or cam.height is None:
        raise UserError(f"camera {cam.id!r} needs intrinsics and a height to be measured against boxes "
                        "(`calibrate import` or `calibrate dataset` write them)", source=source, field="cameras")
    return PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)


def dataset_scene(d: Dataset, scene: Scene | None = None) -> Scene:
    """The scene to measure with: the given one, else the dataset's own."""
    scene = scene if scene is not None else d.scene
    if scene is None:
        raise UserError("the dataset names no scene (dataset.toml: scene); pass --scene", source=str(d.path))
    return scene


def box_residuals(d: Dataset, cam: Camera, source: str) -> CameraResiduals:
    """The lateral residuals (scene units) of one camera's boxes, grouped by person.

    A box reaching past the image's left or right edge is left out (counted in `n_edge`): a
    detector clips it there, which moves its centre column inward, and a hand-drawn one past the
    edge is a guess.
    """
    ci = d.camera_index(cam.id)
    pc = pinhole(cam, source)
    w = d.cameras[ci].width
    boxes = d.boxes[:, ci]
    seen = ~np.isnan(boxes[:, 0])
    inside = seen & (boxes[:, 0] >= 0) & (boxes[:, 2] <= w)
    b, pts = boxes[inside], d.positions[inside]
    columns, rows = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2
    rel = pts - cam.position
    depth = rel @ cam.axis
    z = depth * pc.column_tangent(columns, rows)
    return CameraResiduals(cam.id, z - rel @ cam.a, np.linalg.norm(rel, axis=1), d.person[inside],
                           int(seen.sum() - inside.sum()))


@dataclass(frozen=True)
class FeetCheck:
    """How far (pixels) a camera's projection of the ground-truth feet lands from its box bottoms."""

    camera_id: str
    boxes: int
    median_px: float
    p90_px: float
    median_column_px: float  # signed: projected minus box bottom centre, a pose error shows here
    median_row_px: float

    def as_dict(self) -> dict:
        return {"camera": self.camera_id, "boxes": self.boxes, "median_px": self.median_px, "p90_px": self.p90_px,
                "median_column_px": self.median_column_px, "median_row_px": self.median_row_px}


def feet_check(d: Dataset, scene: Scene | None = None) -> list[FeetCheck]:
    """Per camera, the distance from the projection of each ground-truth floor point to its box's
    bottom centre: a few pixels when the calibration, the boxes and the positions agree."""
    scene = dataset_scene(d, scene)
    out = []
    feet = np.column_stack([d.positions, np.zeros(d.n_rows)])
    bottoms = d.bottoms()
    for ci, dc in enumerate(d.cameras):
        cam = scene.cameras[scene.camera_index([dc.camera_id])[0]]
        uv, depth = pinhole(cam, scene.source).project(feet)
        s = d.seen[:, ci] & (depth > 0)
        diff = uv[s] - bottoms[s, ci]
        if not len(diff):
            out.append(FeetCheck(dc.camera_id, 0, float("nan"), float("nan"), float("nan"), float("nan")))
            continue
        dist = np.linalg.norm(diff, axis=1)
        out.append(FeetCheck(dc.camera_id, int(s.sum()), float(np.median(dist)), float(np.percentile(dist, 90)),
                             float(np.median(diff[:, 0])), float(np.median(diff[:, 1]))))
    return out
