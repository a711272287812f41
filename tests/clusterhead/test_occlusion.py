"""Moving-occluder probabilities against Monte Carlo and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.occlusion import OccluderTables, lens_area, stadium_probability
from camnet.presets import rotated_cov


def _mc_stadium(start, end, mean, cov, r, n, rng):
    c = rng.multivariate_normal(mean, cov, n)
    d = end - start
    t = np.clip(((c - start) @ d) / (d @ d), 0, 1)
    return float((np.linalg.norm(c - (start + t[:, None] * d), axis=1) < r).mean())


@pytest.mark.parametrize("diameter,eigs", [(12.0, (100.0, 5.0)), (12.0, (100.0, 80.0)), (2.0, (100.0, 3.0))])
def test_exact_stadium_probability_matches_monte_carlo(diameter, eigs):
    rng = np.random.default_rng(7)
    for _ in range(6):
        mean = rng.uniform(-10, 10, 2)
        cov = rotated_cov(eigs, rng.uniform(0, math.pi))
        occ = OccluderTables(mean[None], cov[None], diameter)
        start = rng.uniform(-40, 40, 2)
        end = mean + rng.uniform(-8, 8, 2)
        q = stadium_probability(start, end, occ)[0]
        mc = _mc_stadium(start, end, mean, cov, diameter / 2, 200_000, rng)
        assert q == pytest.approx(mc, abs=4 * math.sqrt(mc * (1 - mc) / 200_000) + 1e-4)


def test_paper_model_is_eq_b_and_matches_for_small_discs():
    """Eq. (b): D x the Gaussian integrated along the segment; close to exact when D << sigma."""
    mean = np.array([3.0, 1.0])
    cov = rotated_cov((100.0, 40.0), 0.7)
    start, end = np.array([-60.0, -20.0]), np.array([30.0, 15.0])
    occ = OccluderTables(mean[None], cov[None], 0.5)
    paper = stadium_probability(start, end, occ, "paper")[0]
    # direct numeric version of eq. (b): D * integral of the pdf along the segment
    t = np.linspace(0, 1, 20001)
    pts = start + t[:, None] * (end - start)
    inv = np.linalg.inv(cov)
    rel = pts - mean
    pdf = np.exp(-0.5 * np.einsum("ia,ab,ib->i", rel, inv, rel)) / (2 * math.pi * math.sqrt(np.linalg.det(cov)))
    line = np.trapezoid(pdf, t) * np.linalg.norm(end - start)
    assert paper == pytest.approx(0.5 * line, rel=1e-6)
    exact = stadium_probability(start, end, occ, "exact")[0]
    assert exact == pytest.approx(paper, rel=0.02)


def test_far_occluders_contribute_nothing():
    occ = OccluderTables(np.array([[500.0, 500.0]]), np.eye(2)[None] * 100.0, 12.0)
    assert stadium_probability(np.zeros(2), np.array([10.0, 0.0]), occ)[0] == 0.0


@pytest.mark.parametrize("phi_deg,length", [(20.0, 50.0), (30.0, 40.0), (60.0, 50.0), (120.0, 50.0), (179.0, 40.0)])
@pytest.mark.slow  # numerical integration per case
def test_lens_area_closed_form(phi_deg, length):
    r = 6.0
    phi = math.radians(phi_deg)
    u1 = np.array([1.0, 0.0])
    u2 = np.array([math.cos(phi), math.sin(phi)])
    h = 0.05
    g = np.arange(-length - r, length + r, h)
    xx, yy = np.meshgrid(g, g)
    p = np.column_stack([xx.ravel(), yy.ravel()])

    def dist(u):
        t = np.clip(p @ u, 0, length)
        return np.linalg.norm(p - t[:, None] * u, axis=1)

    inside = (dist(u1) < r) & (dist(u2) < r) & (np.linalg.norm(p, axis=1) >= r)
    numeric = inside.sum() * h * h
    assert lens_area(np.cos(phi), np.array(length), r) == pytest.approx(numeric, rel=0.02, abs=0.5)


def test_camera_stadium_probability_is_the_segment_form_where_needed():
    from clusterhead.core.occlusion import camera_stadium_probability

    rng = np.random.default_rng(5)
    means = rng.uniform(-20, 20, (4, 2))
    covs = np.array([rotated_cov((rng.uniform(5, 100), rng.uniform(1, 50)), rng.uniform(0, math.pi)) for _ in range(4)])
    occ = OccluderTables(means, covs, 6.0)
    cams = rng.uniform(-60, 60, (3, 2))
    pts = rng.uniform(-15, 15, (25, 2))
    needed = rng.uniform(size=(3, 25)) < 0.6
    full = stadium_probability(cams[:, None, :], pts[None, :, :], occ)
    grid = camera_stadium_probability(cams, pts, occ, needed=needed)
    np.testing.assert_array_equal(grid[needed], full[needed])
    assert not grid[~needed].any() and full.any()


@settings(max_examples=400, deadline=None)
@given(st.floats(1e-6, 1e3), st.floats(0.0, 60.0))
def test_lens_gate_decides_as_the_exp_would(peak, h):
    """The pair factor's lens gate skips the exp where a Taylor bound decides; its decision is
    always the one peak * exp(-h) > LENS_RESOLUTION makes, also right at the threshold."""
    from clusterhead.core.occlusion import LENS_RESOLUTION, _lens_matters

    assert _lens_matters(peak, h) == (peak * math.exp(-h) > LENS_RESOLUTION)
    edge = LENS_RESOLUTION * math.exp(h)  # at the threshold, and one ulp either side
    for p in (edge, math.nextafter(edge, 0.0), math.nextafter(edge, math.inf)):
        assert _lens_matters(p, h) == (p * math.exp(-h) > LENS_RESOLUTION)


@st.composite
def _rooms(draw):
    """Occluders near and far from a few cameras and a cluster of lattice points, any shape of covariance."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    m = draw(st.integers(1, 8))
    spread = draw(st.sampled_from([0.05, 1.0, 10.0, 40.0]))
    stds = rng.uniform(0.3, 15.0, (m, 2)) * np.array([1.0, draw(st.sampled_from([1.0, 0.2, 1e-3]))])
    covs = np.array([rotated_cov(tuple(s**2), rng.uniform(0, math.pi)) for s in stds])
    occ = OccluderTables(rng.uniform(-120, 120, (m, 2)), covs, draw(st.sampled_from([0.0, 0.5, 2.0, 12.0])))
    cams = rng.uniform(-100, 100, (draw(st.integers(1, 5)), 2))
    pts = rng.uniform(-30, 30, 2) + rng.normal(0.0, spread, (draw(st.integers(1, 40)), 2))
    return occ, cams, pts, draw(st.sampled_from(["exact", "paper"]))


@settings(max_examples=150, deadline=None)
@given(_rooms())
def test_the_fan_bound_leaves_every_stadium_table_bit_for_bit(room):
    """camera_stadium_probability refuses (camera, occluder) pairs by the fan bound (docs/math.md
    section 8) before evaluating them; the tables stay those of the per-segment kernel, which
    screens each entry alone: bit for bit, the sign of a zero included."""
    from clusterhead.core.occlusion import camera_stadium_probability

    occ, cams, pts, model = room
    grid = camera_stadium_probability(cams, pts, occ, model)
    full = stadium_probability(cams[:, None, :], pts[None, :, :], occ, model)
    assert np.array_equal(grid.view(np.int64), full.view(np.int64))
