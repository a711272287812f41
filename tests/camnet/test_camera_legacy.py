"""camnet.camera reproduces the copies it replaces, bit for bit where they are numpy.

The old copies (clusterhead's localization and bayes, recordings.synth, calibration's pose and
interop) are being switched to camnet.camera and deleted: every check here skips once the
function it compares with is gone (and the whole file when none is left).
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from camnet import camera


def _module(*names):
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    return None


def _attr(module, name):
    return None if module is None else getattr(module, name, None)


_scene = _module("camnet.scene", "clusterhead.scene")
_loc = _module("clusterhead.core.localization", "clusterhead.localization")
_bayes = _module("clusterhead.core.bayes", "clusterhead.bayes")
_synth = _module("recordings.synth")
_pose = _module("calibration.pose")
_interop = _module("calibration.interop")

Intrinsics = _attr(_scene, "Intrinsics")
Camera = _attr(_scene, "Camera")
undistort_normalized = _attr(_loc, "undistort_normalized")
distort_normalized = _attr(_loc, "distort_normalized")
old_lens_terms = _attr(_loc, "_lens_terms")
old_column_tangent = _attr(_loc, "column_tangent")
CameraModel = _attr(_bayes, "CameraModel")
camera_rotation = _attr(_synth, "camera_rotation")
SynthPinhole = _attr(_synth, "PinholeCamera")
project_image = _attr(_pose, "project_image")
floor_pose = _attr(_interop, "floor_pose")
world_from_floor = _attr(_interop, "world_from_floor")

if Intrinsics is None or not any(f is not None for f in (
        undistort_normalized, distort_normalized, old_lens_terms, old_column_tangent, CameraModel, camera_rotation,
        SynthPinhole, project_image, floor_pose, world_from_floor)):
    pytest.skip("the old camera copies are gone: nothing left to compare with", allow_module_level=True)


def need(*things):
    if any(t is None for t in things):
        pytest.skip("the old function this compares with is gone")


LENSES = [
    (),
    (-0.27, 0.05, 0.001, -0.0005),
    (-0.27, 0.05, 0.001, -0.0005, 0.02),
    (-0.27, 0.05, 0.001, -0.0005, 0.02, 0.1, -0.02, 0.01),
    (-0.27, 0.05, 0.001, -0.0005, 0.02, 0.1, -0.02, 0.01, 0.002, -0.001, 0.001, 0.0005),
    (-0.27, 0.05, 0.001, -0.0005, 0.02, 0.1, -0.02, 0.01, 0.002, -0.001, 0.001, 0.0005, 0.0, 0.0),  # untilted 14
    (0.0,) * 5,
]
POSES = [(0.0, 0.0), (0.7, 0.21), (-2.9, 0.35), (1.6, -0.1)]


def _grid():
    rng = np.random.default_rng(11)
    return rng.uniform(-0.6, 0.6, 500), rng.uniform(-0.45, 0.45, 500)


@pytest.mark.parametrize("dist", LENSES)
def test_distort_and_undistort_are_the_heads_bit_for_bit(dist):
    need(undistort_normalized, distort_normalized)
    x, y = _grid()
    for ours, old in ((camera.distort(x, y, dist), distort_normalized(x, y, dist)),
                      (camera.undistort(x, y, dist), undistort_normalized(x, y, dist))):
        assert np.array_equal(ours[0], old[0]) and np.array_equal(ours[1], old[1])
    for ours, old in ((camera.distort(0.3, -0.2, dist), distort_normalized(0.3, -0.2, dist)),
                      (camera.undistort(0.3, -0.2, dist), undistort_normalized(0.3, -0.2, dist))):
        assert float(ours[0]) == float(old[0]) and float(ours[1]) == float(old[1])


def test_lens_terms_are_the_heads_compiled_ones_bit_for_bit():
    need(old_lens_terms)
    x, y = _grid()
    d = camera.lens_coefficients(LENSES[4])
    for a, b in zip(camera.lens_terms(x, y, d), old_lens_terms(x, y, d[:12].copy())):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("pose", POSES)
def test_rotation_is_the_renderers_bit_for_bit_and_the_heads_to_rounding(pose):
    need(camera_rotation)
    assert np.array_equal(camera.rotation(*pose), camera_rotation(*pose))
    assert np.array_equal(camera.rotation(*pose, roll=0.0), camera_rotation(*pose))
    if CameraModel is not None:
        m = CameraModel(np.zeros(2), pose[0], pose[1], 1.0, Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0),
                        1.0, 0.0)
        assert np.abs(m.rotation() - camera.rotation(*pose)).max() <= 1e-15


@pytest.mark.parametrize("pose", POSES)
def test_rotation_is_interops_export_to_rounding(pose):
    need(world_from_floor, Camera)
    cam = Camera("c", np.array([3.0, 4.0]), pose[0], 1.0, 1.0, 0.0, height=120.0, tilt=pose[1])
    r, t = world_from_floor(cam)
    assert np.abs(r - camera.rotation(*pose)).max() <= 1e-15
    mine = camera.PinholeCamera.from_floor(cam.position, cam.height, *pose,
                                           Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0))
    assert np.allclose(mine.translation, t, rtol=0, atol=1e-12)


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("dist", LENSES[:5])
def test_project_is_pose_project_image(pose, dist):
    """calibration.pose.project_image's implied rotation, through cv2.projectPoints."""
    need(project_image)
    k = Intrinsics(640, 480, 500.0, 505.0, 319.5, 239.5, dist)
    cam = camera.PinholeCamera.from_floor((10.0, -5.0), 150.0, *pose, k)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-0.5, 0.5, 100), rng.uniform(-0.35, 0.35, 100)
    pts = cam.floor_point(np.column_stack([k.fx * x + k.cx, k.fy * y + k.cy]), 90.0, iterations=60)
    pts = pts[np.isfinite(pts).all(1)]
    cols, rows = project_image(pts[:, :2], cam.centre[:2], pose[0], k, pose[1], height=150.0, target_height=90.0)
    uv, _ = cam.project(pts)
    assert np.abs(uv - np.column_stack([cols, rows])).max() <= 1e-9


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("dist", LENSES)
def test_column_tangent_is_the_heads_bit_for_bit(pose, dist):
    need(old_column_tangent, Camera)
    k = Intrinsics(640, 480, 500.0, 505.0, 319.5, 239.5, dist)
    cam = Camera("c", np.array([1.0, 2.0]), pose[0], math.radians(60.0), 1.0, 0.001, height=50.0, tilt=pose[1],
                 intrinsics=k)
    mine = camera.PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, k)
    cols = np.linspace(0.0, 639.0, 97)
    assert np.array_equal(mine.column_tangent(cols), old_column_tangent(cam, cols))
    for row in (0.0, 200.25, 479.0):
        assert np.array_equal(mine.column_tangent(cols, row), old_column_tangent(cam, cols, row))
    assert float(mine.column_tangent(101.5)) == float(old_column_tangent(cam, 101.5))


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("dist", LENSES)
def test_project_floor_is_the_bayes_grids_bit_for_bit(pose, dist):
    need(CameraModel)
    k = Intrinsics(640, 480, 500.0, 505.0, 319.5, 239.5, dist)
    m = CameraModel(np.array([10.0, 20.0]), pose[0], pose[1], 48.0, k, 1.0, 0.001)
    mine = camera.PinholeCamera(k.fx, k.fy, k.cx, k.cy, k.distortion, np.array([10.0, 20.0, 48.0]), m.rotation())
    rng = np.random.default_rng(4)
    pts = np.array([10.0, 20.0]) + rng.uniform(-300.0, 300.0, (400, 2))
    for h in (None, 30.0, 48.0):
        u_old, d_old = m.project(pts, target_height=h)
        u, d = mine.project_floor(pts, target_height=h)
        assert np.array_equal(u, u_old) and np.array_equal(d, d_old)


@pytest.mark.parametrize("roll", [0.0, 0.2, -0.5])
@pytest.mark.parametrize("pose", POSES)
def test_floor_pose_is_interops(pose, roll):
    need(floor_pose, _attr(_interop, "WorldCamera"), _attr(_interop, "FloorFrame"))
    r = camera.rotation(*pose, roll)
    k = Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)
    wc = _interop.WorldCamera("c", k, r, -r @ np.array([1.0, 2.0, 3.0]))
    fp = floor_pose(wc, _interop.FloorFrame.make(np.zeros(3), (0.0, 0.0, 1.0)))
    assert camera.floor_pose_from_rotation(r) == (fp.theta, fp.tilt, fp.roll)
    assert np.allclose((fp.theta, fp.tilt, fp.roll), (*pose, roll), atol=1e-12)


@pytest.mark.parametrize("dist", LENSES[:5] + [LENSES[4][:12] + (0.01, -0.015)])
def test_synth_pinhole_projects_and_casts_rays_like_ours(dist):
    need(SynthPinhole, Camera, getattr(_synth, "pinhole", None))
    k = Intrinsics(640, 480, 500.0, 505.0, 319.5, 239.5, dist)
    cam = Camera("c", np.array([1.0, 2.0]), 0.4, math.radians(60.0), 1.0, 0.001, height=100.0, tilt=0.2,
                 intrinsics=k)
    old = _synth.pinhole(cam)
    mine = camera.PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, k)
    assert np.array_equal(old.R, mine.rotation) and np.array_equal(old.centre, mine.centre)
    u, v = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    uv = np.column_stack([u.ravel(), v.ravel()])
    assert np.abs(old.rays(uv) - mine.rays(uv, iterations=60)).max() <= 1e-12
    pts = mine.floor_point(uv, 0.0, iterations=60)
    pts = pts[np.isfinite(pts).all(1)]
    (uv_old, d_old), (uv_new, d_new) = old.project(pts), mine.project(pts)
    assert np.abs(uv_old - uv_new).max() <= 1e-9 and np.array_equal(d_old, d_new)
