"""Choosing K cameras by the expected number of people found: who is clear of whom in each camera,
and the greedy against the exact optimum of that objective."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from clusterhead.core.crowd_coverage import (_lowest_of_its_run, expected_found, find_probabilities, greedy_found,
                                             optimal_found)


def test_the_nearest_of_a_run_is_clear_and_who_it_hides_is_not():
    # one camera, three people: 0 and 1 overlap (0 is nearer: lower feet), 2 stands alone
    seen = np.ones((1, 3), bool)
    left, right = np.array([[100.0, 140.0, 400.0]]), np.array([[160.0, 200.0, 450.0]])
    foot = np.array([[600.0, 500.0, 300.0]])
    q = find_probabilities(seen, left, right, foot, clear_weight=0.9, open_weight=0.5)
    assert q[0, 0] == 0.9 and q[0, 2] == 0.9  # their runs' bottom rows are theirs
    assert math.isclose(q[0, 1], 0.5 * 40.0 / 60.0)  # hidden behind 0 but for 40 of its 60 columns
    assert find_probabilities(np.zeros((1, 3), bool), left, right, foot).sum() == 0.0


def test_runs_merge_through_a_chain_of_people():
    lo, hi = np.array([0.0, 20.0, 5.0]), np.array([10.0, 30.0, 25.0])
    assert _lowest_of_its_run(lo, hi, np.array([300.0, 200.0, 50.0])).tolist() == [True, False, False]
    assert _lowest_of_its_run(lo, hi, np.array([30.0, 200.0, 50.0])).tolist() == [False, True, False]
    assert _lowest_of_its_run(np.array([0.0, 50.0]), np.array([10.0, 60.0]), np.array([1.0, 2.0])).all()


def test_a_side_camera_that_separates_a_queue_is_chosen_first():
    # camera 0 looks down a queue of 4 (only the first clear); camera 1 sees all four apart
    q = np.array([[0.9, 0.1, 0.1, 0.1], [0.9, 0.9, 0.9, 0.9], [0.9, 0.0, 0.0, 0.0]])
    assert greedy_found(q, 1) == (1,)
    assert expected_found(q, []) == 0.0 and math.isclose(expected_found(q, [1]), 3.6)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(1, 8), st.integers(0, 10_000))
def test_greedy_is_within_1_minus_1_over_e_of_the_optimum(n_cams, n_tracks, seed):
    """Law: the objective is a weighted coverage (monotone, submodular), so greedy's value is at
    least (1 − 1/e) of the best k-subset's, and adding a camera never lowers it."""
    q = np.random.default_rng(seed).uniform(0, 1, (n_cams, n_tracks))
    for k in range(1, n_cams + 1):
        best = expected_found(q, optimal_found(q, k))
        assert expected_found(q, greedy_found(q, k)) >= (1 - 1 / math.e) * best - 1e-12
        assert best == max(expected_found(q, s) for s in itertools.combinations(range(n_cams), k))
    for s in itertools.combinations(range(n_cams), n_cams - 1):
        rest = [c for c in range(n_cams) if c not in s][0]
        assert expected_found(q, list(s) + [rest]) >= expected_found(q, s) - 1e-12
