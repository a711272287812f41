"""The tracker gives the selector a prior that follows the target and falls back to the scene's."""

import numpy as np

from camnet.scene import GaussianPrior
from clusterhead.core.tracker import Tracker, TrackerConfig, absorb_posterior, predict, start

SCENE_PRIOR = GaussianPrior(np.array([100.0, 100.0]), np.diag([400.0, 400.0]))


def test_before_first_fix_the_prior_is_the_scene_prior():
    tr = Tracker(SCENE_PRIOR)
    p = tr.prior(3.0)
    assert np.allclose(p.mean, SCENE_PRIOR.mean) and np.allclose(p.cov, SCENE_PRIOR.cov)
    tr.update(3.0, p, informative=False)  # nothing seen: still no track
    assert not tr.tracking


def test_follows_a_target_moving_at_constant_velocity():
    rng = np.random.default_rng(1)
    tr = Tracker(SCENE_PRIOR, TrackerConfig(acceleration_std=2.0))
    velocity = np.array([12.0, -6.0])
    dt = 1 / 15
    errs = []
    for n in range(60):
        t = n * dt
        truth = np.array([60.0, 120.0]) + velocity * t
        prior = tr.prior(t)
        errs.append(np.linalg.norm(prior.mean - truth))
        # A localizer's posterior under this prior: fuse a 2-unit-σ measurement.
        r = np.eye(2) * 4.0
        z = truth + rng.normal(0, 2.0, 2)
        gain = prior.cov @ np.linalg.inv(prior.cov + r)
        post = GaussianPrior(prior.mean + gain @ (z - prior.mean), (np.eye(2) - gain) @ prior.cov)
        tr.update(t, post, informative=True)
    # Late predictions track the moving target far better than the scene prior does.
    assert np.mean(errs[-20:]) < 2.5
    assert np.allclose(tr.state.mean[2:], velocity, atol=3.0)
    # The predicted covariance covers the prediction error (roughly calibrated).
    assert np.trace(tr.prior(60 * dt).cov) < np.trace(SCENE_PRIOR.cov) / 10


def test_absorbing_the_prior_itself_changes_nothing():
    cfg = TrackerConfig()
    s = predict(start(GaussianPrior(np.array([1.0, 2.0]), np.eye(2)), 0.0, cfg), 0.5, cfg)
    s2 = absorb_posterior(s, s.position, informative=False)
    assert np.allclose(s2.mean, s.mean) and np.allclose(s2.cov, s.cov)


def test_lost_track_falls_back_to_the_scene_prior():
    cfg = TrackerConfig(lost_after=1.0)
    tr = Tracker(SCENE_PRIOR, cfg)
    tr.update(0.0, GaussianPrior(np.array([50.0, 50.0]), np.eye(2)), informative=True)
    assert np.allclose(tr.prior(0.5).mean, [50.0, 50.0])
    p = tr.prior(0.5)
    tr.update(0.5, p, informative=False)  # nothing seen
    p = tr.prior(2.0)  # 2 s after the last fix
    assert np.allclose(p.mean, SCENE_PRIOR.mean) and not tr.tracking


def test_defaults_mean_the_same_motion_in_any_unit():
    inch, metre = TrackerConfig.for_units("inch"), TrackerConfig.for_units("m")
    assert abs(inch.acceleration_std * 0.0254 - metre.acceleration_std) < 1e-12
    assert abs(inch.initial_speed_std * 0.0254 - metre.initial_speed_std) < 1e-12
