"""`clusterhead replay` takes measurement logs as well as sessions: the kind is read from the path
(a folder with session.toml, or `<camera>.jsonl` logs), and a path that is neither is one line.
Over logs it runs a real `labnode replay-measurements` process and a live head until the logs have
played: the head publishes estimates that follow the logged walk."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from benchmarks.scale import make_lab
from camnet import protocol as P
from camnet.network import zenoh_config
from camnet.scene import load_scene
from tests.support.net import endpoint

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "recordings" / "demo"


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> tuple[Path, Path]:
    """A 10-camera room and 4 s of its cameras' logs at 15 fps: the target walks an ellipse."""
    return make_lab(tmp_path_factory.mktemp("log-lab"), 10, 15.0, 4.0)


def replay(*args, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "clusterhead.cli", "replay", *map(str, args)], capture_output=True,
                          text=True, timeout=180, cwd=cwd)


class Estimates:
    """A peer connected to the head: every estimate it publishes."""

    def __init__(self, head: str, room: str):
        self.got: list[P.Estimate] = []
        self._lock = threading.Lock()
        self.session = zenoh.open(zenoh_config(connect=[head]))
        self._sub = self.session.declare_subscriber(P.estimate_key(room), self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self.got.append(P.Estimate.from_bytes(sample.payload.to_bytes()))

    def close(self) -> list[P.Estimate]:
        self._sub.undeclare()
        self.session.close()
        with self._lock:
            return list(self.got)


def test_a_replay_of_measurement_logs_runs_a_live_head_over_them(lab, tmp_path):
    scene_path, logs = lab
    scene = load_scene(scene_path)
    head = endpoint()
    watch = Estimates(head, scene.room.name)
    try:
        run = replay(logs, "--scene", scene_path, "--k", "3", "--listen", head, "--json", tmp_path / "r.json")
    finally:
        estimates = watch.close()
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == 1 and "ticks over the measurement logs of 10 cameras" in lines[0] and "0 failed ticks" in lines[0]
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["kind"] == "measurements" and report["cameras"] == [f"cam{i:02d}" for i in range(10)]
    summary = report["summary"]
    assert summary["ticks"] >= 20 and summary["failed_ticks"] == 0
    appeared = {e["camera"] for e in summary["node_events"] if e["event"] == "appeared"}
    assert appeared == set(report["cameras"])
    # The estimates follow the walk: an ellipse of radii 18 and 24 about the prior's mean.
    fixes = [e for e in estimates if e.method != "prior" and len(e.cameras_asked) == 3]
    assert len(fixes) >= 20, (len(estimates), run.stderr)
    c = np.asarray(scene.target.mean, float)
    radius = np.array([np.hypot((e.mean[0] - c[0]) / 18, (e.mean[1] - c[1]) / 24) for e in fixes])
    assert np.mean((radius > 0.7) & (radius < 1.3)) >= 0.8, radius


def test_one_log_file_is_a_measurement_log_too(lab, tmp_path):
    scene_path, logs = lab
    run = replay(logs / "cam03.jsonl", "--scene", scene_path, "--k", "1", "--json", tmp_path / "one.json")
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "one.json").read_text())
    assert report["cameras"] == ["cam03"] and report["summary"]["ticks"] > 0


def test_a_path_that_is_neither_and_misused_flags_are_one_line(lab, tmp_path):
    scene_path, logs = lab
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("hello\n")
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "cam77.jsonl").write_text((logs / "cam01.jsonl").read_text())
    cases = [
        ([tmp_path / "empty"], f"{tmp_path / 'empty'}: is neither a session (a folder holding session.toml) nor a "
                               "measurement log"),
        ([tmp_path / "notes.txt"], "notes.txt: is neither a session"),
        ([tmp_path / "nothing"], "no such session folder or measurement log"),
        ([logs], "--scene: measurement logs hold no scene"),
        ([logs, "--scene", scene_path, "--trials", "5"], "--trials: only for a session replay"),
        ([logs, "--scene", scene_path, "--k", "2-4"], "--k: a live head asks one number of cameras per tick"),
        ([stray, "--scene", scene_path], f"{stray / 'cam77.jsonl'}: is the log of camera 'cam77', which the scene"),
        ([DEMO, "--scene", scene_path], "--scene: only for measurement logs"),
    ]
    for args, text in cases:
        run = replay(*args)
        assert run.returncode == 2, (args, run.stdout, run.stderr)
        assert run.stderr.count("\n") == 1 and run.stderr.startswith("error: ") and text in run.stderr, (args, run.stderr)
