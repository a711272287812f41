"""`python -m recordings.session --repair`: the frames a SIGKILLed recording wrote after its last
checkpoint are committed, nothing recorded is lost, every frame plays in OpenCV with its timestamp."""

from __future__ import annotations

import random
import signal
import subprocess
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from recordings.avi import scan_avi
from recordings.session import SessionError, SessionWriter, load_session, repair_session

from tests.support.wait import wait_until
from .conftest import REPO, run_py
from .test_record import W, H, coded_frame, decode_index, record_cmd, source_video  # noqa: F401 (fixture)


def frames_on_disk(out: Path, camera: str = "cam01") -> int:
    """Whole frames in a camera's AVI right now (what a kill would leave)."""
    try:
        return len(scan_avi(out / f"{camera}.avi").frames)
    except (FileNotFoundError, ValueError):
        return 0


def timestamp_lines(path: Path) -> list[float]:
    return [float(x) for x in path.read_bytes().split(b"\n")[:-1]]


def opencv_frames(video: Path) -> list[np.ndarray]:
    """Every frame OpenCV's FFmpeg backend plays, in order."""
    cap = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
    out = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        out.append(img)
    cap.release()
    return out


def assert_everything_recorded_is_committed(out: Path, before: dict[str, int]) -> None:
    """After repair: per camera, the committed count is every timed whole frame on disk, at least
    what was committed before; OpenCV plays exactly those frames, in the source's order, and the
    timestamps are the file's lines."""
    s = load_session(out)
    assert s.status == "repaired" and s.repair["previous_status"] == "recording"
    for cam in s.cameras:
        ts_file = timestamp_lines(out / f"{cam.camera_id}.timestamps.txt")
        assert cam.n_frames >= before[cam.camera_id]
        assert cam.n_frames == min(len(scan_avi(cam.video).frames), len(ts_file))
        np.testing.assert_array_equal(cam.timestamps, ts_file[:cam.n_frames])
        played = opencv_frames(cam.video)
        assert len(played) >= cam.n_frames and int(cv2.VideoCapture(str(cam.video)).get(
            cv2.CAP_PROP_FRAME_COUNT)) == cam.n_frames
        assert [decode_index(img) for img in played[:cam.n_frames]] == list(range(cam.n_frames))
        assert (np.diff(cam.timestamps) > 0).all()


def committed_counts(out: Path) -> dict[str, int]:
    data = tomllib.loads((out / "session.toml").read_text())
    return {c["id"]: c["n_frames"] for c in data.get("cameras", [])}


def kill_when(proc: subprocess.Popen, out: Path, frames: int, extra_s: float) -> None:
    """SIGKILL once `frames` whole frames are on disk, plus `extra_s` seconds."""
    wait_until(lambda: frames_on_disk(out) >= frames and frames_on_disk(out, "cam06") >= frames, 90, 0.02,
               "the recording to start", [proc])
    time.sleep(extra_s)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_labnode_record_sigkilled_at_a_random_moment_is_repaired_whole(source_video, tmp_path, seed):  # noqa: F811
    rnd = random.Random(seed)
    out = tmp_path / "rec"
    sync = rnd.choice(["0.3", "0.7", "30"])  # 30: killed before the first checkpoint
    proc = subprocess.Popen(record_cmd(source_video, out, "--sync-every", sync), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kill_when(proc, out, rnd.randint(2, 12), rnd.uniform(0.0, 0.8))
    before = committed_counts(out)
    on_disk = {c: frames_on_disk(out, c) for c in before}
    r = run_py("-m", "recordings.session", "--repair", str(out))
    assert r.returncode == 0, r.stderr
    assert "repaired" in r.stdout and "frames recovered" in r.stdout
    assert_everything_recorded_is_committed(out, before)
    s = load_session(out)
    for cam in s.cameras:  # at most the one frame whose timestamp line the kill cut off is untimed
        assert on_disk[cam.camera_id] - 1 <= cam.n_frames <= on_disk[cam.camera_id]


def test_a_recording_killed_before_its_first_checkpoint_keeps_its_frames(source_video, tmp_path):  # noqa: F811
    out = tmp_path / "rec"
    proc = subprocess.Popen(record_cmd(source_video, out, "--sync-every", "60"), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kill_when(proc, out, 10, 0.0)
    assert set(committed_counts(out).values()) == {0}  # nothing committed yet
    check = run_py("-m", "recordings.session", str(out))
    assert check.returncode == 0 and "frames on disk after the last checkpoint" in check.stdout
    assert repair_session(out).recovered >= 2 * 9
    assert_everything_recorded_is_committed(out, {"cam01": 10 - 1, "cam06": 10 - 1})


def killed_writer(path: Path, n: int, checkpoint_at: int) -> None:
    """A SessionWriter in this process, abandoned like a SIGKILL: frames after the checkpoint
    are on disk, session.toml still says `checkpoint_at`."""
    w = SessionWriter(path, fps=15.0, sync_every_frames=None, sync_every_seconds=None)
    w.add_camera("cam01", W, H)
    for i in range(n):
        w.write("cam01", coded_frame(i), i / 15)
        if i + 1 == checkpoint_at:
            w.sync()
    for s in w._sinks.values():  # the process dies: the OS closes the files as they are
        s.video._file.close()
        s.ts.close()


def test_a_partial_frame_and_a_partial_timestamp_are_cut_never_a_whole_frame(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 20, 5)
    avi, ts = out / "cam01.avi", out / "cam01.timestamps.txt"
    with open(avi, "ab") as f:  # the kill came in the middle of frame 20's chunk
        f.write(b"00dc" + (5000).to_bytes(4, "little") + b"\xff\xd8" + b"x" * 100)
    with open(ts, "ab") as f:
        f.write(b"1.3")  # ... and of a timestamp line
    report = repair_session(out)
    assert [(c.committed, c.frames) for c in report.cameras] == [(5, 20)]
    assert_everything_recorded_is_committed(out, {"cam01": 5})
    assert not scan_avi(avi).truncated_tail


def test_a_frame_without_its_timestamp_stays_on_disk_uncommitted(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 12, 4)
    ts = out / "cam01.timestamps.txt"
    ts.write_bytes(b"".join(line + b"\n" for line in ts.read_bytes().split(b"\n")[:11]))  # frame 11 untimed
    assert repair_session(out).cameras[0].frames == 11
    assert len(scan_avi(out / "cam01.avi").frames) == 12  # kept, not cut
    assert load_session(out).cameras[0].n_frames == 11


def test_repairing_twice_or_a_complete_session_changes_nothing(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 9, 3)
    assert repair_session(out).recovered == 6
    snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
    again = repair_session(out)
    assert again.recovered == 0 and not again.written
    assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot
    done = tmp_path / "done"
    with SessionWriter(done, fps=15.0) as w:
        w.add_camera("cam01", W, H)
        w.write("cam01", coded_frame(0), 0.0)
    snapshot = {p.name: p.read_bytes() for p in done.iterdir()}
    r = run_py("-m", "recordings.session", "--repair", str(done))
    assert r.returncode == 0 and "nothing to repair" in r.stdout
    assert {p.name: p.read_bytes() for p in done.iterdir()} == snapshot


def test_a_dry_run_says_what_it_would_recover_and_writes_nothing(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 9, 3)
    snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
    r = run_py("-m", "recordings.session", "--repair", "--dry-run", str(out))
    assert r.returncode == 0 and "would repair (recording): 6 frames recovered (cam01 3 -> 9)" in r.stdout
    assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot


def test_a_video_shorter_than_its_committed_frames_is_refused_untouched(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 9, 6)
    avi = out / "cam01.avi"
    scan = scan_avi(avi)
    with open(avi, "r+b") as f:
        f.truncate(scan.frames[3][0] + 10)  # committed frames 3..5 are gone
    snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
    r = run_py("-m", "recordings.session", "--repair", str(out))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "cameras[0]" in r.stderr and "truncated" in r.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot
    with pytest.raises(SessionError, match="3 whole frames but 6 are committed"):
        repair_session(out)


def test_a_repair_table_in_a_session_that_was_not_repaired_is_refused(tmp_path):
    out = tmp_path / "s"
    killed_writer(out, 4, 4)
    toml = out / "session.toml"
    toml.write_text(toml.read_text() + '\n[repair]\nprevious_status = "recording"\n')
    with pytest.raises(SessionError, match="repair: only a \"repaired\" session"):
        load_session(out)
