"""`labnode record` as a real process: round trip, Ctrl-C, SIGKILL and a full disk mid-recording."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from camnet.scene import save_scene
from recordings.session import SessionWriter, iter_frames, load_session

from tests.support.wait import wait_until
from .conftest import REPO, run_py, small_scene

W, H = 96, 64


def coded_frame(i: int) -> np.ndarray:
    """Frame i shows i as two bars: column 3 * (i % 30) in the top half, 10 * (i // 30) below."""
    img = np.full((H, W, 3), 50, np.uint8)
    img[: H // 2, 3 * (i % 30):3 * (i % 30) + 3] = (220, 200, 180)
    img[H // 2:, 10 * (i // 30):10 * (i // 30) + 3] = (220, 200, 180)
    return img


def decode_index(img: np.ndarray) -> int:
    def centre(part):
        excess = np.clip(part[:, :, 0].astype(float).mean(0) - 120, 0, None)
        return float(np.dot(np.arange(W), excess) / excess.sum()) - 1

    return int(round(centre(img[: H // 2]) / 3)) + 30 * int(round(centre(img[H // 2:]) / 10))


@pytest.fixture(scope="module")
def source_video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("src") / "src"
    with SessionWriter(path, fps=15.0, sync_every_frames=None, sync_every_seconds=None) as w:
        w.add_camera("src", W, H)
        for i in range(150):
            w.write("src", coded_frame(i), i / 15)
    assert [decode_index(img) for _, _, img in iter_frames(load_session(path), "src")] == list(range(150))
    return path / "src.avi"


def record_cmd(src: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "labnode", "record", "--camera", "cam01", "--source", f"file:{src}",
            "--camera", "cam06", "--source", f"file:{src}", "--out", str(out), *extra]


def assert_frames_are_the_source_frames(session, n_min: int) -> None:
    for cam in session.cameras:
        idx = [decode_index(img) for _, _, img in iter_frames(session, cam.camera_id)]
        assert len(idx) == cam.n_frames >= n_min
        assert idx == list(range(len(idx)))
        assert (np.diff(cam.timestamps) > 0).all()


def committed(out: Path) -> int:
    try:
        data = tomllib.loads((out / "session.toml").read_text())
    except (FileNotFoundError, tomllib.TOMLDecodeError):
        return 0
    cams = data.get("cameras", [])
    return min((c["n_frames"] for c in cams), default=0) if len(cams) == 2 else 0


def start_and_wait(cmd: list[str], out: Path, frames: int, **kw) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    wait_until(lambda: committed(out) >= frames, 60, 0.05, "the recording to start", [proc])
    return proc


def test_record_round_trip_with_a_scene(source_video, tmp_path):
    scene_path = tmp_path / "scene.toml"
    save_scene(small_scene(3), scene_path)
    out = tmp_path / "rec"
    r = subprocess.run(record_cmd(source_video, out, "--frames", "40", "--no-pace", "--scene", str(scene_path),
                                  "--kind", "calibration"), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "cam01 40, cam06 40 frames" in r.stderr
    s = load_session(out)
    assert (s.status, s.kind, s.camera_ids, s.n_frames) == ("complete", "calibration", ("cam01", "cam06"), 40)
    assert s.scene.camera_ids == small_scene(3).camera_ids
    assert (out / "scene.toml").read_bytes() == scene_path.read_bytes()
    assert s.time_origin is not None and s.cameras[0].timestamps[0] >= 0
    assert_frames_are_the_source_frames(s, 40)


def test_a_source_that_ends_ends_the_recording(source_video, tmp_path):
    out = tmp_path / "rec"
    r = subprocess.run(record_cmd(source_video, out, "--no-pace"), cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    s = load_session(out)
    assert s.n_frames == 150 and s.end_reason == "cam01 ended; cam06 ended"
    assert_frames_are_the_source_frames(s, 150)


def test_ctrl_c_mid_recording_closes_a_valid_session(source_video, tmp_path):
    out = tmp_path / "rec"
    proc = start_and_wait(record_cmd(source_video, out, "--sync-every", "0.2"), out, 8)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "(interrupted)" in err
    s = load_session(out)
    assert (s.status, s.end_reason) == ("complete", "interrupted")
    assert all(8 <= c.n_frames < 150 for c in s.cameras)  # live cameras need not have equal counts
    assert_frames_are_the_source_frames(s, 8)


def test_sigkill_mid_recording_leaves_the_last_checkpoint(source_video, tmp_path):
    out = tmp_path / "rec"
    proc = start_and_wait(record_cmd(source_video, out, "--sync-every", "0.2"), out, 8)
    time.sleep(0.3)  # let it get between checkpoints
    proc.kill()
    proc.communicate(timeout=30)
    s = load_session(out)
    assert s.status == "recording" and all(8 <= c.n_frames < 150 for c in s.cameras)
    assert_frames_are_the_source_frames(s, 8)
    # The check command accepts it too.
    r = run_py("-m", "recordings.session", str(out))
    assert r.returncode == 0 and "recording" in r.stdout


def test_a_full_disk_stops_the_recording_and_keeps_what_fits(source_video, tmp_path):
    out = tmp_path / "rec"
    limit = 60_000  # bytes per file: RLIMIT_FSIZE makes writes beyond it fail (EFBIG), as a full disk does

    def small_disk():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    # Paced (at 300 fps, so it is quick): unpaced, one camera's thread can run far ahead of the other,
    # and when it fills the disk first the other may hold fewer than 10 frames.
    cmd = [a + "?fps=300" if a.startswith("file:") else a for a in record_cmd(source_video, out)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, preexec_fn=small_disk, env=env)
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and "Traceback" not in r.stderr
    s = load_session(out)
    assert s.status == "complete" and s.end_reason.startswith("disk full")
    assert all(c.video.stat().st_size <= limit for c in s.cameras)
    assert all(10 <= c.n_frames < 150 for c in s.cameras)
    assert_frames_are_the_source_frames(s, 10)


@pytest.mark.parametrize("args,prefix", [
    (["--camera", "a", "--source", "file:x.avi", "--camera", "b"], "error: --source: 2 --camera but 1 --source"),
    (["--camera", "a", "--source", "webcam:0"], "error: --source: a: source 'webcam:0'"),
    (["--camera", "a", "--source", "file:/nonexistent.avi"], "error: --source: a: /nonexistent.avi: no such"),
    (["--camera", "a", "--source", "file:x.avi", "--frames", "0"], "error: --frames: must be >= 1"),
    (["--camera", "a b", "--source", "file:x.avi"], "error: --camera: camera id 'a b' must be 1-64 characters"),
])
def test_bad_record_arguments_give_one_line_and_no_folder(tmp_path, args, prefix):
    out = tmp_path / "rec"
    r = run_py("-m", "labnode", "record", *args, "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(prefix) and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()


def test_a_camera_missing_from_the_scene_is_refused(source_video, tmp_path):
    save_scene(small_scene(2), tmp_path / "scene.toml")
    r = run_py("-m", "labnode", "record", "--camera", "cam77", "--source", f"file:{source_video}",
               "--scene", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "rec"))
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {tmp_path / 'scene.toml'}: cameras: camera 'cam77' is not in the scene")
    assert not (tmp_path / "rec").exists()


def test_step_mode_records_the_points_with_ground_truth(source_video, tmp_path):
    pts = tmp_path / "points.csv"
    pts.write_text("x,y\n30,40\n100,50\n200,150\n")
    out = tmp_path / "cal"
    cmd = record_cmd(source_video, out, "--points", str(pts), "--frames-per-point", "4", "--background-frames", "3")
    cmd[cmd.index(f"file:{source_video}")] = f"file:{source_video}?loop=true"
    r = subprocess.run(cmd, cwd=REPO, input="\n\ns\n\n", capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "place the target at point 2/3 (100, 50)" in r.stderr
    s = load_session(out)
    assert s.kind == "calibration" and s.end_reason == "all 3 points" and s.n_frames == 11
    gt = s.ground_truth
    assert gt.placement.tolist() == [-1] * 3 + [0] * 4 + [2] * 4  # point 2 was skipped
    np.testing.assert_array_equal(gt.placements, [[30, 40], [100, 50], [200, 150]])
    np.testing.assert_array_equal(gt.positions[3], [30, 40])


def test_ctrl_c_at_a_step_prompt_keeps_the_steps_done(source_video, tmp_path):
    pts = tmp_path / "points.csv"
    pts.write_text("30,40\n100,50\n")
    out = tmp_path / "cal"
    cmd = record_cmd(source_video, out, "--points", str(pts), "--frames-per-point", "4", "--background-frames", "3")
    cmd[cmd.index(f"file:{source_video}")] = f"file:{source_video}?loop=true"
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    proc.stdin.write("\n")
    proc.stdin.flush()
    deadline = time.monotonic() + 60
    while "frame_placement = [-1, -1, -1]" not in ((out / "session.toml").read_text()
                                                   if (out / "session.toml").exists() else ""):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    s = load_session(out)
    assert (s.status, s.end_reason, s.n_frames) == ("complete", "interrupted", 3)
    assert s.ground_truth.placement.tolist() == [-1, -1, -1]


def test_a_source_cut_short_ends_its_camera_and_the_others_go_on(source_video, tmp_path):
    """A video cut mid-file (its header still announces 150 frames) is damaged input, not a lost
    camera: said once, its camera ends after the frames it has, the other camera records on."""
    broken = tmp_path / "broken.avi"
    data = source_video.read_bytes()
    broken.write_bytes(data[: len(data) // 2])
    out = tmp_path / "rec"
    r = subprocess.run([sys.executable, "-m", "labnode", "record", "--camera", "cam01", "--source", f"file:{broken}",
                        "--camera", "cam06", "--source", f"file:{source_video}", "--no-pace", "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("the video ends at frame") == 1, r.stderr
    s = load_session(out)
    assert s.status == "complete" and "cam01 ended" in s.end_reason and "cam06 ended" in s.end_reason
    assert 10 <= s.camera("cam01").n_frames < 150 and s.camera("cam06").n_frames == 150
    assert_frames_are_the_source_frames(s, 10)


def test_seconds_limits_the_recording(source_video, tmp_path):
    out = tmp_path / "rec"
    r = subprocess.run(record_cmd(source_video, out, "--seconds", "0.5"), cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    s = load_session(out)
    assert s.end_reason == "0.5 s" and all(1 <= c.n_frames < 150 for c in s.cameras)
    assert all(0 <= c.timestamps[0] < c.timestamps[-1] < 60.0 for c in s.cameras)  # from time_origin, not Unix time
