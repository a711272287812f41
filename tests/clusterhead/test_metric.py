"""The metric: closed form without occlusion, and agreement with Monte Carlo of the same linear
estimator under true geometric occlusion (discs, polygons, FOV)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, information_form_mse, prepare_metric
from clusterhead.core.occlusion import camera_stadium_probability
from camnet.presets import paper_fig6_scene, paper_fig9_scene

from .helpers import empirical_mse, ring_scene


def test_no_occluders_unlimited_fov_equals_information_form():
    scene = ring_scene(n=7, fov_deg=179.9, target_cov=((80.0, 25.0), (25.0, 30.0)))
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, (), 0.0)
    for subset in ([0], [1, 4], [0, 2, 3, 6], list(range(7))):
        expected = information_form_mse(scene.target.cov, room.cameras.a[subset],
                                        room.cameras.noise_variance(scene.target.mean)[subset])
        assert metric.mse(subset) == pytest.approx(expected, rel=1e-9)


def test_empty_subset_and_blind_cameras_fall_back_to_the_prior():
    scene = ring_scene(n=4, fov_deg=10.0, target_mean=(0.0, 60.0), target_cov=((4.0, 0.0), (0.0, 4.0)))
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, (), 0.0)
    prior = float(np.trace(scene.target.cov))
    assert metric.mse([]) == pytest.approx(prior)
    blind = [i for i in range(4) if metric.visibility_probability()[i] == 0]
    assert blind, "some camera must be unable to see this prior"
    assert metric.mse(blind) == pytest.approx(prior)  # singular Sigma_z: no crash, the prior


@pytest.mark.parametrize("model", ["exact", "paper"])
def test_no_camera_can_see_the_prior_with_moving_occluders(model):
    from clusterhead.core.localization import linear_estimate
    from camnet.scene import GaussianPrior
    from clusterhead.core.selection import METHODS, select

    scene = ring_scene(n=4, fov_deg=1.0, target_mean=(50.0, 50.0), target_cov=((1.0, 0.0), (0.0, 1.0)))
    occluders = [GaussianPrior(np.zeros(2), np.eye(2) * 50.0)]
    metric = prepare_metric(RoomModel(scene), scene.target, occluders, 5.0, MetricConfig(model))
    assert len(metric.active) == 0
    for method in METHODS:
        assert select(method, metric, 2).mse == pytest.approx(2.0)
    est = linear_estimate(metric, [0, 1], np.array([1.0, 2.0]), np.array([True, True]))
    np.testing.assert_allclose(est.mean, scene.target.mean)


@lru_cache(maxsize=None)
def _relative_errors(make, model, seeds, drops=30_000):
    rng = np.random.default_rng(11)
    errors = []
    for seed in seeds:
        scene = make(np.random.default_rng(seed))
        room = RoomModel(scene)
        metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter,
                                MetricConfig(model))
        for k in (2, 4, 6):
            subset = rng.choice(room.n, k, replace=False)
            emp = empirical_mse(room, scene, metric, subset, drops, rng)
            errors.append(metric.mse(subset) / emp - 1.0)
    return tuple(errors)


@pytest.mark.parametrize("make", [paper_fig6_scene, paper_fig9_scene], ids=["fig6-D2", "fig9-D12"])
@pytest.mark.slow  # a Monte-Carlo reference
def test_exact_model_predicts_the_real_mse_within_3_percent(make):
    errors = np.array(_relative_errors(make, "exact", seeds=tuple(range(300, 306))))
    assert np.abs(errors).mean() < 0.03, errors


@pytest.mark.slow  # a Monte-Carlo reference
def test_paper_model_is_accurate_for_small_discs_only():
    small = np.array(_relative_errors(paper_fig6_scene, "paper", seeds=tuple(range(310, 314))))
    assert np.abs(small).mean() < 0.03, small
    large = np.array(_relative_errors(paper_fig9_scene, "paper", seeds=tuple(range(300, 306))))
    exact = np.array(_relative_errors(paper_fig9_scene, "exact", seeds=tuple(range(300, 306))))
    # approximation (c) ignores that one occluder can block two cameras: it underestimates
    assert large.mean() < exact.mean() - 0.01


def test_quadrature_default_is_converged():
    scene = paper_fig9_scene(np.random.default_rng(21))
    room = RoomModel(scene)
    args = (room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
    ref = prepare_metric(*args, MetricConfig(quadrature_points=8192, coarse_nodes=25))
    default = prepare_metric(*args)
    for subset in ([0, 5], [2, 7, 11], [1, 4, 9, 13, 15]):
        assert default.mse(subset) == pytest.approx(ref.mse(subset), rel=0.01)


@pytest.mark.parametrize("relative_std", [0.1, 0.25, 0.5])
def test_the_adaptive_lattice_of_a_small_prior_keeps_the_mse(relative_std):
    """A tracker's prior (a fraction of the occluders' smallest spread) against D = 12 in
    occluders: fewer lattice nodes, the same MSE to well within the quadrature's own 1 % (1e-3)."""
    from clusterhead.core.occlusion import OccluderTables
    from camnet.scene import GaussianPrior

    scene = paper_fig9_scene(np.random.default_rng(8))
    room = RoomModel(scene)
    occ = scene.moving_occluders
    spread = float(OccluderTables.from_priors(occ.priors, occ.diameter).min_std.min())
    prior_std = relative_std * spread
    target = GaussianPrior(scene.target.mean, np.diag([prior_std**2, (0.7 * prior_std) ** 2]))
    adaptive = prepare_metric(room, target, occ.priors, occ.diameter)
    full = prepare_metric(room, target, occ.priors, occ.diameter, MetricConfig(adaptive_lattice=False))
    assert len(adaptive.rule.coarse_points) < len(full.rule.coarse_points)
    for subset in ([0, 5], [2, 7, 11], [1, 4, 9, 13, 15]):
        assert adaptive.mse(subset) == pytest.approx(full.mse(subset), rel=1e-3)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 8))
def test_adding_a_camera_never_raises_the_mse(seed, k):
    rng = np.random.default_rng(seed)
    scene = paper_fig9_scene(rng)
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
    order = rng.permutation(room.n)
    subset = list(order[:k])
    extra = int(order[k])
    assert metric.mse(subset + [extra]) <= metric.mse(subset) + 1e-9 * metric.prior_trace
    assert 0.0 <= metric.mse(subset) <= metric.prior_trace + 1e-9


@pytest.mark.parametrize("preset", [paper_fig6_scene, paper_fig9_scene])
def test_per_camera_moments_are_the_quadrature_sums(preset):
    """The compiled pass behind B_i, Sigma_z[i, i] and E[p_ii] gives the plain quadrature sums of
    p_ii(x) = I_i(x) prod_s (1 - q) over the fine points (numpy, from the same visibilities)."""
    scene = preset(np.random.default_rng(3))
    room = RoomModel(scene)
    mo = scene.moving_occluders
    metric = prepare_metric(room, scene.target, mo.priors, mo.diameter)
    act = metric.active
    w, off = metric.rule.weights, metric.offsets
    a = room.cameras.a[act]
    q = camera_stadium_probability(room.cameras.position[act], metric.coarse, metric.occluders)
    fine = metric.rule.fine_from_coarse
    keep = np.exp(np.log(np.maximum(1.0 - q, 1e-12)).sum(-1))  # (cameras, coarse nodes)
    dense = np.zeros((len(w), keep.shape[1]))
    np.add.at(dense, (np.arange(len(w))[:, None], fine.index), fine.weight)
    p_ii = room.static_visibility(metric.points, act) * np.exp(np.log(keep) @ dense.T)
    assert np.allclose(metric._g, p_ii * (off @ a.T).T, rtol=1e-12, atol=1e-12)
    assert np.allclose(metric._wg, metric._g * w, rtol=1e-14, atol=0)
    yw = p_ii * w
    second = np.einsum("il,la,lb->iab", yw, off, off)
    b = np.einsum("iab,ib->ia", second, a)
    rho = ((yw @ off) * a).sum(1)
    kdiag = np.einsum("ia,ia->i", b, a) - rho**2 + yw.sum(1) * metric.noise_variance[act]
    assert metric.visibility_probability()[act] == pytest.approx(yw.sum(1), rel=1e-9, abs=1e-12)
    assert metric.cross_covariance(act) == pytest.approx(b, rel=1e-9, abs=1e-9)
    assert metric.z_variance(act) == pytest.approx(kdiag, rel=1e-9, abs=1e-9)
    assert metric.z_mean_offset(act) == pytest.approx(rho, rel=1e-9, abs=1e-9)
