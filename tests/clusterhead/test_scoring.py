"""clusterhead.core.scoring: the scoring protocol on small cases whose answers are known by hand.

Two level cameras 10 m from the person, at right angles: A at the origin looking along +x, B at
(1000, -1000) looking along +y; the person stands at (1000, 0), on both optical axes, so both
report the image's centre column. With ζ = 0 each camera's noise is σ_o in length units, and the
Kalman update of the prior N(μ, s²I) with the two orthogonal bearings moves each coordinate of μ
toward the truth by s² / (s² + σ_o²): the error is |μ − x| σ_o² / (s² + σ_o²), μ − x = e the
target's own seeded offset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.scene import Camera, GaussianPrior, Intrinsics, MovingOccluders, Room, Scene
from clusterhead.core.geometry import RoomModel
from clusterhead.core.scoring import (
    ALL,
    Outcome,
    AnnotatedPerson,
    Protocol,
    Tally,
    box_centre,
    occluder_priors,
    reporting,
    score_frame,
    summarize,
    target_prior,
    target_rng,
)

S, SIGMA = 50.0, 10.0  # cm: the prior's sd, the cameras' sigma_o
INTR = Intrinsics(1920, 1080, 1000.0, 1000.0, 959.5, 539.5)
CENTRE_BOX = (INTR.cx - 20, INTR.cy - 80, INTR.cx + 20, INTR.cy + 80)  # centred on the image's centre
TRUTH = np.array([1000.0, 0.0])


def two_camera_scene() -> Scene:
    fov = 2 * math.atan(INTR.width / 2 / INTR.fx)
    cams = (Camera("A", np.array([0.0, 0.0]), 0.0, fov, SIGMA, 0.0, 100.0, 0.0, INTR),
            Camera("B", np.array([1000.0, -1000.0]), math.pi / 2, fov, SIGMA, 0.0, 100.0, 0.0, INTR))
    square = np.array([[-500.0, -1500.0], [2000.0, -1500.0], [2000.0, 1500.0], [-500.0, 1500.0]])
    return Scene("cm", Room(square), cams, (), GaussianPrior(TRUTH, np.eye(2) * S * S), MovingOccluders(50.0),
                 source="two-camera")


def offset(frame: int, person: int, seed: int = 0) -> np.ndarray:
    """e of the protocol, drawn independently of the module: N(0, s²I) from the target's stream."""
    return np.random.default_rng([seed, frame, person]).normal(0.0, S, 2)


def rows_by_key(rows):
    return {(r["selector"], r["k"], r["localizer"]): r for r in rows}


def test_prior_and_occluders_follow_the_protocol():
    rng = target_rng(0, 10, 3)
    prior = target_prior(TRUTH, S, rng)
    np.testing.assert_allclose(prior.mean, TRUTH + offset(10, 3))
    np.testing.assert_allclose(prior.cov, np.eye(2) * S * S)
    occ = occluder_priors(np.array([[1.0, 2.0], [3.0, 4.0]]), 30.0)
    assert [tuple(o.mean) for o in occ] == [(1.0, 2.0), (3.0, 4.0)]
    assert all(np.allclose(o.cov, np.eye(2) * 900.0) for o in occ)
    assert box_centre((10.0, 20.0, 30.0, 60.0)) == (20.0, 40.0)


def test_two_orthogonal_cameras_shrink_the_prior_error_by_the_hand_computed_factor():
    room = RoomModel(two_camera_scene())
    protocol = Protocol(S, 30.0, 50.0, selectors=("greedy", ALL), ks=(2,), localizers=("linear", "visibility"))
    person = AnnotatedPerson(7, TRUTH, {0: CENTRE_BOX, 1: CENTRE_BOX})
    tally = Tally()
    tally.add(score_frame(room, [person], 5, protocol), 1)
    rows = rows_by_key(summarize(tally, protocol, 1.0))
    expected = float(np.linalg.norm(offset(5, 7))) * SIGMA**2 / (S**2 + SIGMA**2)
    for key in (("greedy", 2, "linear"), ("greedy", 2, "visibility"), (ALL, 2, "linear"), (ALL, 2, "visibility")):
        r = rows[key]
        assert r["rms"] == pytest.approx(expected, rel=1e-6), key
        assert r["median"] == pytest.approx(expected, rel=1e-6)
        assert (r["n"], r["fallbacks"], r["seen_fraction"], r["seen"]) == (1, 0, 1.0, "boxes")
    assert rows[(ALL, 2, "linear")]["select_ms"] == 0.0


def test_a_person_between_camera_and_target_blocks_it_only_when_geometric():
    """A second person at (500, 0), on A's sight line to the first, with no box in any view: in
    `boxes` mode both cameras report the first person; in `geometric` A does not, and B alone
    fixes x only: the error is (e_x σ²/(s²+σ²), e_y). The second person, never seen, keeps the
    prior mean: error |e|. Two targets, so the RMS is over both."""
    room = RoomModel(two_camera_scene())
    first = AnnotatedPerson(1, TRUTH, {0: CENTRE_BOX, 1: CENTRE_BOX})
    second = AnnotatedPerson(2, np.array([500.0, 0.0]), {})
    shrink = SIGMA**2 / (S**2 + SIGMA**2)
    e1, e2 = offset(0, 1), offset(0, 2)
    for seen, err1 in (("boxes", np.linalg.norm(e1) * shrink), ("geometric", math.hypot(e1[0] * shrink, e1[1]))):
        protocol = Protocol(S, 30.0, 50.0, selectors=(ALL,), ks=(2,), localizers=("visibility",), seen=seen)
        assert sorted(reporting(first, second.position[None], room, seen, 50.0)) == ([0, 1] if seen == "boxes" else [1])
        tally = Tally()
        tally.add(score_frame(room, [first, second], 0, protocol), 2)
        (row,) = summarize(tally, protocol, 1.0)
        assert row["rms"] == pytest.approx(math.sqrt((err1**2 + float(e2 @ e2)) / 2), rel=1e-6)
        assert row["fallbacks"] == (1 if seen == "boxes" else 2)
        assert row["seen_fraction"] == pytest.approx((2 if seen == "boxes" else 1) / 4)
        assert tally.targets == 2


def test_tallies_merge_to_the_same_rows_as_one():
    room = RoomModel(two_camera_scene())
    protocol = Protocol(S, 30.0, 50.0, ks=(1, 2))
    people = [AnnotatedPerson(1, TRUTH, {0: CENTRE_BOX, 1: CENTRE_BOX}), AnnotatedPerson(2, np.array([500.0, 0.0]), {0: CENTRE_BOX})]
    one, a, b = Tally(), Tally(), Tally()
    for f in (0, 1):
        out = score_frame(room, people, f, protocol)
        one.add(out, 2)
        (a if f == 0 else b).add(out, 2)
    a.merge(b)
    strip = [{k: v for k, v in r.items() if k != "select_ms"} for r in summarize(one, protocol, 1.0)]
    assert strip == [{k: v for k, v in r.items() if k != "select_ms"} for r in summarize(a, protocol, 1.0)]
    # every selector at every k, `all` once, each with the three localizers
    assert len(strip) == (4 * 2 + 1) * 3


def test_a_bad_protocol_is_refused():
    with pytest.raises(ValueError, match="selector"):
        Protocol(S, 30.0, 50.0, selectors=("best",))
    with pytest.raises(ValueError, match="seen"):
        Protocol(S, 30.0, 50.0, seen="maybe")

_outcomes = st.lists(st.builds(Outcome, st.sampled_from(["greedy", "closest"]), st.sampled_from([2, 3]),
                               st.sampled_from(["linear", "bayes"]),
                               st.floats(0, 500, allow_nan=False), st.integers(0, 3), st.just(3),
                               st.floats(0, 0.01, allow_nan=False)), max_size=30)


@settings(max_examples=60, deadline=None)
@given(st.lists(_outcomes, min_size=1, max_size=6), st.data())
def test_tallies_merged_in_any_grouping_give_one_tally_s_rows(batches, data):
    """However the frames are split over workers, the rows are those of one tally (up to the
    order the errors are summed in); each row keeps its laws."""
    protocol = Protocol(S, 30.0, 50.0, selectors=("greedy", "closest"), ks=(2, 3), localizers=("linear", "bayes"))
    whole = Tally()
    for b in batches:
        whole.add(b, 1)
    cut = data.draw(st.integers(0, len(batches)))
    left, right = Tally(), Tally()
    for i, b in enumerate(batches):
        (left if i < cut else right).add(b, 1)
    right.merge(left)
    rows, merged = summarize(whole, protocol, 2.54), summarize(right, protocol, 2.54)
    assert [(r["selector"], r["k"], r["localizer"], r["n"], r["fallbacks"]) for r in rows] == \
        [(r["selector"], r["k"], r["localizer"], r["n"], r["fallbacks"]) for r in merged]
    for r, m in zip(rows, merged):
        for key in ("rms", "median", "p90", "seen_fraction", "select_ms"):
            assert m[key] == pytest.approx(r[key], rel=1e-9, abs=1e-12)
        assert 0 <= r["fallbacks"] <= r["n"] and 0.0 <= r["seen_fraction"] <= 1.0
        assert r["median"] <= r["p90"] + 1e-9 and r["p90"] <= 500 * 2.54 + 1e-9
    assert whole.targets == right.targets == len(batches)
