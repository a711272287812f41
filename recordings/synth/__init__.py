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
(render_session), `views` (target_views); the command is recordings.commands.synth. Each name is
loaded from its module on first use (`recordings.synth._lazy`), so the command's signal handlers are
in place before numpy and OpenCV load.
"""

from recordings.synth._lazy import __all__, __dir__, __getattr__  # noqa: F401  (PEP 562)
