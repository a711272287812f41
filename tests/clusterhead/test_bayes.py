"""The Bayesian localizer: pinhole bearings, calibrated covariance, negative information."""

import math

import numpy as np
import pytest

from clusterhead.core.bayes import BayesConfig, CameraModel, Observation, bayes_estimate
from camnet.scene import Camera, GaussianPrior, Intrinsics

PRIOR = GaussianPrior(np.array([150.0, 110.0]), np.array([[35.5, -43.5], [-43.5, 126.5]]))


def camera(x, y, look_at=(132.0, 114.0), tilt_deg=0.0, height=None, fov_deg=47.0, sigma_o=1.0, zeta=0.0012):
    theta = math.atan2(look_at[1] - y, look_at[0] - x)
    return CameraModel.from_camera(Camera("c", np.array([x, y]), theta, math.radians(fov_deg), sigma_o, zeta,
                                          height=height, tilt=math.radians(tilt_deg)), 640, 480)


def fov_visibility(models, p_unoccluded=1.0):
    def vis(points):
        rows = []
        for m in models:
            d = points - m.position
            ang = np.arctan2(d[:, 1], d[:, 0]) - m.theta
            ang = (ang + np.pi) % (2 * np.pi) - np.pi
            half = math.atan(m.intrinsics.cx / m.intrinsics.fx)
            rows.append(np.where(np.abs(ang) <= half, p_unoccluded, 0.0))
        return np.array(rows)
    return vis


def test_projection_matches_the_team_convention():
    m = camera(0.0, 0.0, look_at=(1.0, 0.0))
    # A point left of the axis (+y for a camera looking along +x) has u < cx.
    u, depth = m.project(np.array([[100.0, 10.0], [100.0, 0.0]]))
    assert u[0] < m.intrinsics.cx and abs(u[1] - m.intrinsics.cx) < 1e-9
    assert np.allclose(depth, 100.0)
    expected = m.intrinsics.cx - m.intrinsics.fx * 10.0 / 100.0
    assert abs(u[0] - expected) < 1e-9


@pytest.mark.parametrize("distortion", [
    (-0.2, 0.05, 0.001, -0.001, 0.0),
    (-0.2, 0.05, 0.001, -0.001, 0.01, 0.1, -0.02, 0.01),  # rational
    (-0.2, 0.05, 0.001, -0.001, 0.01, 0.1, -0.02, 0.01, 0.002, -0.001, 0.001, 0.0005),  # thin prism
])
def test_tilted_camera_at_height_projects_like_opencv(distortion):
    import cv2

    m = camera(10.0, 20.0, tilt_deg=12.0, height=48.0)
    m = CameraModel(m.position, m.theta, m.tilt, m.height,
                    Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, distortion), 1.0, 0.0)
    pts = np.array([[120.0, 90.0], [150.0, 140.0], [90.0, 130.0]])
    u, _ = m.project(pts, target_height=30.0)
    world = np.column_stack([pts, np.full(3, 30.0)])
    r = m.rotation()
    t = -r @ np.array([*m.position, 48.0])
    img, _ = cv2.projectPoints(world, cv2.Rodrigues(r)[0], t, m.intrinsics.matrix, np.array(m.intrinsics.distortion))
    assert np.allclose(u, img[:, 0, 0], atol=1e-6)
    _, depth, sigma = m.project_with_sigma(pts, target_height=30.0)
    np.testing.assert_allclose(sigma, m.column_sigma(pts, depth), rtol=1e-12)


def simulate(models, truth, rng):
    obs = []
    for m in models:
        u, depth = m.project(truth[None])
        sig = m.column_sigma(truth[None], depth)
        obs.append(Observation(m, float(u[0] + rng.normal(0, sig[0]))))
    return obs


def test_estimate_is_accurate_and_its_covariance_is_calibrated():
    rng = np.random.default_rng(3)
    models = [camera(30.0, 0.0), camera(264.0, 135.0), camera(110.0, 228.0)]
    vis = fov_visibility(models)
    nees, errs = [], []
    for _ in range(150):
        truth = rng.multivariate_normal(PRIOR.mean, PRIOR.cov)
        res = bayes_estimate(PRIOR, simulate(models, truth, rng), vis)
        e = res.mean - truth
        errs.append(e @ e)
        nees.append(e @ np.linalg.solve(res.cov, e))
    assert math.sqrt(np.mean(errs)) < 0.4 * math.sqrt(np.trace(PRIOR.cov))
    # Normalised estimation error squared of a calibrated 2-D estimate averages 2.
    assert 1.5 < np.mean(nees) < 2.7


def test_a_camera_that_did_not_see_pushes_the_estimate_out_of_its_view():
    seen_by = camera(30.0, 0.0)
    # A narrow camera looking at the upper half of the prior, which reports "not seen".
    blind = camera(264.0, 135.0, look_at=(150.0, 125.0), fov_deg=10.0)
    truth = np.array([147.0, 100.0])
    rng = np.random.default_rng(0)
    obs_seen = simulate([seen_by], truth, rng)
    without = bayes_estimate(PRIOR, obs_seen, fov_visibility([seen_by]))
    with_neg = bayes_estimate(PRIOR, obs_seen + [Observation(blind, None)], fov_visibility([seen_by, blind]))
    # Points the blind camera would have seen are ruled out; the estimate moves away from its view.
    u, _ = blind.project(with_neg.mean[None])
    u0, _ = blind.project(without.mean[None])
    centre = blind.intrinsics.cx
    assert abs(u[0] - centre) > abs(u0[0] - centre)
    # When moving occluders make a block likely, the same "not seen" says much less.
    weak = bayes_estimate(PRIOR, obs_seen + [Observation(blind, None)], fov_visibility([seen_by, blind], 0.2))
    assert np.linalg.norm(weak.mean - without.mean) < np.linalg.norm(with_neg.mean - without.mean)


def test_nothing_seen_and_nothing_asked_returns_the_prior():
    res = bayes_estimate(PRIOR, [], lambda p: np.zeros((0, len(p))))
    assert np.allclose(res.mean, PRIOR.mean, atol=0.05)
    assert np.allclose(res.cov, PRIOR.cov, rtol=0.05)


def test_an_impossible_column_is_dropped_as_an_outlier():
    rng = np.random.default_rng(5)
    models = [camera(30.0, 0.0), camera(264.0, 135.0)]
    truth = np.array([150.0, 112.0])
    good = simulate(models, truth, rng)
    bad = Observation(camera(110.0, 228.0), 1e5)
    res = bayes_estimate(PRIOR, good + [bad], lambda p: np.ones((3, len(p))), BayesConfig())
    ref = bayes_estimate(PRIOR, good, lambda p: np.ones((2, len(p))), BayesConfig())
    assert res.rejected == (2,) and res.n_seen == 2
    assert np.allclose(res.mean, ref.mean)


def test_skipping_the_fine_pass_when_resolved_changes_nothing_that_matters():
    rng = np.random.default_rng(8)
    narrow = GaussianPrior(np.array([150.0, 110.0]), np.array([[6.0, 1.0], [1.0, 9.0]]))  # a tracker's prior
    models = [camera(30.0, 0.0), camera(264.0, 135.0)]
    vis = fov_visibility(models)
    for _ in range(10):
        truth = rng.multivariate_normal(narrow.mean, narrow.cov)
        obs = simulate(models, truth, rng)
        quick = bayes_estimate(narrow, obs, vis, BayesConfig())
        full = bayes_estimate(narrow, obs, vis, BayesConfig(resolved_cells=1e9))
        assert np.linalg.norm(quick.mean - full.mean) < 0.05 * np.sqrt(np.trace(full.cov))
        assert np.allclose(quick.cov, full.cov, rtol=0.1)
