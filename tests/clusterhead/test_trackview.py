"""`clusterhead track --rerun SINK`: every track in its own colour, with its trail and its error
against the ground truth, in a real .rrd read back (clusterhead.views.trackview)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.clusterhead.conftest import run_track as _track
from camnet.presets import paper_fig9_scene
from clusterhead.offline.track import TrackedFrame
from clusterhead.views.palette import track_colour
from clusterhead.views.trackview import TrackView, match_errors
from clusterhead.views.viz import verify_rrd
from tests.support.rrd import at, read_rows, rgba, static


pytestmark = pytest.mark.process  # rerun rrd verify, clusterhead track


def test_match_errors_is_one_to_one_within_the_gate():
    means = np.array([[0.0, 0.0], [10.0, 0.0], [100.0, 100.0]])
    truth = np.array([[1.0, 0.0], [10.0, 3.0]])
    assert match_errors(means, truth, gate=5.0) == {0: 1.0, 1: 3.0}
    assert match_errors(means[:1], np.array([[0.0, 9.0]]), gate=5.0) == {}  # beyond the gate: no error
    assert match_errors(means, np.zeros((0, 2)), gate=5.0) == {}


def _frame(index, ids, means, truth, cameras=None):
    means = np.asarray(means, float).reshape(-1, 2)
    return TrackedFrame(100 + 10 * index, index, tuple(ids), means, np.tile(np.eye(2) * 4.0, (len(ids), 1, 1)),
                        np.asarray(truth, float).reshape(-1, 2), cameras)


def test_tracks_trails_truth_errors_and_reporting_cameras_read_back(tmp_path):
    scene = paper_fig9_scene()
    path = tmp_path / "tracks.rrd"
    view = TrackView(scene, f"save:{path}", gate=20.0, trail=3)
    frames = [_frame(0, [1, 2], [[10, 10], [50, 50]], [[12, 10], [50, 53]]),
              _frame(1, [1, 2], [[12, 10], [52, 50]], [[12, 10], [52, 54]], cameras=("cam01", "cam05")),
              _frame(2, [1], [[14, 10]], [[14, 12], [80, 80]]),
              _frame(3, [1, 3], [[16, 10], [70, 20]], [[16, 10]])]
    for f in frames:
        view.log_frame(f)
    view.close()
    ok, msg = verify_rrd(path)
    assert ok, msg
    rows = read_rows(path)

    (tracks,) = at(rows, "/map/room/tracks", "frame", 130)
    assert tracks.components["Points2D:labels"] == ["#1", "#3"]
    assert [rgba(c)[:3] for c in tracks.components["Points2D:colors"]] == [track_colour(1), track_colour(3)]
    assert np.allclose(tracks.components["Points2D:positions"], [[16, 10], [70, 20]])
    (truth,) = at(rows, "/map/room/truth", "frame", 120)
    assert np.allclose(truth.components["Points2D:positions"], [[14, 12], [80, 80]])

    def trails(frame):
        (row,) = at(rows, "/map/room/tracks/trails", "frame", frame)
        return row.components.get("LineStrips2D:strips", [])

    assert trails(100) == []  # one position is no trail yet
    assert [len(s) for s in trails(110)] == [2, 2]
    assert np.allclose(trails(130)[0], [[12, 10], [14, 10], [16, 10]])  # the last `trail` positions only
    assert [len(s) for s in trails(130)] == [3, 2]  # #2 missed a frame: its trail stays a while; #3 has none yet
    (trail_row,) = at(rows, "/map/room/tracks/trails", "frame", 130)
    assert [rgba(c)[:3] for c in trail_row.components["LineStrips2D:colors"]] == [track_colour(1), track_colour(2)]

    def error(track, frame):
        found = at(rows, f"/error/track/{track}", "frame", frame)
        return found[0].components["Scalars:scalars"][0] if found else None

    assert error(1, 100) == pytest.approx(2.0) and error(2, 100) == pytest.approx(3.0)
    assert error(1, 110) == pytest.approx(0.0) and error(2, 110) == pytest.approx(4.0)
    assert error(3, 130) is None  # nobody annotated within the gate
    styles = {t: static(rows, f"/error/track/{t}") for t in (1, 2)}
    assert styles[1]["SeriesLines:names"] == ["track 1"] and styles[2]["SeriesLines:names"] == ["track 2"]
    assert rgba(styles[1]["SeriesLines:colors"][0])[:3] == track_colour(1) != track_colour(2)

    assert at(rows, "/map/room/selected", "frame", 100) == []  # every camera reported: no cone drawn
    (fov,) = at(rows, "/map/room/selected", "frame", 110)
    position = {c.id: tuple(map(float, c.position)) for c in scene.cameras}
    assert [tuple(s[0]) for s in fov.components["LineStrips2D:strips"]] == [position["cam01"], position["cam05"]]
    texts = [t for r in rows if r.entity == "/log" for t in r.components["TextLog:text"]]
    assert "new track #1, #2" in texts and "new track #3" in texts
    assert "not reported this frame: #2" in texts




def test_track_rerun_on_three_real_frames_holds_the_tracks_file(dataset, tmp_path):
    out, rrd = tmp_path / "tracks.jsonl", tmp_path / "tracks.rrd"
    r = _track(str(dataset), "--out", str(out), "--json", "--rerun", f"save:{rrd}")
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout)  # still exactly one JSON document
    ok, msg = verify_rrd(rrd)
    assert ok, msg
    rows = read_rows(rrd)
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    ids_seen = set()
    for line in lines[1:]:  # frame 0 has no track yet (born after two hits)
        (row,) = at(rows, "/map/room/tracks", "frame", line["frame"])
        ids = [t["id"] for t in line["tracks"]]
        ids_seen.update(ids)
        assert row.components["Points2D:labels"] == [f"#{i}" for i in ids]
        assert np.allclose(row.components["Points2D:positions"], [[t["x"], t["y"]] for t in line["tracks"]])
        assert [rgba(c)[:3] for c in row.components["Points2D:colors"]] == [track_colour(i) for i in ids]
        (truth,) = at(rows, "/map/room/truth", "frame", line["frame"])
        assert len(truth.components["Points2D:positions"]) > 20  # ~30 annotated people per frame
    errors = {r.entity for r in rows if r.entity.startswith("/error/track/") and not r.static}
    assert len(errors) >= 0.8 * len(ids_seen)  # precision ~0.99: nearly every track has a person
    worst = max(r.components["Scalars:scalars"][0] for r in rows if r.entity in errors and not r.static)
    assert worst <= 50.0  # cm: the scoring's matching distance


def test_a_bad_sink_is_one_line_and_no_file(dataset, tmp_path):
    r = _track(str(dataset), "--out", str(tmp_path / "t.jsonl"), "--rerun", "save:")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--rerun" in r.stderr and "save needs a file" in r.stderr
    assert list(tmp_path.iterdir()) == []
