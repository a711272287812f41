"""The prior quadrature matches the prior's moments exactly."""

from __future__ import annotations

import numpy as np
import pytest

from clusterhead.core.quadrature import place_rule, unit_rule


@pytest.mark.parametrize("n", [64, 256, 512, 2048])
def test_moments_match_prior(n):
    rule = unit_rule(n)
    assert rule.size == pytest.approx(n, rel=0.15)
    mean = np.array([163.8, 111.4])
    cov = np.array([[35.5, -43.5], [-43.5, 126.5]])
    pts, offsets, _ = place_rule(rule, mean, cov)
    w = rule.weights
    assert w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w @ pts, mean, atol=1e-9)
    np.testing.assert_allclose(np.einsum("l,la,lb->ab", w, offsets, offsets), cov, rtol=1e-10, atol=1e-9)


def test_interpolation_reproduces_linear_functions():
    rule = unit_rule(512)
    f = 2.0 + rule.coarse_points @ np.array([0.3, -1.2])
    np.testing.assert_allclose(rule.interpolation @ f, 2.0 + rule.points @ np.array([0.3, -1.2]), atol=1e-9)


def test_pair_lattice_maps_are_consistent():
    rule = unit_rule(512)
    f = lambda p: 2.0 + p @ np.array([0.3, -1.2])  # noqa: E731
    np.testing.assert_allclose(rule.pair_interpolation @ f(rule.pair_points), f(rule.points), atol=1e-9)
    np.testing.assert_allclose(rule.pair_from_coarse @ f(rule.coarse_points), f(rule.pair_points), atol=1e-6)
    assert len(rule.pair_points) < len(rule.coarse_points) < rule.size
