"""`Estimate.tracks` (camnet.wiretracks): optional within v1, validated, round-tripped."""

from __future__ import annotations

import json

import pytest

from camnet import protocol as P

ASKED = ("cam01", "cam02")


def estimate(**extra) -> P.Estimate:
    return P.Estimate("lab", 3, 10.0, (1.0, 2.0), ((4.0, 0.0), (0.0, 4.0)), ASKED, ("cam01",), "bayes", **extra)


def track(i: int, seen=("cam01",)) -> dict:
    return {"id": i, "mean": [1.0 + i, 2.0], "cov": [[2.0, 0.5], [0.5, 3.0]], "cameras_seen": list(seen)}


def test_an_estimate_without_tracks_is_the_v1_payload_as_before():
    d = json.loads(estimate().to_bytes())
    assert "tracks" not in d and P.Estimate.from_bytes(estimate().to_bytes()).tracks is None


def test_tracks_round_trip_and_an_older_receiver_reads_the_rest():
    est = estimate(tracks=[track(0), track(4, seen=())])
    back = P.Estimate.from_bytes(est.to_bytes())
    assert back == est
    assert [t.id for t in back.tracks] == [0, 4] and back.tracks[0].cov == ((2.0, 0.5), (0.5, 3.0))
    d = json.loads(est.to_bytes())
    d["tracks"][0]["colour"] = "green"  # a later sender's extra key: ignored, as the versioning rule says
    assert P.Estimate.from_dict(d).tracks[0] == back.tracks[0]


@pytest.mark.parametrize("tracks, reason", [
    ([track(1), track(1)], "distinct"),
    ([track(1, seen=("cam09",))], "subset of cameras_asked"),
    ([{**track(1), "cov": [[1.0, 2.0], [2.0, 1.0]]}], "positive semi-definite"),
    ([{**track(1), "cov": [[1.0, 0.2], [0.1, 1.0]]}], "symmetric"),
    ([{**track(1), "mean": [1.0]}], "mean"),
    ([{"id": -1, "mean": [0, 0], "cov": [[1, 0], [0, 1]]}], "track id"),
    ([{"id": 1, "cov": [[1, 0], [0, 1]]}], "lacks 'mean'"),
    ("not a list", "list"),
    ([[1, 2, 3]], "object"),
])
def test_a_malformed_track_is_refused_with_its_reason(tracks, reason):
    d = json.loads(estimate().to_bytes())
    d["tracks"] = tracks
    with pytest.raises(P.ProtocolError, match=reason):
        P.Estimate.from_dict(d)
