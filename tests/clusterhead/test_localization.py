"""Localizers: the linear estimator's error covariance is the metric's; the visibility-aware
one is a correct Gaussian update; columns convert to the paper's z_i."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clusterhead.core.geometry import RoomModel, true_visibility
from clusterhead.core.localization import (
    axis_depth,
    column_tangent,
    linear_estimate,
    measurement_from_column,
    visibility_aware_estimate,
)
from clusterhead.core.metric import prepare_metric
from camnet.presets import paper_fig9_scene
from camnet.scene import Camera, GaussianPrior, Intrinsics


def _draws(scene, room, metric, subset, n, rng):
    x = rng.multivariate_normal(scene.target.mean, scene.target.cov, n)
    occ = np.stack([rng.multivariate_normal(p.mean, p.cov, n) for p in scene.moving_occluders.priors], axis=1)
    seen = true_visibility(room, x, occ, scene.moving_occluders.diameter, np.asarray(subset))
    cams = room.cameras
    a, c = cams.a[subset], cams.position[subset]
    noise = rng.standard_normal((n, len(subset))) * np.sqrt(metric.noise_variance[subset])
    z = ((x[:, None, :] - c[None]) * a[None]).sum(-1) + noise
    return x, z, seen


def test_linear_estimator_error_matches_its_covariance():
    rng = np.random.default_rng(2)
    scene = paper_fig9_scene(np.random.default_rng(7))
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
    subset = [2, 6, 11]
    x, z, seen = _draws(scene, room, metric, subset, 20_000, rng)
    errs = np.array([linear_estimate(metric, subset, z[t], seen[t]).mean - x[t] for t in range(2000)])
    est = linear_estimate(metric, subset, z[0], seen[0])
    assert (errs**2).sum(1).mean() == pytest.approx(np.trace(est.cov), rel=0.1)
    none = linear_estimate(metric, subset, z[0], np.zeros(3, bool))
    assert np.linalg.norm(none.mean - scene.target.mean) < np.sqrt(np.trace(scene.target.cov))


def test_visibility_aware_update_is_the_gaussian_posterior():
    prior = GaussianPrior(np.array([1.0, 2.0]), np.array([[4.0, 1.0], [1.0, 3.0]]))
    positions = np.array([[0.0, -10.0], [10.0, 0.0]])
    a = np.array([[1.0, 0.0], [0.0, 1.0]])  # measures x and y offsets
    noise = np.array([0.5, 2.0])
    z = np.array([1.5, 2.0 - 0.0])
    est = visibility_aware_estimate(positions, a, noise, prior, z, np.array([True, True]))
    h = a
    s = h @ prior.cov @ h.T + np.diag(noise)
    k = prior.cov @ h.T @ np.linalg.inv(s)
    innov = z - ((prior.mean - positions) * a).sum(1)
    np.testing.assert_allclose(est.mean, prior.mean + k @ innov)
    np.testing.assert_allclose(est.cov, prior.cov - k @ h @ prior.cov)
    only_first = visibility_aware_estimate(positions, a, noise, prior, z, np.array([True, False]))
    assert only_first.cameras_used == (0,)
    nothing = visibility_aware_estimate(positions, a, noise, prior, z, np.array([False, False]))
    np.testing.assert_allclose(nothing.cov, prior.cov)


def test_column_to_measurement_inverts_the_pinhole():
    k = Intrinsics.from_fov(640, 480, math.radians(47.0))
    cam = Camera("c", np.array([0.0, 0.0]), math.radians(30.0), math.radians(47.0), 1.0, 0.001, intrinsics=k)
    point = np.array([80.0, 70.0])
    rel = point - cam.position
    u = k.cx - k.fx * (cam.a @ rel) / (cam.axis @ rel)
    z = measurement_from_column(cam, u, axis_depth(cam, point))
    assert float(z) == pytest.approx(cam.a @ rel, rel=1e-9)


def test_column_to_bearing_with_tilt_and_row():
    """A tilted camera: project a 3-D point through the pinhole, recover its floor bearing."""
    k = Intrinsics.from_fov(640, 480, math.radians(60.0))
    tilt = math.radians(12.0)
    cam = Camera("c", np.array([0.0, 0.0]), 0.0, math.radians(60.0), 1.0, 0.001, height=50.0, tilt=tilt,
                 intrinsics=k)
    point = np.array([120.0, 35.0, 20.0])  # x forward, y left, z height above the floor
    rel = point - np.array([0.0, 0.0, 50.0])
    # level frame: right = -y, down = -z, forward = x; then pitch down by tilt
    right, down, fwd = -rel[1], -rel[2], rel[0]
    yc = math.cos(tilt) * down - math.sin(tilt) * fwd
    zc = math.sin(tilt) * down + math.cos(tilt) * fwd
    u, v = k.cx + k.fx * right / zc, k.cy + k.fy * yc / zc
    tangent = column_tangent(cam, u, v)
    assert float(tangent) == pytest.approx(rel[1] / rel[0], rel=1e-9)


@pytest.mark.parametrize("distortion", [
    (-0.27, 0.05, 0.001, -0.0005, 0.02),
    (-0.27, 0.05, 0.001, -0.0005, 0.02, 0.1, -0.02, 0.01),
    (-0.27, 0.05, 0.001, -0.0005, 0.02, 0.1, -0.02, 0.01, 0.002, -0.001, 0.001, 0.0005),
])
def test_undistortion_inverts_opencvs_lens_model(distortion):
    """Against OpenCV's own projection (cv2 is used here only as the reference)."""
    import cv2

    from camnet.camera import undistort as undistort_normalized

    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, (200, 2))
    obj = np.column_stack([pts, np.ones(len(pts))])
    img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), np.eye(3), np.array(distortion))
    img = img.reshape(-1, 2)
    xu, yu = undistort_normalized(img[:, 0], img[:, 1], distortion)
    np.testing.assert_allclose(np.column_stack([xu, yu]), pts, atol=1e-7)
