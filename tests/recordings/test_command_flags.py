"""The recordings commands' numeric flags and exit codes: one line naming the flag and exit 2 for
a value no camera or room has; 130 and "interrupted" for Ctrl-C or SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from camnet.scene import SelectionConfig, save_scene
from recordings.session import load_session

from .conftest import REPO, run_py, small_scene


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    save_scene(replace(small_scene(2), selection=SelectionConfig(k=1)), path)
    return path


@pytest.mark.parametrize("args,flag,reason", [
    (["--placements", "2", "--fps", "nan"], "--fps", "must be finite"),
    (["--placements", "2", "--fps", "0"], "--fps", "must be > 0"),
    (["--placements", "2", "--fps", "5000"], "--fps", "must be <= 1000 (frames/s)"),
    (["--placements", "2", "--seed", "-1"], "--seed", "must be >= 0"),
    (["--placements", "2", "--people", "2.5"], "--people", "must be an integer"),
    (["--placements", "1000000000"], "--placements", "must be <= 100000"),
    (["--placements", "2", "--margin", "inf"], "--margin", "must be finite"),
    (["--placements", "2", "--margin", "1e6"], "--margin", "leaves no floor"),
    (["--placements", "2", "--marker-height", "1e6"], "--marker-height", "must be <= 393.701 (inch)"),
    (["--placements", "2", "--noise", "1,nan"], "--noise", "finite"),
    (["--placements", "2", "--noise", "1,3"], "--noise", "zeta must be <= 1"),
    (["--placements", "2", "--size", "40000x40000"], "--size", "over the decoding budget"),
    (["--placements", "100000", "--frames-per-placement", "10000"], "--frames-per-placement",
     "more than a session holds"),
    (["--grid", "2000x2"], "--grid", "1 to 1000"),
    (["--walkers", "0"], "--walkers", "must be >= 1"),
    (["--walkers", "3", "--seconds", "-1"], "--seconds", "must be > 0"),
    (["--walkers", "3", "--people", "2"], "--people", "leave --people out"),
])
def test_synth_numeric_flags_are_refused_in_one_line(scene_file, tmp_path, args, flag, reason):
    r = run_py("-m", "recordings.synth", str(scene_file), *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith(f"error: {flag}: ") and r.stderr.count("\n") == 1 and reason in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_a_trajectory_no_session_can_hold_is_refused_before_rendering(scene_file, tmp_path):
    csv = tmp_path / "t.csv"
    csv.write_text("t,x,y\n0,100,100\n1e12,120,100\n")
    r = run_py("-m", "recordings.synth", str(scene_file), "--trajectory", str(csv), "--out", str(tmp_path / "o"),
               timeout=60)
    assert r.returncode == 2 and "more than a session holds" in r.stderr and r.stderr.count("\n") == 1
    csv.write_text("0,100,100\n1,nan,100\n")
    r = run_py("-m", "recordings.synth", str(scene_file), "--trajectory", str(csv), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "row 2, column 2: must be finite" in r.stderr


@pytest.mark.parametrize("module,args", [
    ("recordings.session", ["--bogus", "x"]),
    ("recordings.session", ["--dry-run", "x"]),
    ("recordings.build", ["nope"]),
])
def test_argument_errors_are_one_line(module, args):
    r = run_py("-m", module, *args)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and r.stderr.count("\n") == 1


def test_synth_installs_its_signal_handlers_before_numpy_and_opencv_load():
    """`python -m recordings.synth` imports the package first: were numpy and OpenCV loaded there, a
    Ctrl-C in the first half second of a fresh clone would meet Python's default handler inside
    OpenCV's loader, whose bare except: swallows it (seen: 4 of 5 such Ctrl-Cs lost, the render ran on)."""
    r = run_py("-c", "import sys, recordings.synth; print(sorted({'numpy', 'cv2'} & set(sys.modules)))")
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("sig,started", [
    (signal.SIGTERM, None),
    (signal.SIGINT, None),
    # A background job of a non-interactive shell (`make test &`, a CI runner) starts with SIGINT
    # ignored, and Python keeps it so: synth then rendered on for minutes after Ctrl-C / kill -INT.
    (signal.SIGINT, _ignore_sigint),
], ids=["SIGTERM", "SIGINT", "SIGINT-inherited-ignored"])
def test_sigterm_ends_synth_like_ctrl_c(scene_file, tmp_path, sig, started):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "recordings.synth", str(scene_file), "--placements", "3000",
                             "--out", str(out)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=started)
    try:
        deadline = time.monotonic() + 120
        while not (out / "session.toml").exists():  # the session has begun: the earliest a user sees it
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.01)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "interrupted", err
    session = load_session(out)  # closed, never half-written: it reads back, its cameras line up
    assert session.status == "complete" and session.end_reason == "interrupted"
    assert [c.camera_id for c in session.cameras] == ["cam01", "cam06"]
