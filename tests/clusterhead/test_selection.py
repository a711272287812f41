"""Selectors: optimal equals plain enumeration, greedy never beats optimal, baselines are sane."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from camnet.presets import paper_fig6_scene, paper_fig9_scene
from clusterhead.core.selection import (
    METHODS,
    closest,
    completion_bound,
    enumerate_optimum,
    greedy,
    optimal,
    select,
    uniform,
)


def _metric(scene):
    room = RoomModel(scene)
    return prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)


def _small_scene(seed: int, n: int):
    """A fig6-like room with n <= 12 cameras."""
    from camnet.presets import paper_fig6_scene as make

    return make(np.random.default_rng(seed), n_cameras=n)


@settings(max_examples=16, deadline=None)
@given(seed=st.integers(0, 5000), n=st.integers(5, 12), k=st.integers(1, 6), model=st.sampled_from(["exact", "paper"]))
def test_optimal_equals_plain_enumeration_and_greedy_never_beats_it(seed, n, k, model):
    k = min(k, n)
    scene = _small_scene(seed, n)
    metric = prepare_metric(RoomModel(scene), scene.target, scene.moving_occluders.priors,
                            scene.moving_occluders.diameter, MetricConfig(occlusion_model=model))
    best = enumerate_optimum(metric, k)
    opt = optimal(metric, k)
    g = greedy(metric, k)
    assert opt.mse == pytest.approx(best.mse, rel=1e-9, abs=1e-9)
    assert metric.mse(opt.cameras) == pytest.approx(opt.mse, rel=1e-9, abs=1e-9)
    assert g.mse >= opt.mse - 1e-9 * metric.prior_trace
    assert metric.mse(g.cameras) == pytest.approx(g.mse, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("seed", [3, 11])
def test_optimal_on_the_paper_room_matches_enumeration(seed):
    """The experiment's room (16 cameras, D = 12 in): large occluders, so the part of each camera's
    variance that is not linear in the target (what the signal-to-noise bound discounts) is large."""
    metric = _metric(paper_fig9_scene(np.random.default_rng(seed)))
    for k in (2, 3, 4):
        assert optimal(metric, k).mse == pytest.approx(enumerate_optimum(metric, k).mse, rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_returns_k_distinct_cameras_and_their_mse(method):
    metric = _metric(paper_fig6_scene(np.random.default_rng(8)))
    for k in (1, 3, 9):
        sel = select(method, metric, k)
        assert len(sel.cameras) == k == len(set(sel.cameras))
        assert sel.mse == pytest.approx(metric.mse(sel.cameras), rel=1e-9)


def test_closest_picks_the_nearest_cameras_that_can_see():
    metric = _metric(paper_fig9_scene(np.random.default_rng(4)))
    sel = closest(metric, 3)
    pos = metric.room.cameras.position
    dist = np.linalg.norm(pos - metric.target.mean, axis=1)
    seeing = np.flatnonzero(metric.visibility_probability() > 0)
    assert sorted(sel.cameras) == sorted(seeing[np.argsort(dist[seeing])][:3].tolist())


def test_uniform_spreads_bearings():
    metric = _metric(paper_fig6_scene(np.random.default_rng(5)))
    sel = uniform(metric, 4)
    rel = metric.room.cameras.position[list(sel.cameras)] - metric.target.mean
    bearings = np.sort(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) % 360)
    gaps = np.diff(np.concatenate([bearings, bearings[:1] + 360]))
    assert gaps.min() > 45  # four views roughly 90 degrees apart


def test_greedy_beats_baselines_on_average():
    worse = 0
    for seed in range(6):
        metric = _metric(paper_fig9_scene(np.random.default_rng(seed)))
        g = greedy(metric, 3).mse
        worse += g > closest(metric, 3).mse + 1e-9
        worse += g > uniform(metric, 3).mse + 1e-9
    assert worse <= 2


def test_completion_bound_is_exact_for_the_unconstrained_design():
    """With SNR budget b spent along P's eigenvectors the bound is attained."""
    p = np.diag([9.0, 1.0])
    for budget in (0.5, 2.0, 10.0):
        best = min(9.0 / (1 + m1) + 1.0 / (1 + budget - m1) for m1 in np.linspace(0, budget, 20001))
        assert completion_bound(p, np.array(budget)) == pytest.approx(best, rel=1e-6)
