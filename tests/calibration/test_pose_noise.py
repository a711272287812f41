"""Pose and noise fits on synthetic measurements with known truth.

Truth: 4 of the paper's lab cameras (paper-fig9, inches), a 640x480 lens with barrel
distortion, 3 deg tilt, lateral noise sigma_v^2 = sigma_o^2 + zeta d^2 per placement (drawn
through the pinhole model) plus 0.3 px of pixel noise per frame. Points uniformly over the room;
each camera sees about 55 % of them.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from calibration.noise import camera_residuals, fit_noise, lateral_residuals
from calibration.variance import ml_variance_fit
from calibration.pose import bearings, fit_pose, missed_points, project_columns, project_image
from calibration.synthetic import TrueNoise, fig9_cameras, synthetic_measurements
from camnet.errors import UserError


ROOM_LO, ROOM_HI = np.array([6.0, 6.0]), np.array([258.0, 222.0])
MODERN = TrueNoise(sigma_o=1.0, zeta=1e-4)  # inch; ~0.6 deg of bearing noise
PAPER = TrueNoise(sigma_o=1.0, zeta=0.0012)  # the paper's webcams; ~2 deg of bearing noise


def _measure(seed: int, n_points: int, noise: TrueNoise, frames: int = 1):
    cams = fig9_cameras()
    rng = np.random.default_rng(seed)
    pts = rng.uniform(ROOM_LO, ROOM_HI, size=(n_points, 2))
    meas = synthetic_measurements(cams, {c.id: noise for c in cams}, pts, rng, frames_per_point=frames)
    return cams, meas


def test_bearings_invert_the_projection():
    cam = fig9_cameras()[0]
    pts = np.array([[150.0, 60.0], [60.0, 120.0], [100.0, 100.0]])
    cols = project_columns(pts, cam.position, cam.theta, cam.intrinsics, cam.tilt)
    d = pts - cam.position
    expected = np.arctan2(d[:, 1], d[:, 0]) - cam.theta
    assert np.allclose(bearings(cols, cam.intrinsics, cam.tilt), expected, atol=1e-7)
    # the convention of the team notes: a point left of the axis has u < cx
    left = cam.position + 100 * cam.axis + 20 * cam.a
    assert project_columns(left[None], cam.position, cam.theta, cam.intrinsics)[0] < cam.intrinsics.cx


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_theta_within_0_2_deg_from_400_points(seed):
    """400 placements (about 220 seen per camera), modern-webcam noise."""
    cams, meas = _measure(seed, 400, MODERN)
    for cam in cams:
        m = meas[cam.id].visible()
        start = cam.theta + math.radians(4.0)  # the scene's rough guess
        fit = fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, start, cam.tilt)
        assert abs(math.degrees(fit.theta - cam.theta)) < 0.2, (cam.id, math.degrees(fit.theta - cam.theta))
        assert fit.n_points > 150


@pytest.mark.parametrize("seed", [0, 1])
def test_theta_within_0_2_deg_with_the_papers_noise_from_3000_points(seed):
    """With the paper's zeta = 0.0012 each bearing is ~2 deg off: 3000 placements (about 1700
    seen per camera) bring theta within 0.2 deg."""
    cams, meas = _measure(seed, 3000, PAPER)
    for cam in cams:
        m = meas[cam.id].visible()
        fit = fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, None, cam.tilt)
        assert abs(math.degrees(fit.theta - cam.theta)) < 0.2
        assert math.radians(0.03) < fit.theta_std < math.radians(0.1)  # the reported uncertainty is of the right size


def test_robust_loss_ignores_wrong_detections():
    cams, meas = _measure(5, 400, MODERN)
    cam = cams[1]
    m = meas[cam.id].visible()
    cols = m.columns.copy()
    rng = np.random.default_rng(0)
    bad = rng.choice(len(cols), size=len(cols) // 10, replace=False)  # 10 % another green thing
    cols[bad] = rng.uniform(0, cam.intrinsics.width - 1, size=len(bad))
    fit = fit_pose(cam.id, m.points, cols, cam.intrinsics, cam.position, None, cam.tilt, loss="soft_l1")
    plain = fit_pose(cam.id, m.points, cols, cam.intrinsics, cam.position, None, cam.tilt, loss="linear")
    assert abs(math.degrees(fit.theta - cam.theta)) < 0.2
    assert abs(fit.theta - cam.theta) < abs(plain.theta - cam.theta)
    assert fit.outliers[bad].mean() > 0.7 and fit.outliers.sum() < 2 * len(bad)


def test_refine_position_and_focal():
    """A camera measured 8 inches off and a focal length 4 % off are recovered."""
    cams, meas = _measure(7, 1500, MODERN)
    cam = cams[2]
    m = meas[cam.id].visible()
    wrong_pos = cam.position + np.array([6.0, -5.0])
    wrong_k = replace(cam.intrinsics, fx=cam.intrinsics.fx * 1.04, fy=cam.intrinsics.fy * 1.04)
    fit = fit_pose(cam.id, m.points, m.columns, wrong_k, wrong_pos, None, cam.tilt, refine=("position", "focal"))
    assert np.linalg.norm(fit.position - cam.position) < 1.5
    assert wrong_k.fx * fit.focal_scale == pytest.approx(cam.intrinsics.fx, rel=0.005)
    assert abs(math.degrees(fit.theta - cam.theta)) < 0.2
    assert fit.position_std is not None and np.all(fit.position_std < 1.0)


def test_points_the_camera_should_have_seen():
    cams, meas = _measure(3, 200, MODERN)
    cam = cams[0]
    m = meas[cam.id]
    seen = m.seen.copy()
    hidden = np.flatnonzero(seen)[:7]
    seen[hidden] = False
    flagged = missed_points(m.points, seen, cam.position, cam.theta, cam.intrinsics, cam.tilt, margin_px=5)
    assert set(hidden) <= set(flagged) and len(flagged) <= len(hidden) + 3
    # a static occluder between the camera and those points explains them away
    target = m.points[hidden[0]]
    mid = (target + cam.position) / 2
    box = np.array([mid + [-3, -3], mid + [3, -3], mid + [3, 3], mid + [-3, 3]])
    edges = np.stack([box, np.roll(box, -1, axis=0)], axis=1)
    flagged2 = missed_points(m.points, seen, cam.position, cam.theta, cam.intrinsics, cam.tilt, edges, 5)
    assert hidden[0] not in flagged2


def test_too_few_points_is_a_user_error():
    cam = fig9_cameras()[0]
    pts = np.array([[120.0, 80.0], [120.0, 80.0], [130.0, 90.0]])
    cols = project_columns(pts, cam.position, cam.theta, cam.intrinsics)
    with pytest.raises(UserError, match="2 distinct floor points.*at least 3"):
        fit_pose(cam.id, pts, cols, cam.intrinsics, cam.position)
    with pytest.raises(UserError, match="at least 6"):
        fit_pose(cam.id, pts, cols, cam.intrinsics, cam.position, refine=("position",))


def test_variance_fit_is_maximum_likelihood():
    """The IRLS solution is a stationary point of the Gaussian likelihood."""
    rng = np.random.default_rng(0)
    d = rng.uniform(10, 300, 3000)
    r = rng.normal(size=d.size) * np.sqrt(2.0 + 3e-4 * d ** 2)
    s, z = ml_variance_fit(r, d)
    var = s + z * d ** 2
    grad = [np.sum(1 / var - r ** 2 / var ** 2), np.sum(d ** 2 / var - r ** 2 * d ** 2 / var ** 2)]
    assert abs(grad[0]) < 1e-6 * np.sum(1 / var) and abs(grad[1]) < 1e-6 * np.sum(d ** 2 / var)
    assert s == pytest.approx(2.0, rel=0.2) and z == pytest.approx(3e-4, rel=0.1)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow  # 6000 points per case
def test_sigma_o_and_zeta_within_20_percent_from_6000_points(seed):
    """6000 placements, 2 frames each (about 3300 placements seen per camera): sigma_o and zeta
    of every camera within 20 %, the pooled fit within 10 %, and the 95 % intervals hold the truth."""
    cams, meas = _measure(seed, 6000, MODERN, frames=2)
    rs, ds, gs = [], [], []
    covered = 0
    for cam in cams:
        m = meas[cam.id].visible()
        cr = camera_residuals(cam.id, m.points, m.columns, m.groups, cam, cam.intrinsics)
        r, d = cr.residuals, cr.distances
        fit = fit_noise(cam.id, r, d, cr.groups, bootstrap=60, seed=seed)
        assert fit.n_points > 3000
        assert fit.sigma_o == pytest.approx(MODERN.sigma_o, rel=0.2), fit
        assert fit.zeta == pytest.approx(MODERN.zeta, rel=0.2), fit
        covered += fit.sigma_o_ci[0] <= MODERN.sigma_o <= fit.sigma_o_ci[1]
        covered += fit.zeta_ci[0] <= MODERN.zeta <= fit.zeta_ci[1]
        rs.append(r)
        ds.append(d)
        gs.append(np.char.add(cam.id, cr.groups.astype(str)))
    assert covered >= 6  # of 8 intervals (95 % each)
    pooled = fit_noise("pooled", np.concatenate(rs), np.concatenate(ds), np.concatenate(gs), bootstrap=0)
    assert pooled.sigma_o == pytest.approx(MODERN.sigma_o, rel=0.1)
    assert pooled.zeta == pytest.approx(MODERN.zeta, rel=0.1)


def test_bootstrap_resamples_placements_not_frames():
    """Ten frames of each placement share one error: the interval must be as wide as with one
    frame per placement, not sqrt(10) narrower."""
    cams, one = _measure(11, 600, MODERN, frames=1)
    _, ten = _measure(11, 600, MODERN, frames=10)
    widths = []
    for meas in (one, ten):
        cam = cams[1]
        m = meas[cam.id].visible()
        r, d = lateral_residuals(m.points, m.columns, cam, cam.intrinsics)
        f = fit_noise(cam.id, r, d, m.groups, bootstrap=100, seed=0)
        widths.append(f.zeta_ci[1] - f.zeta_ci[0])
    assert widths[1] > 0.6 * widths[0]


def test_noise_needs_enough_points():
    with pytest.raises(UserError, match="5 distinct floor points.*at least 8"):
        fit_noise("cam01", np.ones(10), np.arange(10.0) + 1, np.arange(10) % 5)


@pytest.mark.parametrize("off_deg", [40.0, 180.0])
def test_a_scene_theta_far_off_still_converges(off_deg):
    """A camera entered facing the wrong way in the scene: the start comes from the data."""
    cams, meas = _measure(0, 400, MODERN)
    cam = cams[0]
    m = meas[cam.id].visible()
    fit = fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, cam.theta + math.radians(off_deg),
                   cam.tilt)
    assert abs(math.degrees(fit.theta - cam.theta)) < 0.2


def test_a_rolled_camera_s_pose_and_noise_fits_take_its_roll():
    """A camera 20 deg down and rolled 3 deg (WILDTRACK's worst): noise-free columns of a marker
    at 30 in give theta back to 1e-6 deg and zero noise residuals with the roll; without it theta
    is off by 0.09 deg (bearings 0.3 deg RMS) and the noise residuals by up to 2.5 in."""
    cam = replace(fig9_cameras()[0], tilt=math.radians(20.0), roll=math.radians(3.0), height=90.0)
    rng = np.random.default_rng(3)
    pts = rng.uniform(ROOM_LO, ROOM_HI, size=(400, 2))
    cols, rows = project_image(pts, cam.position, cam.theta, cam.intrinsics, cam.tilt, cam.height, 30.0, cam.roll)
    k = cam.intrinsics
    ok = np.isfinite(cols) & (cols > 5) & (cols < k.width - 5) & (rows > 5) & (rows < k.height - 5)  # in the image
    pts, cols = pts[ok], cols[ok]
    assert len(pts) > 50
    kw = dict(tilt=cam.tilt, height=cam.height, target_height=30.0, weighted=False, edge_sigmas=0.0)
    fit = fit_pose(cam.id, pts, cols, cam.intrinsics, cam.position, cam.theta + 0.02, roll=cam.roll, **kw)
    assert math.degrees(abs(fit.theta - cam.theta)) < 1e-6
    level = fit_pose(cam.id, pts, cols, cam.intrinsics, cam.position, cam.theta + 0.02, **kw)
    assert math.degrees(abs(level.theta - cam.theta)) > 0.05 and level.rms_deg > 0.2 > 1e6 * fit.rms_deg
    res = camera_residuals(cam.id, pts, cols, np.arange(len(pts)), cam, cam.intrinsics, 30.0, edge_sigmas=0.0)
    assert np.abs(res.residuals).max() < 1e-6
    flat = camera_residuals(cam.id, pts, cols, np.arange(len(pts)), replace(cam, roll=0.0), cam.intrinsics, 30.0,
                            edge_sigmas=0.0)
    assert np.abs(flat.residuals).max() > 1.0
