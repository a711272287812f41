"""The multi-person tracker on scripted detections: ids survive crossings and misses; births and deaths."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.scene_people import default_people
from clusterhead.core.tracks import Detection, MultiTracker

MODEL = default_people(0.01)  # cm: radius 18, gate 150, birth after 2 hits, death after 3 misses
COV = np.eye(2) * 25.0


def det(x: float, y: float) -> Detection:
    return Detection(np.array([x, y], float), COV)


def test_crossing_paths_keep_their_ids():
    """Two walkers cross at 1.2 m/s, 60 cm apart at closest, detected every 0.5 s with 5 cm noise."""
    rng = np.random.default_rng(1)
    tracker = MultiTracker(MODEL)
    ids = []
    for k in range(20):
        t = 0.5 * k
        a = (100 + 120 * t, 500 + 30)
        b = (1300 - 120 * t, 500 - 30)
        dets = [det(*(np.array(p) + rng.normal(0, 5, 2))) for p in (a, b)]
        out = tracker.step(t, dets[::-1] if k % 2 else dets)  # their order in the list means nothing
        ids.append({tr.id: tuple(tr.position) for tr in out})
    first = ids[2]
    assert len(first) == 2
    left_id = min(first, key=lambda i: first[i][0])  # the walker going right starts on the left
    for k, frame in enumerate(ids[2:], start=2):
        assert set(frame) == set(first), k
        assert abs(frame[left_id][0] - (100 + 60 * k)) < 30, (k, frame)


def test_a_miss_does_not_kill_a_track_and_n_misses_do():
    tracker = MultiTracker(MODEL)
    for k in range(3):
        out = tracker.step(float(k), [det(100 + 50 * k, 200)])
    assert [t.id for t in out] == [1]
    assert tracker.step(3.0, []) == []  # missed: not reported, still held
    assert [t.id for t in tracker.step(4.0, [det(300, 200)])] == [1]  # the same id where it walked to
    for k in range(5, 5 + MODEL.death_misses):
        tracker.step(float(k), [])
    assert tracker.tracks == []  # three misses in a row: gone
    assert [t.id for t in tracker.step(20.0, [det(300, 200)])] == []  # a newcomer is tentative first


def test_birth_after_m_hits_and_a_one_frame_ghost_never_shows():
    tracker = MultiTracker(MODEL)
    assert tracker.step(0.0, [det(100, 100), det(800, 800)]) == []  # tentative
    out = tracker.step(1.0, [det(105, 100)])  # the ghost at (800, 800) is not seen again
    assert [t.id for t in out] == [1]
    assert [t.id for t in tracker.tracks] == [1]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 2000), st.floats(0, 2000)), min_size=0, max_size=12, unique=True))
def test_every_detection_is_either_claimed_or_starts_a_track(points):
    """Law: after one step there are exactly as many tracks as detections, and ids are unique."""
    tracker = MultiTracker(MODEL)
    tracker.step(0.0, [det(x, y) for x, y in points])
    assert len(tracker.tracks) == len(points)
    assert len({t.id for t in tracker.tracks}) == len(points)


def test_predicted_is_the_next_step_s_prediction_and_does_not_advance():
    tracker = MultiTracker(MODEL)
    for k in range(3):
        tracker.step(float(k), [det(100 + 80 * k, 200), det(900, 900 - 50 * k)])
    before = [(t.mean.copy(), t.cov.copy()) for t in tracker.tracks]
    (a_mean, a_cov), (b_mean, b_cov) = tracker.predicted(3.0)
    assert all(np.array_equal(m, t.mean) and np.array_equal(c, t.cov) for (m, c), t in zip(before, tracker.tracks))
    assert np.hypot(*(a_mean - [340, 200])) < 20 and np.hypot(*(b_mean - [900, 750])) < 20  # walking on
    assert np.all(np.linalg.eigvalsh(a_cov) > 0) and a_cov.shape == (2, 2)
    expected = []
    for t in tracker.tracks:
        f, q = tracker._motion(1.0)
        expected.append((f @ t.mean)[:2])
    assert np.allclose([a_mean, b_mean], expected)
    tracker.step(3.0, [det(1500, 100)])  # a newcomer: tentative, so not a prior
    assert len(tracker.predicted(4.0)) == 2


def test_the_assignment_cost_is_the_innovation_s_length_or_its_mahalanobis_distance():
    """A confident track (long history) and a newcomer (wide velocity spread) both near two
    detections: by length each takes its nearest; both options keep the gate."""
    for association in ("distance", "mahalanobis"):
        tracker = MultiTracker(MODEL, association=association)
        for k in range(4):
            tracker.step(float(k), [det(100.0, 100.0)])
        tracker.step(4.0, [det(100.0, 100.0), det(400.0, 100.0)])  # a newcomer at 400
        out = tracker.step(5.0, [det(130.0, 100.0), det(400.0, 110.0), det(5000.0, 5000.0)])
        first = [t for t in out if t.id == 1][0]
        assert abs(first.position[0] - 130.0) < 15.0, association  # its nearest detection
        assert len(tracker.tracks) == 3  # the far one is nobody's: a new tentative track
