"""The rendered cameras: the scene's cameras completed with what is rendered (height, intrinsics)
and their projection model, `camnet.camera.PinholeCamera` (the one camera model, with the scene's
tilt and roll)."""

from __future__ import annotations

from dataclasses import replace

from camnet.camera import PinholeCamera
from camnet.scene import Camera, Intrinsics, Scene
from recordings.synth.options import METRES, RenderOptions

RAY_ITERATIONS = 60
"""Undistortion iterations of the rendered rays: the count the bundles were first rendered with
(cv2.undistortPoints), at which camnet.camera agrees with OpenCV to rounding and the bundled
sessions rebuild byte for byte."""


def complete_scene(scene: Scene, opts: RenderOptions) -> Scene:
    """The scene with every camera's height and intrinsics filled in with what is rendered."""
    m = METRES[scene.units]
    cams = []
    for c in scene.cameras:
        intr = c.intrinsics or Intrinsics.from_fov(opts.size[0], opts.size[1], c.fov)
        cams.append(replace(c, height=c.height if c.height is not None else opts.default_camera_height * m,
                            intrinsics=intr))
    return replace(scene, cameras=tuple(cams))


def pinhole(cam: Camera) -> PinholeCamera:
    """The projection model of a completed scene camera (see `complete_scene`)."""
    assert cam.intrinsics is not None and cam.height is not None
    return PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
