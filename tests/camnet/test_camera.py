"""camnet.camera, the one camera model, against OpenCV: the lens both ways for every coefficient
count, the full pose, back-projection, and the numba-compiled lens terms."""

from __future__ import annotations

import math
import zlib
from types import SimpleNamespace

import cv2
import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import camera

LENGTHS = (0, 4, 5, 8, 12, 14)
K = SimpleNamespace(fx=520.0, fy=515.0, cx=319.5, cy=241.0)
TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-15)


def seed(*parts) -> int:
    """A seed from the test's parameters, the same in every process (str hashes are salted)."""
    return zlib.crc32(repr(parts).encode())


def random_lens(n: int, rng: np.random.Generator) -> tuple[float, ...]:
    """A realistic lens with n coefficients (a webcam to a mildly wide lens; sensor tilt < 1.2°)."""
    full = np.array([
        rng.uniform(-0.35, 0.1), rng.uniform(-0.05, 0.12), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3),
        rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02), rng.uniform(-0.01, 0.01),
        rng.uniform(-1e-3, 1e-3), rng.uniform(-5e-4, 5e-4), rng.uniform(-1e-3, 1e-3), rng.uniform(-5e-4, 5e-4),
        rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)])
    return tuple(float(c) for c in full[:n])


def image_points(rng: np.random.Generator, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalized points over a 640x480 image of about 63° horizontal FOV."""
    return rng.uniform(-0.6, 0.6, n), rng.uniform(-0.45, 0.45, n)


def cv_distort_px(x, y, dist):
    obj = np.column_stack([x, y, np.ones_like(x)])
    kmat = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1.0]])
    img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), kmat, np.array(dist, float))
    return img.reshape(-1, 2)


def cv_undistort(u, v, dist):
    kmat = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1.0]])
    pts = np.column_stack([u, v]).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, kmat, np.array(dist, float), None, None, None, TIGHT).reshape(-1, 2)


# ---------------------------------------------------------------------------- lens


def test_lens_coefficients_pad_to_fourteen_and_reject_other_lengths():
    for n in LENGTHS:
        d = camera.lens_coefficients(tuple(range(1, n + 1)))
        assert d.shape == (14,) and d.dtype == np.float64
        assert list(d[:n]) == list(range(1, n + 1)) and not d[n:].any()
    assert not camera.lens_coefficients(None).any()
    for n in (1, 2, 3, 6, 7, 9, 13, 15):
        with pytest.raises(ValueError):
            camera.lens_coefficients([0.0] * n)


@pytest.mark.parametrize("n", LENGTHS)
def test_distort_matches_cv2_project_points(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(5):
        dist = random_lens(n, rng)
        x, y = image_points(rng)
        xd, yd = camera.distort(x, y, dist)
        ours = np.column_stack([K.fx * xd + K.cx, K.fy * yd + K.cy])
        assert np.abs(ours - cv_distort_px(x, y, dist)).max() <= 1e-6


@pytest.mark.parametrize("n", LENGTHS)
def test_undistort_matches_cv2_undistort_points(n):
    rng = np.random.default_rng(200 + n)
    for _ in range(5):
        dist = random_lens(n, rng)
        x, y = image_points(rng)
        uv = cv_distort_px(x, y, dist)
        xu, yu = camera.undistort((uv[:, 0] - K.cx) / K.fx, (uv[:, 1] - K.cy) / K.fy, dist)
        ours = np.column_stack([xu, yu])
        assert np.abs(ours - cv_undistort(uv[:, 0], uv[:, 1], dist)).max() <= 1e-6
        assert np.abs(ours - np.column_stack([x, y])).max() <= 1e-6  # the round trip through cv2


@pytest.mark.parametrize("n", LENGTHS)
def test_undistort_inverts_distort(n):
    rng = np.random.default_rng(300 + n)
    dist = random_lens(n, rng)
    x, y = image_points(rng)
    xu, yu = camera.undistort(*camera.distort(x, y, dist), dist)
    assert np.abs(xu - x).max() <= 1e-9 and np.abs(yu - y).max() <= 1e-9


def test_no_distortion_returns_the_inputs():
    x, y = np.array([0.1, -0.2]), np.array([0.3, 0.0])
    for dist in ((), (0.0,) * 5, (0.0,) * 14, None):
        assert camera.distort(x, y, dist)[0] is x and camera.undistort(x, y, dist)[1] is y


def test_scalars_work():
    dist = (-0.2, 0.05, 1e-3, -1e-3, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, -0.01)
    xd, yd = camera.distort(0.3, -0.2, dist)
    assert np.shape(xd) == () and np.shape(yd) == ()
    xu, yu = camera.undistort(xd, yd, dist)
    assert float(xu) == pytest.approx(0.3, abs=1e-10) and float(yu) == pytest.approx(-0.2, abs=1e-10)


def test_tilt_matrices_are_opencvs_and_inverse():
    for tx, ty in ((0.0, 0.0), (0.02, -0.01), (-0.3, 0.2)):
        m, mi = camera.tilt_matrix(tx, ty), camera.inverse_tilt_matrix(tx, ty)
        assert np.allclose(m @ mi, np.eye(3), atol=1e-14)
        # a pure tilt lens: the homography alone, compared with cv2 in the distort test's setting
        dist = (0.0,) * 12 + (tx, ty)
        x, y = np.array([0.1, -0.4, 0.5]), np.array([0.2, 0.3, -0.35])
        xd, yd = camera.distort(x, y, dist)
        assert np.abs(np.column_stack([K.fx * xd + K.cx, K.fy * yd + K.cy]) - cv_distort_px(x, y, dist)).max() < 1e-9
    assert np.array_equal(camera.tilt_matrix(0.0, 0.0), np.eye(3))


def test_compiled_lens_terms_agree_with_numpy():
    compiled = numba.njit(camera.lens_terms)
    rng = np.random.default_rng(5)
    d = camera.lens_coefficients(random_lens(14, rng))
    x, y = image_points(rng)
    for a, b in zip(compiled(x, y, d), camera.lens_terms(x, y, d)):
        assert np.array_equal(a, b)
    for a, b in zip(compiled(0.25, -0.125, d), camera.lens_terms(0.25, -0.125, d)):
        assert a == b


lens_strategy = st.tuples(
    st.sampled_from(LENGTHS), st.integers(0, 2**32 - 1),
    st.floats(-0.6, 0.6), st.floats(-0.45, 0.45))


@settings(max_examples=60, deadline=None)
@given(lens_strategy)
def test_property_undistort_of_distort_is_identity(case):
    n, seed, x, y = case
    dist = random_lens(n, np.random.default_rng(seed))
    xu, yu = camera.undistort(*camera.distort(np.array([x]), np.array([y]), dist), dist)
    # The head's fixed 20 fixed-point steps (UNDISTORT_ITERATIONS, kept for bit-identical figures)
    # reach 1e-9 on ~98 % of these lenses and points; the slowest seen in 750 000 (a strong k1 at
    # the corner) stopped 3e-6 short: 0.003 px at fx = 1000, below any detector's noise.
    assert abs(xu[0] - x) <= 1e-5 and abs(yu[0] - y) <= 1e-5


# ---------------------------------------------------------------------------- pose


def test_rotation_is_a_proper_rotation_with_the_documented_axes():
    theta, tilt = 0.7, 0.25
    r = camera.rotation(theta, tilt)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-15) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(r[2], [math.cos(tilt) * math.cos(theta), math.cos(tilt) * math.sin(theta), -math.sin(tilt)])
    assert np.allclose(r[0], [math.sin(theta), -math.cos(theta), 0.0])  # level right
    assert r[1, 2] < 0  # image down points down
    assert np.array_equal(camera.rotation(theta, tilt, 0.0), r)


def test_roll_sign():
    """Positive roll: the camera's right axis dips toward the floor (clockwise seen from behind),
    so the world horizon rises to the right in the image."""
    theta, tilt, roll = -0.4, 0.1, 0.2
    r = camera.rotation(theta, tilt, roll)
    r0 = camera.rotation(theta, tilt)
    assert np.allclose(r[2], r0[2])
    assert r[0, 2] < 0  # right axis points down
    assert np.allclose(r[0], math.cos(roll) * r0[0] + math.sin(roll) * r0[1])
    level_right = r0[0]
    in_image = r @ level_right  # (x, y) image direction of the world's level right
    assert in_image[0] > 0 and in_image[1] < 0  # right and up (y down)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (2.5, 0.3, 0.0), (-1.0, -0.2, 0.15), (3.0, 1.2, -0.6)])
def test_floor_pose_from_rotation_inverts_rotation(pose):
    got = camera.floor_pose_from_rotation(camera.rotation(*pose))
    assert np.allclose(got, pose, atol=1e-12)


# ---------------------------------------------------------------------------- the camera


def _intrinsics(dist):
    return SimpleNamespace(fx=K.fx, fy=K.fy, cx=K.cx, cy=K.cy, distortion=dist)


def _scene_points(rng, cam: camera.PinholeCamera, n=200):
    """World points in front of the camera, inside the image."""
    x, y = image_points(rng, n)
    depth = rng.uniform(50.0, 400.0, n)
    d = np.column_stack([x, y, np.ones(n)]) @ cam.rotation
    return cam.centre + depth[:, None] * d


POSES = [(0.3, 0.0, 0.0), (1.9, 0.35, 0.0), (-2.2, 0.2, 0.25), (0.8, -0.1, -0.4)]


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("pose", POSES)
def test_project_matches_cv2_with_the_full_pose(pose, n):
    rng = np.random.default_rng(seed("project", pose, n))
    dist = random_lens(n, rng)
    cam = camera.PinholeCamera.from_floor(np.array([120.0, -40.0]), 210.0, *pose[:2], _intrinsics(dist), roll=pose[2])
    pts = _scene_points(rng, cam)
    uv, depth = cam.project(pts)
    rvec, _ = cv2.Rodrigues(cam.rotation)
    ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, -cam.rotation @ cam.centre, cam.matrix,
                               np.array(dist, float))
    assert np.abs(uv - ref.reshape(-1, 2)).max() <= 1e-6
    assert np.allclose(depth, (pts - cam.centre) @ cam.rotation[2])
    assert (depth > 0).all()


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("pose", POSES)
def test_rays_and_floor_point_recover_the_points(pose, n):
    rng = np.random.default_rng(seed("rays", pose, n))
    dist = random_lens(n, rng)
    cam = camera.PinholeCamera.from_floor((0.0, 0.0), 150.0, *pose[:2], _intrinsics(dist), roll=pose[2])
    pts = _scene_points(rng, cam)
    uv, _ = cam.project(pts)
    expected = (pts - cam.centre) / np.linalg.norm(pts - cam.centre, axis=1, keepdims=True)
    assert np.abs(cam.rays(uv) - expected).max() <= 1e-6  # the default 20 iterations, to the image corners
    rays = cam.rays(uv, iterations=60)
    assert np.abs(rays - expected).max() <= 1e-10
    back = cam.floor_point(uv, pts[:, 2], iterations=60)
    ok = np.abs(rays[:, 2]) > 1e-3  # not parallel to the plane
    assert np.abs(back[ok] - pts[ok]).max() <= 1e-5


def test_floor_point_is_nan_when_the_ray_points_away():
    cam = camera.PinholeCamera.from_floor((0.0, 0.0), 100.0, 0.0, 0.2, _intrinsics(()))
    up_pixel = np.array([[K.cx, 0.0]])  # above the horizon for tilt 0.2: rays go up
    assert np.isnan(cam.floor_point(up_pixel, 0.0)).all()
    down_pixel = np.array([[K.cx, 470.0]])
    p = cam.floor_point(down_pixel, 0.0)
    assert np.isfinite(p).all() and p[0, 2] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("n", LENGTHS)
def test_project_floor_is_project_at_the_target_height(n):
    rng = np.random.default_rng(40 + n)
    dist = random_lens(n, rng)
    cam = camera.PinholeCamera.from_floor((10.0, 20.0), 48.0, 0.6, 0.2, _intrinsics(dist))
    pts = _scene_points(rng, cam)
    uv, depth = cam.project(np.column_stack([pts[:, :2], np.full(len(pts), 30.0)]))
    u, dep = cam.project_floor(pts[:, :2], target_height=30.0)
    front = depth > 1.0
    assert np.allclose(dep, depth, rtol=0, atol=1e-9)
    assert np.abs(u[front] - uv[front, 0]).max() <= 1e-8
    u0, _ = cam.project_floor(pts[:, :2])  # at the camera's height
    uv0, _ = cam.project(np.column_stack([pts[:, :2], np.full(len(pts), 48.0)]))
    assert np.abs(u0 - uv0[:, 0]).max() <= 1e-8


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("pose", POSES)
def test_column_tangent_is_the_horizontal_angle(pose, n):
    rng = np.random.default_rng(seed("tan", pose, n))
    dist = random_lens(n, rng)
    theta = pose[0]
    cam = camera.PinholeCamera.from_floor((5.0, 7.0), 120.0, theta, pose[1], _intrinsics(dist), roll=pose[2])
    pts = _scene_points(rng, cam, 50)
    uv, _ = cam.project(pts)
    rel = pts[:, :2] - cam.centre[:2]
    fwd = rel @ np.array([math.cos(theta), math.sin(theta)])
    left = rel @ np.array([-math.sin(theta), math.cos(theta)])
    tangent = cam.column_tangent(uv[:, 0], uv[:, 1])
    assert np.allclose(tangent, left / fwd, rtol=0, atol=1e-8)
    # the same through a camera that knows only its matrix (pose recovered from it)
    bare = camera.PinholeCamera(cam.fx, cam.fy, cam.cx, cam.cy, cam.distortion, cam.centre, cam.rotation)
    assert np.allclose(bare.column_tangent(uv[:, 0], uv[:, 1]), tangent, rtol=0, atol=1e-10)


def test_column_tangent_defaults_to_the_centre_row():
    cam = camera.PinholeCamera.from_floor((0.0, 0.0), 100.0, 0.0, 0.3, _intrinsics((-0.2, 0.05, 0.0, 0.0, 0.0)))
    cols = np.array([10.0, 319.5, 600.0])
    assert np.array_equal(cam.column_tangent(cols), cam.column_tangent(cols, K.cy))
    assert cam.column_tangent(K.cx) == 0.0
    assert cam.column_tangent(10.0) > 0  # left of the axis


def test_from_world_round_trips_the_opencv_pose():
    rng = np.random.default_rng(9)
    dist = random_lens(5, rng)
    cam = camera.PinholeCamera.from_floor((3.0, -4.0), 90.0, 1.1, 0.3, _intrinsics(dist), roll=0.05)
    same = camera.PinholeCamera.from_world(cam.rotation, cam.translation, _intrinsics(dist))
    assert np.allclose(same.centre, cam.centre, atol=1e-12)
    assert np.allclose(same.pose(), cam.pose(), atol=1e-12)
    pts = _scene_points(rng, cam, 20)
    assert np.allclose(same.project(pts)[0], cam.project(pts)[0], atol=1e-9)


def test_camera_validates_its_inputs():
    with pytest.raises(ValueError):
        camera.PinholeCamera.from_floor((0.0, 0.0), 1.0, 0.0, 0.0, _intrinsics((0.1, 0.2, 0.3)))
    with pytest.raises(ValueError):
        camera.PinholeCamera(1.0, 1.0, 0.0, 0.0, (), np.zeros(2), np.eye(3))


# ---------------------------------------------------------------------------- the target's plane

LAB_LENS = (-0.21, 0.06, 0.0012, -0.0007, -0.01)


def _lab_camera(tilt_deg=35.0, roll_deg=3.0, dist=LAB_LENS):
    return camera.PinholeCamera.from_floor((40.0, -30.0), 300.0, 0.6, math.radians(tilt_deg), _intrinsics(dist),
                                           roll=math.radians(roll_deg))


def test_lateral_offset_is_a_i_times_the_offset_at_the_linearization_point():
    """Tilted 35°, rolled 3°, a distorting lens: a floor point at the target's height projected to
    (column, row) and read back at itself is a_iᵀ(x − c_i), to 1e-9; and without the row too."""
    cam = _lab_camera()
    rng = np.random.default_rng(5)
    forward = np.array([math.cos(0.6), math.sin(0.6)])
    left = np.array([-math.sin(0.6), math.cos(0.6)])
    pts = cam.centre[:2] + rng.uniform(300, 700, (50, 1)) * forward + rng.uniform(-150, 150, (50, 1)) * left
    uv, depth = cam.project(np.column_stack([pts, np.full(50, 100.0)]))
    assert (depth > 0).all()
    expected = (pts - cam.centre[:2]) @ cam.floor_normal()
    z, slope = cam.lateral_offset(uv[:, 0], uv[:, 1], pts, 100.0)
    np.testing.assert_allclose(z, expected, rtol=0, atol=1e-9)
    z_rowless, _ = cam.lateral_offset(uv[:, 0], None, pts, 100.0)
    np.testing.assert_allclose(z_rowless, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.rows_at(pts, 100.0), uv[:, 1], rtol=0, atol=1e-9)
    # the slope is the frozen optical depth's: moving the linearization point along the plane
    step = np.array([3.0, -2.0])
    z2, _ = cam.lateral_offset(uv[:, 0], uv[:, 1], pts + step, 100.0)
    np.testing.assert_allclose(z2 - z, slope @ step, rtol=0, atol=1e-9)


def test_floor_normal_is_the_papers_a_without_roll_and_the_left_axis_with_it():
    for tilt in (0.0, 0.3, 0.9):
        cam = camera.PinholeCamera.from_floor((0.0, 0.0), 2.0, 1.1, tilt, _intrinsics(()))
        assert cam.floor_normal().tolist() == [-math.sin(1.1), math.cos(1.1)]
    rolled = _lab_camera()
    a = rolled.floor_normal()
    assert a @ a == pytest.approx(1.0, abs=1e-15)
    left = -rolled.rotation[0]
    np.testing.assert_allclose(a, left[:2] / np.linalg.norm(left[:2]), atol=1e-15)
    assert camera.floor_normal(*rolled.pose()).tolist() == a.tolist()
    world = camera.PinholeCamera.from_world(rolled.rotation, rolled.translation, _intrinsics(()))
    np.testing.assert_allclose(world.floor_normal(), a, atol=1e-12)


def test_a_ray_that_never_meets_the_targets_plane_is_refused():
    cam = _lab_camera(tilt_deg=10.0, roll_deg=0.0, dist=())
    with pytest.raises(camera.BeyondHorizonError, match="above the horizon"):
        cam.lateral_offset(300.0, 10.0, np.array([[500.0, 300.0]]), 100.0)  # 10° down, top rows look up
    z, _ = cam.lateral_offset(300.0, 10.0, np.array([[500.0, 300.0]]), 300.0)  # the lens's own height: a bearing
    assert np.isfinite(z).all()
    with pytest.raises(camera.BeyondHorizonError, match="below the horizon"):
        cam.lateral_offset(300.0, 400.0, np.array([[500.0, 300.0]]), 350.0)  # looks down at a plane above


@pytest.mark.parametrize("n", LENGTHS)
def test_one_pixel_undistorts_to_the_same_bits_as_an_array(n):
    """A localizer undistorts one pixel at a time (Python floats); the result is the array path's."""
    rng = np.random.default_rng(seed("one pixel", n))
    dist = random_lens(n, rng)
    x, y = image_points(rng, 50)
    many = camera.undistort(x, y, dist)
    for j in range(50):
        one = camera.undistort(x[j:j + 1], y[j:j + 1], dist)
        assert one[0].shape == (1,) and (one[0][0], one[1][0]) == (many[0][j], many[1][j])
        scalar = camera.undistort(float(x[j]), float(y[j]), dist)
        assert np.shape(scalar[0]) == () and float(scalar[0]) == many[0][j]
