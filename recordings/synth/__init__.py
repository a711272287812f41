"""Deterministic synthetic sessions: a ray-cast room seen by the scene's pinhole cameras.

    python -m recordings.synth SCENE.toml (--placements N | --grid NXxNY | --points CSV | --trajectory CSV)
        --out DIR [--seed S] [--people N] [--size WxH] [--noise SIGMA_O,ZETA] ...

Every camera is a pinhole at its scene pose (position, theta, height, tilt, intrinsics with lens
distortion; `Intrinsics.from_fov` when the scene has none), modelled by camnet.camera, looking at a
room with textured walls, floor and ceiling. The target is a small green sphere (team colour
convention) on a thin tripod; static occluders (those marked real) are boxes; optional people are
cylinders with heads. Frames get vignetting, exposure flicker, sensor noise and JPEG (MJPG)
compression. All randomness comes from `numpy.random.default_rng((seed, stream, ...))`, so a seed
gives the same bytes on the same numpy/OpenCV build. `target_views(session)` gives, per frame and
camera, where the target was drawn and whether it was in view and unoccluded (for tests and the
cluster head's replay).

Modules: `options` (RenderOptions, units), `plans` (FrameSchedule: the target per frame), `cameras`
(the scene's cameras as rendered), `world` (geometry and ray casting), `textures`, `render`
(render_session), `views` (target_views); the command is recordings.commands.synth.
"""

from recordings.synth.cameras import RAY_ITERATIONS, complete_scene, pinhole
from recordings.synth.options import METRES, TRUTH_FILE, RenderOptions
from recordings.synth.plans import (FrameSchedule, grid_points, inside_with_margin, placement_plan, prior_placements,
                                    read_points, trajectory_plan)
from recordings.synth.render import (CameraRenderer, people_paths, person_objects, render_session, sigma_v,
                                     tripod_objects)
from recordings.synth.views import TargetViews, target_views, true_scene
from recordings.synth.world import Box, Column, Room3D, Rod, Sphere, trace_objects

__all__ = [
    "METRES", "RAY_ITERATIONS", "TRUTH_FILE", "Box", "CameraRenderer", "Column", "FrameSchedule", "RenderOptions",
    "Rod", "Room3D", "Sphere", "TargetViews", "complete_scene", "grid_points", "inside_with_margin", "people_paths",
    "person_objects", "pinhole", "placement_plan", "prior_placements", "read_points", "render_session", "sigma_v",
    "target_views", "trace_objects", "trajectory_plan", "tripod_objects", "true_scene",
]
