"""Exit codes a service manager can use, and one-line refusals of bad numbers and networks."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from labnode import synthetic as S
from tests.labnode.helpers import REPO
from tests.support.net import endpoint, free_port
from tests.support.processes import run_module
from tests.support.wait import wait_until


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("exit-video") / "v.avi"
    S.write_video(path, n_frames=30, fps=30.0, empty_frames=5)
    return path


def _labnode(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_module("labnode", *args, timeout=timeout)


def _one_error_line(run: subprocess.CompletedProcess) -> str:
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr
    errors = [ln for ln in run.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1, run.stderr
    return errors[0]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_record_ends_the_same_on_sigterm_and_sigint(video, tmp_path, sig):
    out = tmp_path / "session"
    proc = subprocess.Popen([sys.executable, "-m", "labnode", "record", "--camera", "c1",
                             "--source", f"file:{video}?loop=true", "--out", str(out)],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: (out / "session.toml").exists() or any(out.glob("*.avi")), timeout=30, what="recording")
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err


def test_a_node_whose_every_camera_fails_on_its_settings_exits_2(video, tmp_path):
    cfg = tmp_path / "node.toml"
    cfg.write_text(f'listen = ["{endpoint(free_port())}"]\n[scanline]\nroi_rows = [1000, 1100]\n'
                   f'[[camera]]\nid = "c1"\nsource = "file:{video}"\noptions = {{ loop = true }}\n'
                   f'[[camera]]\nid = "c2"\nsource = "file:{video}"\noptions = {{ loop = true }}\n')
    started = time.monotonic()
    line = _one_error_line(_labnode("run", "--config", str(cfg)))
    assert time.monotonic() - started < 30  # it does not wait for a signal once nothing can run
    assert "camera c1: scanline.roi_rows [1000, 1100] lies below the camera's 480-row frames" in line
    assert "camera c2" in line


def test_an_address_this_machine_does_not_have_is_one_line(video):
    # 192.0.2.1 is TEST-NET-1: binding fails locally (EADDRNOTAVAIL); no packet leaves the machine
    line = _one_error_line(_labnode("run", "--camera", "c1", "--source", f"file:{video}",
                                    "--listen", "tcp/192.0.2.1:7447", "--insecure"))
    assert "Cannot assign requested address" in line and ".rs:" not in line


@pytest.mark.parametrize("flags,needle", [
    (["--ring-size", "0"], "--ring-size"),
    (["--ring-size", "100000000"], "--ring-size"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "-1"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--report-every", "-5"], "--report-every"),
    (["--report-every", "nan"], "--report-every"),
])
def test_numeric_run_flags_are_refused_in_one_line(video, flags, needle):
    line = _one_error_line(_labnode("run", "--camera", "c1", "--source", f"file:{video}",
                                    "--listen", endpoint(free_port()), *flags))
    assert needle in line


@pytest.mark.parametrize("uri,needle", [
    ("?fps=nan", "fps='nan'"), ("?fps=-30", "must be > 0"), ("?fps=0", "must be > 0"), ("?fps=1e9", "<= 1000"),
])
def test_source_options_out_of_range_are_refused(video, uri, needle):
    line = _one_error_line(_labnode("run", "--camera", "c1", "--source", f"file:{video}{uri}",
                                    "--listen", endpoint(free_port())))
    assert needle in line


@pytest.mark.parametrize("flags,needle", [
    (["--speed", "0"], "--speed"), (["--speed", "nan"], "--speed"), (["--ring-size", "0"], "--ring-size"),
    (["--duration", "-1"], "--duration"),
])
def test_numeric_replay_flags_are_refused_in_one_line(tmp_path, flags, needle):
    log = tmp_path / "c1.jsonl"
    log.write_text('{"v":1,"type":"measurement","room":"r","camera_id":"c1","frame_index":0,"timestamp":1.0,'
                   '"seen":false,"center_col":null,"width_px":0.0,"image_width":8}\n')
    line = _one_error_line(_labnode("replay-measurements", str(log), "--listen", endpoint(free_port()), *flags))
    assert needle in line


def test_query_timeout_must_be_finite():
    line = _one_error_line(_labnode("query", "--camera", "c1", "--connect", endpoint(free_port()),
                                    "--timeout", "inf"))
    assert "--timeout" in line
