"""`clusterhead track` on three real WILDTRACK frames (tests/data/wildtrack, made a dataset by
`calibrate dataset wildtrack`): one JSON object, TRACKS.jsonl, a hand count, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.clusterhead.conftest import run_track as _track

HAND_COUNT = {0: 38, 1000: 32, 1990: 29}  # people in annotations_positions/000*.json, counted
KEYS = {"units", "frames", "cameras", "selector", "MODA", "MODP_cm", "precision", "recall", "IDF1", "MOTA",
        "ms_per_frame"}




def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_track_json_and_tracks_file_on_three_real_frames(dataset, tmp_path):
    out = tmp_path / "tracks.jsonl"
    r = _track(str(dataset), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)  # exactly one JSON document
    assert set(s) == KEYS
    assert s["units"] == "cm" and s["frames"] == 3 and s["cameras"] == "all" and s["selector"] == "greedy"
    assert s["MODA"] >= 0.75 and s["precision"] >= 0.95 and s["MODP_cm"] <= 15.0  # measured 0.87, 0.99, 7.3
    assert s["ms_per_frame"] > 0
    frames = _lines(out)
    assert [f["frame"] for f in frames] == sorted(HAND_COUNT)
    for f in frames:
        assert set(f) == {"frame", "tracks"}
        assert all(set(t) == {"id", "x", "y"} and isinstance(t["id"], int) for t in f["tracks"])
    assert frames[0]["tracks"] == []  # a track is born after two hits (the default birth_hits)


def test_with_births_at_once_the_first_frame_holds_about_the_hand_count(dataset, tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text((dataset / "scene.toml").read_text() + "\n[people]\nbirth_hits = 1\n")
    out = tmp_path / "tracks.jsonl"
    r = _track(str(dataset), "--scene", str(scene), "--runs", "boxes", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    counts = {f["frame"]: len(f["tracks"]) for f in _lines(out)}
    for frame, people in HAND_COUNT.items():  # recall ~0.85 at precision ~0.99: a few hidden people missed
        assert 0.75 * people <= counts[frame] <= people, (frame, counts[frame], people)


def test_k_cameras_chosen_per_frame(dataset, tmp_path):
    r = _track(str(dataset), "--cameras", "3", "--selector", "greedy", "--out", str(tmp_path / "t.jsonl"), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["cameras"] == 3 and s["selector"] == "greedy" and 0.0 < s["recall"] <= 1.0
    r = _track(str(dataset), "--cameras", "3", "--objective", "mse", "--out", str(tmp_path / "m.jsonl"), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["cameras"] == 3  # the summed occlusion-aware MSE still chooses when asked


def _empty_dataset(dataset: Path, tmp_path: Path) -> Path:
    empty = tmp_path / "empty"
    empty.mkdir()
    for name in ("dataset.toml", "scene.toml"):
        (empty / name).write_text((dataset / name).read_text())
    (empty / "people.csv").write_text("frame,person,x,y\n")
    (empty / "boxes.csv").write_text("frame,person,camera,xmin,ymin,xmax,ymax\n")
    return empty


@pytest.mark.parametrize("case,needle", [
    ("k0", "--cameras: must be 'all' or at least 1, got 0"),
    ("k9", "--cameras: must be 'all' or 1 to 7"),
    ("kx", "must be 'all' or a number of cameras, got 'x'"),
    ("empty", "no annotated person in any frame"),
    ("missing", "no such dataset folder"),
])
def test_bad_input_is_one_line_exit_2(dataset, tmp_path, case, needle):
    args = {"k0": [str(dataset), "--cameras", "0"], "k9": [str(dataset), "--cameras", "9"],
            "kx": [str(dataset), "--cameras", "x"], "empty": [str(_empty_dataset(dataset, tmp_path))],
            "missing": [str(tmp_path / "nowhere")]}[case]
    r = _track(*args, "--out", str(tmp_path / "t.jsonl"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "t.jsonl").exists()
