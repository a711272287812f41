"""The truth a perfect node would report: per frame and camera, where the marker's centre is drawn
and whether it is in view and unoccluded (tests and the cluster head's replay use it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.errors import UserError
from camnet.scene import Scene, load_scene
from recordings.session import Session
from recordings.synth.cameras import complete_scene, pinhole
from recordings.synth.options import METRES, TRUTH_FILE, RenderOptions
from recordings.synth.render import person_objects
from recordings.synth.world import Box, ray_box, trace_objects


@dataclass(frozen=True)
class TargetViews:
    """Per frame (F) and camera (C, in session order): where the target's centre projects."""

    column: np.ndarray  # (F, C) ideal column (px, distorted image) of the marker as rendered (with offsets)
    row: np.ndarray  # (F, C)
    column_noiseless: np.ndarray  # (F, C) the same without the injected measurement offsets
    in_view: np.ndarray  # (F, C) bool: the whole marker is inside the image, in front of the camera
    unoccluded: np.ndarray  # (F, C) bool: no person or real box hides any part of the marker
    radius_px: np.ndarray  # (F, C) apparent marker radius

    @property
    def visible(self) -> np.ndarray:
        return self.in_view & self.unoccluded


def true_scene(session: Session) -> Scene:
    """The scene the pixels came from: truth.toml when the session has one, else its own scene."""
    truth = session.path / TRUTH_FILE
    if truth.is_file():
        return load_scene(truth)
    if session.scene is None:
        raise UserError("the session has no scene", source=str(session.path / "session.toml"), field="scene")
    return session.scene


def target_views(session: Session, scene: Scene | None = None) -> TargetViews:
    gt = session.ground_truth
    if gt is None or gt.marker_height is None:
        raise UserError("the session has no ground truth with a marker height",
                        source=str(session.path / "session.toml"), field="ground_truth")
    opts = RenderOptions()
    scene = complete_scene(scene or true_scene(session), opts)
    m = METRES[scene.units]
    F, C = gt.n_frames, len(session.cameras)
    col = np.full((F, C), np.nan)
    row = np.full((F, C), np.nan)
    col0 = np.full((F, C), np.nan)
    rad = np.full((F, C), np.nan)
    in_view = np.zeros((F, C), bool)
    unocc = np.zeros((F, C), bool)
    idx = np.flatnonzero(np.isfinite(gt.positions).all(1))
    if not len(idx):
        return TargetViews(col, row, col0, in_view, unocc, rad)
    boxes = [Box(scene.static_occluders[i].polygon, scene.static_occluders[i].height or opts.ceiling * m, (0, 0, 0))
             for i in gt.real_static_occluders]
    marker_r = (gt.marker_diameter or opts.marker_diameter * m) / 2
    pts0 = np.column_stack([gt.positions, np.full(F, gt.marker_height)])
    people_at = {f: [o for p in gt.people if np.isfinite(p.positions[f]).all()
                     for o in person_objects(p.positions[f], p.diameter, p.height, (0, 0, 0), m)[0]] for f in idx}
    for j, rec in enumerate(session.cameras):
        cam = next(c for c in scene.cameras if c.id == rec.camera_id)
        pc = pinhole(cam)
        off = gt.offsets[:, j] if gt.offsets is not None else np.zeros(F)
        xy = gt.positions + off[:, None] * cam.a
        pts = np.column_stack([xy, np.full(F, gt.marker_height)])
        uv, depth = pc.project(pts[idx])
        uv0, _ = pc.project(pts0[idx])
        col[idx, j], row[idx, j], col0[idx, j] = uv[:, 0], uv[:, 1], uv0[:, 0]
        r_px = pc.fx * marker_r / np.maximum(depth, 1e-9)
        rad[idx, j] = r_px
        W, H = cam.intrinsics.width, cam.intrinsics.height
        in_view[idx, j] = ((depth > marker_r) & (uv[:, 0] - r_px >= 0) & (uv[:, 0] + r_px <= W - 1)
                           & (uv[:, 1] - r_px >= 0) & (uv[:, 1] + r_px <= H - 1))
        for f in idx:
            unocc[f, j] = not _marker_hidden(pc.centre, pts[f], marker_r, people_at[f], boxes)
    return TargetViews(col, row, col0, in_view, unocc, rad)


def _marker_hidden(o: np.ndarray, centre: np.ndarray, r: float, objects: list, boxes: list) -> bool:
    """True when any of 9 points on the marker's silhouette is hidden from the camera centre."""
    if not objects and not boxes:
        return False
    v = centre - o
    dist = float(np.linalg.norm(v))
    v /= dist
    e1 = np.cross(v, [0.0, 0.0, 1.0])
    e1 /= max(np.linalg.norm(e1), 1e-12)
    e2 = np.cross(v, e1)
    ang = np.arange(8) * np.pi / 4
    samples = np.vstack([centre, centre + r * (np.outer(np.cos(ang), e1) + np.outer(np.sin(ang), e2))])
    d = samples - o
    reach = np.linalg.norm(d, axis=1)
    d /= reach[:, None]
    t = np.full(len(d), np.inf)
    if objects:
        t = np.minimum(t, trace_objects(o, d, objects)[0])
    for b in boxes:
        t = np.minimum(t, ray_box(o, d, b)[0])
    return bool((t < reach - r).any())
