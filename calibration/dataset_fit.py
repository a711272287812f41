"""A dataset (recordings.dataset: boxes and ground truth) measured against its scene's cameras:
the noise model's residuals, and how well the calibration puts the people's feet on their boxes.

A camera's measurement of a person is its box's centre column at the box centre's row, made into
the paper's z_i = a_i^T(x - c_i) (length units) on the plane of the target's centre the way the
cluster head makes it (`clusterhead.core.localization.column_measurement`, roll and lens
included); its residual against a_i^T(x - c_i) at the ground truth x is v_i, and d = |x - c_i|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.noise import CameraResiduals
from camnet.camera import PinholeCamera
from clusterhead.core.localization import column_measurement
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


def box_residuals(d: Dataset, cam: Camera, source: str, target_height: float | None = None) -> CameraResiduals:
    """The lateral residuals (scene units) of one camera's boxes, grouped by person.

    z is what the cluster head makes of the box (`clusterhead.core.localization.column_measurement`:
    the centre column at the centre row on the plane `target_height` above the floor, the scene's
    `[target] height` when None), linearized at the ground truth, so sigma_o and zeta describe the
    measurement the localizers take. A box reaching past the image's left or right edge is left
    out (counted in `n_edge`, with the rare centre whose ray never meets that plane): a detector
    clips it there, which moves its centre column inward, and a hand-drawn one past the edge is a guess.
    """
    ci = d.camera_index(cam.id)
    pc = pinhole(cam, source)
    w = d.cameras[ci].width
    boxes = d.boxes[:, ci]
    seen = ~np.isnan(boxes[:, 0])
    keep = seen & (boxes[:, 0] >= 0) & (boxes[:, 2] <= w)
    columns, rows = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    h = target_height
    if h is not None and keep.any():
        up = pc.rays(np.column_stack([columns[keep], rows[keep]]))[:, 2]
        keep[np.flatnonzero(keep)[~(up * (h - cam.height) > 0)]] = False
    pts = d.positions[keep]
    z, _ = column_measurement(cam, columns[keep], pts, h, rows[keep])
    rel = pts - cam.position
    return CameraResiduals(cam.id, z - rel @ cam.a, np.linalg.norm(rel, axis=1), d.person[keep],
                           int(seen.sum() - keep.sum()))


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
