"""A session whose camera is bumped mid-run: the room seen from the scene's pose for a while, then
from the same place turned (theta) and tilted by a few degrees, as a camera knocked by a cleaner.

For the bump watch (`labnode.drift`, replayed through a real node) and `calibrate repose`: the
session's scene.toml is the scene as calibrated (the pose before the turn), truth.toml the pose
after it, and the background image the clean plate before it (what `calibrate reference` keeps).
The frames have the camera effects of every synthetic session (flicker, sensor noise, MJPG).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from camnet.errors import UserError
from camnet.scene import Scene, parse_scene, save_scene, scene_to_toml
from recordings.session import Session, SessionWriter, load_session
from recordings.synth.cameras import complete_scene, pinhole
from recordings.synth.options import METRES, TRUTH_FILE, RenderOptions
from recordings.synth.render import CameraRenderer, _finish
from recordings.synth.world import Box, Room3D


def render_turning_camera(out: str | Path, scene: Scene, camera_id: str, *, turn_deg: float, tilt_deg: float = 0.0,
                          before_s: float, after_s: float, seed: int = 0,
                          opts: RenderOptions = RenderOptions(supersample=2)) -> Session:
    """Render camera `camera_id` of `scene` for `before_s` s at its pose, then `after_s` s turned by
    `turn_deg` (as theta: positive left) and tilted by `tilt_deg` (positive down), into `out`."""
    scene = parse_scene(scene_to_toml(complete_scene(scene, opts)), scene.source)
    try:
        index = scene.camera_ids.index(camera_id)
    except ValueError:
        raise UserError(f"no camera {camera_id!r} in the scene", source=scene.source, field="cameras") from None
    cam = scene.cameras[index]
    turned = replace(cam, theta=cam.theta + math.radians(turn_deg), tilt=cam.tilt + math.radians(tilt_deg))
    truth = replace(scene, cameras=tuple(turned if c.id == camera_id else c for c in scene.cameras))
    real = range(len(scene.static_occluders)) if opts.render_static_occluders else ()
    ceiling = opts.ceiling * METRES[scene.units]
    boxes = [Box(scene.static_occluders[i].polygon, scene.static_occluders[i].height or ceiling, (92, 100, 118))
             for i in real]  # as render_session draws them
    room = Room3D(scene, opts, seed, boxes)
    size = (cam.intrinsics.width, cam.intrinsics.height)
    plates = [CameraRenderer(room, pinhole(c), size, opts.supersample) for c in (cam, turned)]
    n_before, n_after = round(before_s * opts.fps), round(after_s * opts.fps)
    rng = np.random.default_rng((seed, 1, index))
    gains = 1.0 + opts.flicker * np.random.default_rng((seed, 6, index)).standard_normal(n_before + n_after)
    meta = {"generator": "recordings.synth.turn", "seed": seed, "turn_camera": camera_id, "turn_at_s": before_s,
            "turn_deg": turn_deg, "tilt_deg": tilt_deg}
    with SessionWriter(out, fps=opts.fps, kind="tracking", scene=scene, quality=opts.quality, sync_every_frames=None,
                       sync_every_seconds=None, meta=meta, cameras={camera_id: size}) as w:
        save_scene(truth, Path(out) / TRUTH_FILE, header=f"the true scene after camera {camera_id} turned")
        first = plates[0]
        w.set_background(camera_id, np.clip(np.rint(first.background * first.vignette[..., None]), 0, 255)
                         .astype(np.uint8), jpeg_quality=95)
        for f in range(n_before + n_after):
            plate = plates[0] if f < n_before else plates[1]
            image = _finish(plate.background * plate.vignette[..., None], rng, opts, float(gains[f]))
            w.write(camera_id, image, f / opts.fps)
    return load_session(out)
