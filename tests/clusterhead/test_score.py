"""`clusterhead score DATASET`: the command on a tiny dataset written with the dataset writer, its
JSON checked against errors computed by hand, its bad input refused in one line, its PNG written.

The dataset (tests/clusterhead/test_scoring.py's two cameras at right angles, 10 m away): frame 0
has person 1 at (1000, 0), on both optical axes, boxed at the image centre in both views, and
person 2 at (500, 0), on camera A's sight line to person 1, in no view; frame 10 has person 1
alone. With the visibility-aware localizer a target seen by both cameras is off by
|e| σ²/(s² + σ²), one seen by B alone by (e_x σ²/(s² + σ²), e_y), one seen by none by |e|: e the
target's seeded prior offset, drawn here from its own stream.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from recordings.dataset import Dataset, DatasetCamera, write_dataset
from tests.clusterhead.test_scoring import CENTRE_BOX, SIGMA, S, TRUTH, offset, two_camera_scene

SHRINK = SIGMA**2 / (S**2 + SIGMA**2)


def write_tiny_dataset(folder) -> None:
    scene = two_camera_scene()
    nan = [np.nan] * 4
    boxes = np.array([[CENTRE_BOX, CENTRE_BOX], [nan, nan], [CENTRE_BOX, CENTRE_BOX]], float)
    d = Dataset("cm", (DatasetCamera("A", 1920, 1080), DatasetCamera("B", 1920, 1080)), np.array([0, 10]),
                np.array([0, 0, 1]), np.array([1, 2, 1]), np.array([TRUTH, [500.0, 0.0], TRUTH], float), boxes,
                scene, "scene.toml")
    write_dataset(folder, d)


def score(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "clusterhead.cli", "score", *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    write_tiny_dataset(folder)
    return folder


@pytest.mark.parametrize("seen", ["boxes", "geometric"])
def test_json_matches_the_hand_computed_errors(tiny, tmp_path, seen):
    plot = tmp_path / "rms.png"
    done = score(str(tiny), "--json", "--selectors", "greedy,all", "-k", "2", "--localizers", "visibility",
                 "--seen", seen, "--workers", "1", "--plot", str(plot))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)  # exactly one JSON object on stdout
    e01, e02, e11 = offset(0, 1), offset(0, 2), offset(10, 1)
    first = np.linalg.norm(e01) * SHRINK if seen == "boxes" else math.hypot(e01[0] * SHRINK, e01[1])
    errors = np.array([first, np.linalg.norm(e02), np.linalg.norm(e11) * SHRINK])
    assert summary["units"] == "cm" and summary["targets"] == 3
    assert [(r["selector"], r["k"], r["localizer"]) for r in summary["rows"]] == [("greedy", 2, "visibility"),
                                                                                 ("all", 2, "visibility")]
    for row in summary["rows"]:
        assert set(row) == {"selector", "k", "localizer", "seen", "n", "rms", "median", "p90", "fallbacks",
                            "seen_fraction", "select_ms"}
        assert row["seen"] == seen and row["n"] == 3
        assert row["rms"] == pytest.approx(math.sqrt(np.mean(errors**2)), rel=1e-6)
        assert row["median"] == pytest.approx(np.median(errors), rel=1e-6)
        assert row["p90"] == pytest.approx(np.percentile(errors, 90), rel=1e-6)
        assert row["fallbacks"] == (1 if seen == "boxes" else 2)  # person 2; and person 1 behind person 2
        assert row["seen_fraction"] == pytest.approx((4 if seen == "boxes" else 3) / 6)
        assert row["select_ms"] >= 0
    png = plot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_the_table_and_every_localizer(tiny):
    done = score(str(tiny), "--workers", "1", "-k", "1,2")
    assert done.returncode == 0, done.stderr
    for word in ("linear", "visibility", "bayes", "greedy", "optimal", "closest", "uniform", "all 2 cameras"):
        assert word in done.stdout
    assert "3 targets" in done.stdout


@pytest.mark.process  # two spawned workers, through the library (not seen by tests/support/tiers)
def test_workers_give_the_same_numbers(tiny):
    from camnet.scene import load_scene
    from clusterhead.core.scoring import Protocol
    from clusterhead.offline.score import frame_people, load_inputs, run_score, summary_json

    dataset, scene = load_inputs(tiny, None)
    assert load_scene(tiny / "scene.toml").camera_ids == scene.camera_ids
    frames = frame_people(dataset, scene) * 5  # several tasks, finishing in any order
    protocol = Protocol(S, 30.0, 50.0, ks=(1, 2), localizers=("linear", "visibility"))
    one, two = (summary_json(run_score(scene, frames, protocol, w)) for w in (1, 2))
    strip = [[{k: v for k, v in r.items() if k != "select_ms"} for r in s["rows"]] for s in (one, two)]
    assert strip[0] == strip[1] and one["targets"] == two["targets"] == 15  # bit for bit


@pytest.mark.parametrize("args, words", [
    (["{missing}"], ["no such dataset folder"]),
    (["{tiny}", "--selectors", "greedy,best"], ["--selectors", "best"]),
    (["{tiny}", "-k", "3"], ["-k", "k = 3", "number of cameras"]),
    (["{tiny}", "--localizers", "kalman"], ["--localizers", "kalman"]),
    (["{tiny}", "--seen", "maybe"], ["--seen", "maybe"]),
    (["{tiny}", "--prior-sd", "0"], ["--prior-sd", "must be > 0"]),
    (["{tiny}", "--plot", "out.jpg"], ["--plot", ".png"]),
    (["{tiny}", "--scene", "{missing}/scene.toml"], ["scene.toml", "no such file"]),
])
def test_bad_input_is_one_line_and_exit_2(tiny, tmp_path, args, words):
    done = score(*(a.format(tiny=tiny, missing=tmp_path / "nowhere") for a in args))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    for word in words:
        assert word in lines[0]
    assert done.stdout == ""


def test_a_camera_the_scene_lacks_is_named(tiny, tmp_path):
    from dataclasses import replace

    from camnet.scene import save_scene

    scene = two_camera_scene()
    other = tmp_path / "other.toml"
    save_scene(replace(scene, cameras=scene.cameras[:1]), other)
    done = score(str(tiny), "--scene", str(other))
    assert done.returncode == 2
    assert "'B'" in done.stderr and "other.toml" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_sigterm_stops_the_workers_and_exits_130(tmp_path):
    """A long run on two workers, started with SIGINT ignored (as a script's background job is):
    SIGTERM ends it as Ctrl-C does, and no worker is left behind."""
    import os
    import signal
    import time

    scene = two_camera_scene()
    frames = 400
    boxes = np.tile(np.array([[CENTRE_BOX, CENTRE_BOX]], float), (frames, 1, 1))
    d = Dataset("cm", (DatasetCamera("A", 1920, 1080), DatasetCamera("B", 1920, 1080)), np.arange(frames),
                np.arange(frames), np.ones(frames, int), np.tile(TRUTH, (frames, 1)), boxes, scene, "scene.toml")
    write_dataset(tmp_path / "long", d)
    proc = subprocess.Popen([sys.executable, "-m", "clusterhead.cli", "score", str(tmp_path / "long"), "--workers", "2",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))

    def children() -> list[int]:
        out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout
        return [int(p) for p in out.split()]

    deadline = time.monotonic() + 120
    while len(children()) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = children()
    assert proc.poll() is None and len(workers) >= 2, "the run ended before its workers started"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted"
    time.sleep(0.5)
    for pid in workers:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        state = open(f"/proc/{pid}/stat").read().split(") ")[1][0]
        assert state == "Z", f"worker {pid} still running"


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_box_above_the_horizon_is_one_line_naming_frame_and_person(tmp_path, workers):
    """The target's centre 50 cm below the lenses, a box centre above the image's centre row (level
    cameras): no floor point at that height can have made it."""
    from dataclasses import replace

    scene = replace(two_camera_scene(), target_height=50.0)
    low = (CENTRE_BOX[0], 600.0, CENTRE_BOX[2], 680.0)  # centred below the centre row: fine
    high = (CENTRE_BOX[0], 100.0, CENTRE_BOX[2], 300.0)
    d = Dataset("cm", (DatasetCamera("A", 1920, 1080), DatasetCamera("B", 1920, 1080)), np.array([0, 10]),
                np.array([0, 1]), np.array([1, 4]), np.array([TRUTH, TRUTH], float),
                np.array([[low, low], [high, low]], float), scene, "scene.toml")
    write_dataset(tmp_path / "high", d)
    done = score(str(tmp_path / "high"), "--workers", workers, "--localizers", "visibility")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "frame 10, person 4" in lines[0] and "horizon" in lines[0], done.stderr
