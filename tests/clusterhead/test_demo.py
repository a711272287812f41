"""`make demo`: the selection comparison without a session, the replay with one."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "recordings" / "demo"


def run_demo(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "clusterhead.demo", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO, env={"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")})


def test_without_a_session_it_prints_the_selection_comparison(tmp_path):
    proc = run_demo("--out", tmp_path, "--session", tmp_path / "nowhere")
    assert proc.returncode == 0, proc.stderr
    assert "selection comparison" in proc.stdout
    for name in ("greedy", "optimal", "closest", "uniform"):
        assert name in proc.stdout
    result = json.loads((tmp_path / "selection.json").read_text())
    assert result["k"] == [2, 3, 4, 5, 6, 7]
    g, c, u = (result["methods"][m]["predicted_rms"] for m in ("greedy", "closest", "uniform"))
    assert all(gi <= ci + 1e-9 and gi <= ui + 1e-9 for gi, ci, ui in zip(g, c, u))
    assert (tmp_path / "selection.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.skipif(not (DEMO / "session.toml").is_file(), reason="recordings/demo is not in this checkout")
def test_with_the_bundled_session_it_replays_it(tmp_path):
    proc = run_demo("--out", tmp_path, "--trials", 2, "--speed", 3)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "paper's linear estimator" in proc.stdout
    assert f"Rerun recording: {tmp_path / 'replay.rrd'}" in proc.stdout
    report = json.loads((tmp_path / "replay.json").read_text())
    assert report["placements"] == 100 and report["trials"] == 2
    assert (tmp_path / "replay.png").is_file() and (tmp_path / "replay.rrd").stat().st_size > 0


def test_bad_arguments_are_one_line_errors(tmp_path):
    proc = run_demo("--out", tmp_path, "--trials", 0)
    assert proc.returncode == 2 and proc.stderr.strip().startswith("error: --trials:")
    assert "Traceback" not in proc.stderr
    (tmp_path / "a-file").write_text("")
    proc = run_demo("--out", tmp_path / "a-file", "--selection-only")
    assert proc.returncode == 2 and proc.stderr.strip().startswith("error: --out:"), proc.stderr


def test_numeric_demo_flags_out_of_range_are_one_line_exit_2(tmp_path):
    for args, flag in ((["--speed", "inf"], "--speed"), (["--trials", "-5"], "--trials")):
        proc = run_demo("--out", tmp_path, *args)
        assert proc.returncode == 2 and proc.stderr.strip().startswith(f"error: {flag}:"), proc.stderr
