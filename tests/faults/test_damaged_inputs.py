"""Damaged inputs mid-stream (issue 24), on real processes: a real recording cut mid-file or with
its bytes scrambled mid-file, a measurement log cut mid-line by a killed node, a session with a
file missing or cut. Each gives one line a person can act on and either goes on with what it has
or stops cleanly (the exit code said here), never a traceback; what was written stays readable."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from labnode.mlog import read_log

from tests.support.net import free_port
from tests.support.processes import python_env, reap, start_logged
from tests.support.wait import wait_until

from .conftest import DEMO, REPO

pytestmark = pytest.mark.skipif(not (DEMO / "session.toml").is_file(), reason="recordings/demo is not in this checkout")
ANNOUNCED = 206  # cam01.avi's frames, as its header says


def _cut(src: Path, dst: Path, fraction: float = 0.5) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def _scramble(src: Path, dst: Path) -> Path:
    """40 kB of a third of the way in turned to noise (chunk headers and JPEG data alike)."""
    data = bytearray(src.read_bytes())
    start = len(data) // 3
    for i in range(start, start + 40_000):
        data[i] = (data[i] * 7 + 13) & 0xFF
    dst.write_bytes(bytes(data))
    return dst


def _node(video: Path, *args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "labnode", "run", "--camera", "cam01", "--source", f"file:{video}",
                           "--room", "damaged", "--listen", f"tcp/127.0.0.1:{free_port()}", "--stats", *args],
                          capture_output=True, text=True, timeout=timeout, env=python_env(), cwd=REPO)


def _warnings(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if " WARNING " in line or " ERROR " in line]


@pytest.mark.parametrize("damage", [_cut, _scramble], ids=["cut-mid-file", "scrambled-mid-file"])
def test_a_damaged_video_is_said_once_and_the_node_serves_what_it_has_then_ends(damage, tmp_path):
    video = damage(DEMO / "cam01.avi", tmp_path / "cam01.avi")
    logs = tmp_path / "mlog"
    run = _node(video, "--no-pace", "--log-measurements", str(logs))
    assert run.returncode == 0, run.stderr[-2000:]  # the end of what the file has is the end of the stream
    warnings = _warnings(run.stderr)
    assert len(warnings) == 1, warnings
    assert f"{video}: the video ends at frame " in warnings[0] and f"of the {ANNOUNCED} its header" in warnings[0]
    assert "Traceback" not in run.stderr and "[mjpeg" not in run.stderr and "source failed" not in run.stderr
    frames = json.loads(run.stdout)["cam01"]["frames"]
    assert 0 < frames < ANNOUNCED
    assert f"at frame {frames} of" in warnings[0]
    logged = read_log(logs / "cam01.jsonl")  # what was written stays readable
    assert len(logged.measurements) == frames and logged.skipped == 0


def test_a_cut_video_played_in_a_loop_is_said_once_and_keeps_publishing(tmp_path):
    video = _cut(DEMO / "cam01.avi", tmp_path / "cam01.avi")
    run = _node(video, "--no-pace", "--loop", "--duration", "4")
    assert run.returncode == 0, run.stderr[-2000:]
    frames = json.loads(run.stdout)["cam01"]["frames"]
    warnings = _warnings(run.stderr)
    assert len(warnings) == 1 and "looping over the" in warnings[0], warnings
    assert frames > ANNOUNCED  # it went round what it has several times


def test_a_measurement_log_cut_mid_line_by_a_killed_node_stays_readable_and_serves(tmp_path):
    logs = tmp_path / "mlog"
    port = free_port()
    args = ("run", "--camera", "cam01", "--source", f"file:{DEMO / 'cam01.avi'}", "--loop", "--room", "damaged",
            "--listen", f"tcp/127.0.0.1:{port}", "--log-measurements", logs)
    first = start_logged("labnode", *args, log=tmp_path / "first.log")
    log_file = logs / "cam01.jsonl"
    try:
        wait_until(lambda: log_file.is_file() and log_file.read_bytes().count(b"\n") >= 20, 60, 0.1,
                   "20 logged lines", [first])
        os.kill(first.pid, signal.SIGKILL)
        first.wait(10)
    finally:
        reap([first])
    data = log_file.read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n")
    log_file.write_bytes(data[: last + 1 + (len(data) - last) // 2])  # the last line cut in its middle
    whole = log_file.read_bytes().count(b"\n")
    second = start_logged("labnode", *args, "--duration", "3", log=tmp_path / "second.log")
    assert second.wait(60) == 0, (tmp_path / "second.log").read_text()[-2000:]
    second_log = (tmp_path / "second.log").read_text()
    assert _warnings(second_log) == [line for line in second_log.splitlines() if "ended mid-line" in line]
    assert len(_warnings(second_log)) == 1 and str(log_file) in _warnings(second_log)[0]

    replay = subprocess.run([sys.executable, "-m", "labnode", "replay-measurements", str(log_file), "--room", "damaged",
                             "--listen", f"tcp/127.0.0.1:{free_port()}", "--speed", "50", "--stats"],
                            capture_output=True, text=True, timeout=120, env=python_env(), cwd=REPO)
    assert replay.returncode == 0, replay.stderr[-2000:]
    warnings = _warnings(replay.stderr)
    assert len(warnings) == 1 and "skipped a bad line" in warnings[0] and f"{log_file}:{whole + 1}" in warnings[0]
    logged = read_log(log_file)
    assert logged.skipped == 1 and len(logged.measurements) >= 20 + 10  # both runs' lines, the torn one alone lost
    assert "Traceback" not in replay.stderr


def _missing_video(folder: Path) -> tuple[str, str]:
    (folder / "cam03.avi").unlink()
    return "cameras[2].video", "cam03.avi is missing"


def _cut_video(folder: Path) -> tuple[str, str]:
    _cut(DEMO / "cam02.avi", folder / "cam02.avi", 0.4)
    return "cameras[1].video", "cam02.avi is truncated"


def _missing_timestamps(folder: Path) -> tuple[str, str]:
    (folder / "cam04.timestamps.txt").unlink()
    return "cameras[3].timestamps", "cam04.timestamps.txt is missing"


def _cut_timestamps(folder: Path) -> tuple[str, str]:
    path = folder / "cam05.timestamps.txt"
    path.write_bytes(path.read_bytes()[:300])
    return "cameras[4].timestamps", "timestamps, n_frames = 206"


def _missing_scene(folder: Path) -> tuple[str, str]:
    (folder / "scene.toml").unlink()
    return "scene", "scene.toml is missing"


@pytest.mark.parametrize("damage", [_missing_video, _cut_video, _missing_timestamps, _cut_timestamps, _missing_scene],
                         ids=lambda f: f.__name__.strip("_"))
def test_a_session_with_a_file_missing_or_cut_stops_the_replay_in_one_line(damage, tmp_path):
    session = tmp_path / "session"
    shutil.copytree(DEMO, session)
    key, reason = damage(session)
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "clusterhead.cli", "replay", str(session), "--trials", "1", "--k", "2",
                          "--methods", "greedy"], capture_output=True, text=True, timeout=120, env=python_env(),
                         cwd=REPO)
    assert run.returncode == 2, run.stderr[-2000:]
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {session / 'session.toml'}: {key}: ") and reason in lines[0], lines[0]
    assert time.monotonic() - started < 60  # refused before any node starts
