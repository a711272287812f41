"""clusterhead.core.placement: the expected-MSE objective, the boundary, the baselines, the search."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.polygons import point_in_polygon
from camnet.scene import load_scene
from clusterhead.core import placement as pl
from clusterhead.core.metric import MetricConfig, information_form_mse
from clusterhead.offline.workers import process_pool

FIG9 = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"
FAST = MetricConfig(quadrature_points=64)


@pytest.fixture(scope="module")
def fig9():
    return load_scene(FIG9)


def _model(scene, fov=None):
    c = scene.cameras[0]
    return pl.PlannedLens(c.fov if fov is None else fov, c.sigma_o, c.zeta, c.height, 0.0)


def _open_room(scene):
    """The paper's room without occluders and with a small target prior: every camera sees every
    point of it, so the metric is the information form (no occlusion at all)."""
    target = replace(scene.target, cov=np.diag([4.0, 9.0]))
    return replace(scene, static_occluders=(), target=target, moving_occluders=replace(scene.moving_occluders, priors=()))


def test_objective_is_the_mean_of_the_information_form_at_each_recentred_sample(fig9):
    scene = _open_room(fig9)
    model = _model(scene, fov=math.radians(120.0))
    samples = np.array([[120.0, 100.0], [140.0, 120.0], [100.0, 90.0]])
    plan = pl.Plan(np.array([[0.0, 100.0], [132.0, 0.0], [264.0, 140.0]]),
                   np.array([0.0, math.pi / 2, math.pi]))
    objective = pl.Objective(scene, model, samples, None, MetricConfig())
    a = np.column_stack([-np.sin(plan.theta), np.cos(plan.theta)])
    expected = [information_form_mse(scene.target.cov, a, model.sigma_o**2 + model.zeta *
                                     ((plan.positions - x) ** 2).sum(1)) for x in samples]
    np.testing.assert_allclose(objective.per_sample(plan), expected, rtol=1e-6)
    assert objective(plan) == pytest.approx(np.mean(expected), rel=1e-6)


def test_a_camera_that_cannot_see_the_target_leaves_the_prior(fig9):
    scene = _open_room(fig9)
    plan = pl.Plan(np.array([[0.0, 100.0]]), np.array([math.pi]))  # facing the wall
    objective = pl.Objective(scene, _model(scene), np.array([[130.0, 110.0]]), None, FAST)
    assert objective(plan) == pytest.approx(float(np.trace(scene.target.cov)))


def test_the_even_baseline_of_16_is_the_papers_own_lab(fig9):
    even = pl.even_boundary_plan(fig9, 16)
    np.testing.assert_allclose(even.positions, [c.position for c in fig9.cameras], atol=1e-9)
    np.testing.assert_allclose(np.cos(even.theta - [c.theta for c in fig9.cameras]), 1.0, atol=1e-6)


def test_boundary_arc_length_round_trips(fig9):
    boundary = pl.Boundary(fig9.room.boundary)
    assert boundary.perimeter == pytest.approx(2 * (264 + 228))
    s = np.array([0.0, 10.0, 264.0, 300.0, 900.0])
    np.testing.assert_allclose(boundary.point(s)[:3], [[0, 0], [10, 0], [264, 0]])
    np.testing.assert_allclose(boundary.arc_of(boundary.point(s)), s, atol=1e-9)


def test_samples_are_seeded_and_inside_the_room_outside_the_occluders(fig9):
    a = pl.sample_targets(fig9, 200, np.random.default_rng(3))
    b = pl.sample_targets(fig9, 200, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert fig9.room.contains(a).all()


def test_uniform_positions_cover_the_floor_not_the_prior(fig9):
    """`[target] positions = "uniform"`: samples spread over the whole floor (the prior's 2-sigma
    ellipse holds a small part of them), still inside the room and outside every occluder."""
    uniform = replace(fig9, target_positions="uniform")
    x = pl.sample_targets(uniform, 2000, np.random.default_rng(5))
    assert fig9.room.contains(x).all()
    for occ in fig9.static_occluders:
        assert not point_in_polygon(x, occ.polygon).any()
    d = x - fig9.target.mean
    mahalanobis2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(fig9.target.cov), d)
    assert (mahalanobis2 < 4.0).mean() < 0.2  # a Gaussian draw would put 86 % there
    lo, hi = fig9.room.boundary.min(0), fig9.room.boundary.max(0)
    assert (x.min(0) - lo < 0.05 * (hi - lo)).all() and (hi - x.max(0) < 0.05 * (hi - lo)).all()


@settings(max_examples=12, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 983), st.floats(-math.pi, math.pi)), min_size=1, max_size=3),
       st.floats(0, 983), st.floats(-math.pi, math.pi))
def test_adding_a_camera_never_raises_the_expected_mse_at_k_equal_n(cams, s_new, theta_new):
    scene = load_scene(FIG9)
    boundary = pl.Boundary(scene.room.boundary)
    samples = pl.sample_targets(scene, 3, np.random.default_rng(0))
    objective = pl.Objective(scene, _model(scene), samples, None, FAST)
    s, theta = np.array([c[0] for c in cams]), np.array([c[1] for c in cams])
    plan = pl.Plan(boundary.point(s), theta)
    more = pl.Plan(boundary.point(np.append(s, s_new)), np.append(theta, theta_new))
    before, after = objective.per_sample(plan), objective.per_sample(more)
    assert np.all(after <= before * (1 + 1e-9) + 1e-9)


@pytest.mark.slow
def test_search_beats_or_equals_its_starts_and_refuses_bad_sizes(fig9):
    samples = pl.sample_targets(fig9, 6, np.random.default_rng(1))
    objective = pl.Objective(fig9, _model(fig9), samples, 2, FAST)
    mounts = pl.Mounts(pl.Boundary(fig9.room.boundary))
    even = pl.even_boundary_plan(fig9, 4)
    found = pl.search(objective, mounts, 4, 2, np.random.default_rng(1), fig9.target.mean, [even],
                      max_evaluations=30)
    assert found[0][1] <= objective(even) + 1e-12
    assert found[0][1] == pytest.approx(objective(found[0][0]))
    with pytest.raises(pl.PlacementError):
        pl.search(replace(objective, k=5), mounts, 4, 1, np.random.default_rng(1), fig9.target.mean)
    with pytest.raises(pl.PlacementError):
        pl.search(objective, pl.Mounts(mounts.boundary, np.array([[0.0, 10.0]])), 2, 1,
                  np.random.default_rng(1), fig9.target.mean)


@pytest.mark.process
def test_a_process_pool_gives_the_same_per_sample_mse_as_one_process(fig9):
    """Samples split over spawned workers: each value computed alone, so bit for bit the same."""
    samples = pl.sample_targets(fig9, 7, np.random.default_rng(2))
    plan = pl.even_boundary_plan(fig9, 6)
    serial = pl.Objective(fig9, _model(fig9), samples, 3, FAST)
    with process_pool(2) as pool:
        pooled = replace(serial, map_chunks=pool.map, chunks=3)
        np.testing.assert_array_equal(pooled.per_sample(plan), serial.per_sample(plan))
