"""The session format: write -> read round trips, interruption at any point, one-line errors."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from camnet.errors import UserError
from recordings.avi import MjpegAviWriter, scan_avi
from recordings.session import (GroundTruth, Person, SessionError, SessionWriter, iter_frames, load_session,
                                read_background)

from .conftest import run_py, small_scene


def frame(i: int, w: int = 64, h: int = 48) -> np.ndarray:
    """A frame whose content encodes i (a bright bar at column 2i), so decoding can be checked."""
    img = np.full((h, w, 3), 40, np.uint8)
    img[:, (2 * i) % w:(2 * i) % w + 3] = (200, 120, 60)
    return img


def bar_column(img: np.ndarray) -> int:
    """Centre column of the bar (its centroid, robust to JPEG ringing)."""
    excess = np.clip(img[:, :, 0].astype(float).mean(0) - 100.0, 0, None)
    return int(round(float(np.dot(np.arange(img.shape[1]), excess) / excess.sum())))


def write_session(path: Path, n: int = 12, cams=("cam01", "cam06"), gt: bool = True, **kw) -> Path:
    scene = small_scene(3)
    with SessionWriter(path, fps=15.0, kind="placements", scene=scene, **kw) as w:
        for cid in cams:
            w.add_camera(cid, 64, 48)
        if gt:
            fp = np.array([-1, -1] + [0] * 5 + [1] * (n - 7))
            people = (Person(np.column_stack([np.linspace(10, 200, n), np.full(n, 50.0)]), 12.0, 66.0),)
            offsets = np.arange(n * len(cams), dtype=float).reshape(n, len(cams)) / 10
            w.set_ground_truth(GroundTruth.from_placements([[100.0, 90.0], [170.5, 120.25]], fp, marker_height=40.0,
                                                           marker_diameter=4.0, noise_sigma_o=1.0, noise_zeta=0.0012,
                                                           offsets=offsets, people=people,
                                                           real_static_occluders=(0,)))
        for i in range(n):
            for cid in cams:
                w.write(cid, frame(i), 0.5 + i / 15.0)
        w.set_background(cams[0], frame(0))
    return path


def test_round_trip(tmp_path):
    path = write_session(tmp_path / "s")
    s = load_session(path)
    assert (s.kind, s.status, s.fps, s.format_version) == ("placements", "complete", 15.0, 1)
    assert s.camera_ids == ("cam01", "cam06") and s.n_frames == 12
    assert s.scene is not None and s.scene.camera_ids == small_scene(3).camera_ids
    cam = s.camera("cam06")
    np.testing.assert_allclose(cam.timestamps, 0.5 + np.arange(12) / 15.0, atol=1e-6)
    frames = list(iter_frames(s, "cam06"))
    assert [i for i, _, _ in frames] == list(range(12))
    assert [bar_column(img) for _, _, img in frames] == [(2 * i) % 64 + 1 for i in range(12)]
    part = list(iter_frames(s, "cam06", 5, 8))  # seeking lands on the right frames
    assert [i for i, _, _ in part] == [5, 6, 7]
    assert [bar_column(img) for _, _, img in part] == [11, 13, 15]
    assert read_background(s, "cam01").shape == (48, 64, 3) and read_background(s, "cam06") is None
    gt = s.ground_truth
    assert gt.placement.tolist() == [-1, -1] + [0] * 5 + [1] * 5
    assert np.isnan(gt.positions[:2]).all()
    np.testing.assert_array_equal(gt.positions[7], [170.5, 120.25])
    assert (gt.marker_height, gt.marker_diameter, gt.noise_sigma_o, gt.noise_zeta) == (40.0, 4.0, 1.0, 0.0012)
    np.testing.assert_array_equal(gt.offsets, np.arange(24, dtype=float).reshape(12, 2) / 10)
    assert gt.real_static_occluders == (0,)
    np.testing.assert_array_equal(gt.people[0].positions[:, 0], np.linspace(10, 200, 12))


def test_a_tracking_trajectory_with_unknown_frames_round_trips(tmp_path):
    pos = np.array([[1.0, 2.0], [np.nan, np.nan], [3.0, 4.5]])
    with SessionWriter(tmp_path / "t", fps=30.0) as w:
        w.add_camera("a", 64, 48)
        w.set_ground_truth(GroundTruth(pos, np.full(3, -1), np.zeros((0, 2))))
        for i in range(3):
            w.write("a", frame(i), i / 30)
    s = load_session(tmp_path / "t")
    assert s.scene is None and s.kind == "tracking"
    np.testing.assert_array_equal(s.ground_truth.positions, pos)


def test_a_killed_writer_leaves_a_valid_session_at_every_checkpoint(tmp_path):
    """Snapshot the folder mid-recording (what a SIGKILL would leave) and load each snapshot."""
    src = tmp_path / "live"
    w = SessionWriter(src, fps=15.0, sync_every_frames=4, sync_every_seconds=None)
    w.add_camera("a", 64, 48)
    snapshots = []
    for i in range(15):
        w.write("a", frame(i), i / 15)
        snap = tmp_path / f"snap{i}"
        shutil.copytree(src, snap)
        snapshots.append(snap)
    for i, snap in enumerate(snapshots):
        s = load_session(snap)
        committed = (i + 1) // 4 * 4
        assert s.status == "recording" and s.camera("a").n_frames == committed
        assert [bar_column(img) for _, _, img in iter_frames(s, "a")] == [(2 * k) % 64 + 1 for k in range(committed)]
    w.close()
    s = load_session(src)
    assert s.status == "complete" and s.n_frames == 15


def test_a_video_cut_after_the_last_checkpoint_still_loads(tmp_path):
    src = tmp_path / "live"
    w = SessionWriter(src, fps=15.0, sync_every_frames=5, sync_every_seconds=None)
    w.add_camera("a", 64, 48)
    for i in range(8):
        w.write("a", frame(i), i / 15)
    committed_bytes = sum(8 + n + (n & 1) for _, n in scan_avi(src / "a.avi").frames[:5])
    full = (src / "a.avi").read_bytes()
    for cut in range(len(full) - 1, 224 + 12 + committed_bytes, -97):  # anywhere after the 5th frame
        snap = tmp_path / f"cut{cut}"
        shutil.copytree(src, snap)
        (snap / "a.avi").write_bytes(full[:cut])
        assert load_session(snap).camera("a").n_frames == 5
    w.close()


def test_interrupting_the_with_block_closes_the_session(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with SessionWriter(tmp_path / "s", fps=10.0) as w:
            w.add_camera("a", 64, 48)
            for i in range(3):
                w.write("a", frame(i), i / 10)
            raise KeyboardInterrupt
    s = load_session(tmp_path / "s")
    assert (s.status, s.end_reason, s.n_frames) == ("complete", "interrupted", 3)


def test_mjpeg_avi_plays_in_opencv_with_and_without_index(tmp_path):
    w = MjpegAviWriter(tmp_path / "v.avi", 64, 48, 15.0)
    for i in range(6):
        w.write(frame(i))
    w.sync()
    shutil.copy(tmp_path / "v.avi", tmp_path / "unindexed.avi")
    w.close()
    for name, api in (("v.avi", cv2.CAP_FFMPEG), ("v.avi", cv2.CAP_OPENCV_MJPEG), ("unindexed.avi", cv2.CAP_FFMPEG)):
        cap = cv2.VideoCapture(str(tmp_path / name), api)
        cols = []
        while True:
            ok, img = cap.read()
            if not ok:
                break
            cols.append(bar_column(img))
        assert cols == [2 * i + 1 for i in range(6)], name
        assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15.0)


def test_the_writer_refuses_bad_input(tmp_path):
    write_session(tmp_path / "s", gt=False)
    with pytest.raises(SessionError, match="already holds a session"):
        SessionWriter(tmp_path / "s", fps=15.0)
    with SessionWriter(tmp_path / "t", fps=15.0) as w:
        w.add_camera("a", 64, 48)
        w.write("a", frame(0), 1.0)
        with pytest.raises(ValueError, match="not after"):
            w.write("a", frame(1), 1.0)
        with pytest.raises(ValueError, match="64x48"):
            w.write("a", np.zeros((10, 10, 3), np.uint8), 2.0)
        with pytest.raises(SessionError, match="given twice"):
            w.add_camera("a", 64, 48)
    assert load_session(tmp_path / "t").n_frames == 1



def test_a_bad_camera_id_names_the_folder_and_the_camera_not_a_flag(tmp_path):
    with pytest.raises(SessionError) as err:
        SessionWriter(tmp_path / "s", fps=15.0, cameras={"cam 1": (64, 48)})
    assert (err.value.source, err.value.field) == (str(tmp_path / "s"), "cam 1") and "--" not in str(err.value)
    assert not (tmp_path / "s").exists()  # refused before anything is written
    with SessionWriter(tmp_path / "t", fps=15.0, cameras={"a": (64, 48)}) as w:
        with pytest.raises(SessionError, match="given twice") as err:
            w.add_camera("a", 64, 48)
    assert err.value.field == "a"


def test_a_ctrl_c_between_a_frames_chunk_and_its_timestamp_waits_for_the_frame(tmp_path, monkeypatch):
    """A SIGINT (camnet.cli's handler, as the commands install it) lands between a frame's AVI chunk
    and its timestamp line: the frame is finished first, then the interrupt closes the session."""
    import signal

    from camnet.cli import signals_interrupt
    from recordings.session import writer

    calls = []

    def write_all(f, data):  # the timestamp line's write: the moment a signal would split the frame
        calls.append(data)
        if len(calls) == 3:  # a's second frame
            signal.raise_signal(signal.SIGINT)
        return real(f, data)

    real = writer.write_all
    monkeypatch.setattr(writer, "write_all", write_all)
    with signals_interrupt(), pytest.raises(KeyboardInterrupt):
        with SessionWriter(tmp_path / "s", fps=15.0, cameras={"a": (64, 48), "b": (64, 48)}) as w:
            for i in range(20):
                for cid in ("a", "b"):
                    w.write(cid, frame(i), 1.0 + i / 15)
    s = load_session(tmp_path / "s")
    assert (s.status, s.end_reason) == ("complete", "interrupted")
    assert [c.n_frames for c in s.cameras] == [2, 1]  # a's second frame whole, b's never begun
    assert [bar_column(img) for _, _, img in iter_frames(s, "a")] == [1, 3]


def test_an_interrupt_before_the_first_frame_leaves_a_session_that_reads_back(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with SessionWriter(tmp_path / "s", fps=15.0, cameras={"a": (64, 48)}) as w:
            w.set_ground_truth(GroundTruth.from_placements([[100.0, 90.0]], np.zeros(5, int)))
            raise KeyboardInterrupt
    s = load_session(tmp_path / "s")
    assert (s.end_reason, s.camera_ids, s.n_frames) == ("interrupted", ("a",), 0)


# ---------------------------------------------------------------------------- bad sessions


def _edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = (path / "session.toml").read_text()
    assert old in text, old
    (path / "session.toml").write_text(text.replace(old, new, count))


def _cut_video(path: Path) -> None:
    data = (path / "cam06.avi").read_bytes()
    (path / "cam06.avi").write_bytes(data[: len(data) // 2])


def _extra_frame(path: Path) -> None:
    _edit(path, "n_frames = 12", "n_frames = 11")
    lines = (path / "cam01.timestamps.txt").read_text().splitlines()
    (path / "cam01.timestamps.txt").write_text("\n".join(lines[:11]) + "\n")


def _short_ground_truth(path: Path) -> None:
    text = (path / "session.toml").read_text()
    (path / "session.toml").write_text(text[: text.index("[ground_truth.noise]")])
    _edit(path, "frame_placement = [-1, -1,", "frame_placement = [-1,")


def _ts(path: Path, line: int, value: str) -> None:
    f = path / "cam01.timestamps.txt"
    lines = f.read_text().splitlines()
    lines[line] = value
    f.write_text("\n".join(lines) + "\n")


BAD = [
    ("missing video", lambda p: (p / "cam06.avi").unlink(), "cameras[1].video", "cam06.avi is missing"),
    ("truncated video", _cut_video, "cameras[1].video", "truncated"),
    ("empty video", lambda p: (p / "cam06.avi").write_bytes(b""), "cameras[1].video", "is empty"),
    ("not a video", lambda p: (p / "cam06.avi").write_bytes(b"hello world, not a RIFF"), "cameras[1].video",
     "not an AVI"),
    ("frame-count mismatch", _extra_frame, "cameras[0].video", "frame-count mismatch"),
    ("gt mismatch", _short_ground_truth, "cameras[0].n_frames", "ground truth has 11"),
    ("gt offsets mismatch", lambda p: _edit(p, "frame_placement = [-1, -1,", "frame_placement = [-1,"),
     "ground_truth.offsets.cam01", "must have shape [11], got [12]"),
    ("non-monotonic timestamp", lambda p: _ts(p, 5, "0.1"), "cameras[0].timestamps", "line 6: timestamp 0.100000 s "
     "is not after"),
    ("NaN timestamp", lambda p: _ts(p, 3, "nan"), "cameras[0].timestamps", "line 4: timestamp is nan"),
    ("garbage timestamp", lambda p: _ts(p, 2, "12:00"), "cameras[0].timestamps", "line 3: not a number"),
    ("too few timestamps", lambda p: (p / "cam01.timestamps.txt").write_text("0.1\n0.2\n"), "cameras[0].timestamps",
     "has 2 timestamps, n_frames = 12"),
    ("unknown top key", lambda p: _edit(p, "fps = 15.0", "fps = 15.0\nfsp = 3"), "fsp", "unknown key"),
    ("unknown camera key", lambda p: _edit(p, 'id = "cam06"', 'id = "cam06"\nexposure = 3'), "cameras[1].exposure",
     "unknown key"),
    ("unknown gt key", lambda p: _edit(p, "marker_height = 40.0", "marker_height = 40.0\nmarker = 1"),
     "ground_truth.marker", "unknown key"),
    ("newer format", lambda p: _edit(p, "format_version = 1", "format_version = 7"), "format_version",
     "upgrade camnet"),
    ("bad kind", lambda p: _edit(p, 'kind = "placements"', 'kind = "movie"'), "kind", "must be one of"),
    ("bad fps", lambda p: _edit(p, "fps = 15.0", "fps = -2.0"), "fps", "must be > 0"),
    ("camera not in scene", lambda p: _edit(p, 'id = "cam06"', 'id = "cam99"'), "cameras[1].id", "not in the scene"),
    ("duplicate camera", lambda p: _edit(p, 'id = "cam06"', 'id = "cam01"'), "cameras[1].id", "duplicate"),
    ("escaping path", lambda p: _edit(p, 'video = "cam06.avi"', 'video = "../cam06.avi"'), "cameras[1].video",
     "inside the session folder"),
    ("bad placement index", lambda p: _edit(p, "1, 1, 1, 1, 1]", "1, 1, 1, 1, 5]"), "ground_truth.frame_placement",
     "frame 11: placement 5"),
    ("bad occluder index", lambda p: _edit(p, "real_static_occluders = [0]", "real_static_occluders = [3]"),
     "ground_truth.real_static_occluders", "not an index"),
    ("invalid toml", lambda p: _edit(p, "fps = 15.0", "fps = = 15"), None, "invalid TOML"),
    ("no session.toml", lambda p: (p / "session.toml").unlink(), None, "no such file"),
]


@pytest.fixture(scope="module")
def good_session(tmp_path_factory):
    return write_session(tmp_path_factory.mktemp("good") / "s")


@pytest.mark.parametrize("name,damage,field,reason", BAD, ids=[b[0] for b in BAD])
def test_bad_sessions_give_one_line_errors(good_session, tmp_path, name, damage, field, reason):
    path = tmp_path / "s"
    shutil.copytree(good_session, path)
    damage(path)
    with pytest.raises(SessionError) as exc:
        load_session(path)
    err = exc.value
    assert isinstance(err, UserError)
    assert err.source == str(path / "session.toml")
    assert err.field == field
    assert reason in err.reason, str(err)
    assert "\n" not in str(err)


def test_bad_scene_in_a_session_names_the_scene_file(good_session, tmp_path):
    path = tmp_path / "s"
    shutil.copytree(good_session, path)
    text = (path / "scene.toml").read_text().replace('units = "inch"', 'units = "furlong"')
    (path / "scene.toml").write_text(text)
    with pytest.raises(UserError) as exc:
        load_session(path)
    assert exc.value.source == str(path / "scene.toml") and exc.value.field == "units"


def test_a_video_size_that_does_not_match_the_scene_intrinsics_is_refused(tmp_path):
    from dataclasses import replace

    from camnet.scene import Intrinsics

    scene = small_scene(2)
    scene = replace(scene, cameras=(replace(scene.cameras[0], intrinsics=Intrinsics.from_fov(640, 480, 0.8)),
                                    scene.cameras[1]))
    with SessionWriter(tmp_path / "s", fps=15.0, scene=scene) as w:
        w.add_camera("cam01", 64, 48)
        w.write("cam01", frame(0), 0.0)
    with pytest.raises(SessionError) as exc:
        load_session(tmp_path / "s")
    assert exc.value.field == "cameras[0].width" and "are for 640x480 images" in exc.value.reason


def test_the_check_command_prints_one_line_and_exits_2(good_session, tmp_path):
    ok = run_py("-m", "recordings.session", str(good_session))
    assert ok.returncode == 0, ok.stderr
    assert "placements session" in ok.stdout and "cam06: 12 frames 64x48" in ok.stdout
    path = tmp_path / "s"
    shutil.copytree(good_session, path)
    _cut_video(path)
    bad = run_py("-m", "recordings.session", str(path))
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
    assert bad.stderr.startswith(f"error: {path / 'session.toml'}: cameras[1].video: ")


def test_scan_avi_counts_whole_frames(tmp_path):
    w = MjpegAviWriter(tmp_path / "v.avi", 64, 48, 15.0)
    sizes = []
    for i in range(5):
        jpeg = w.encode(frame(i))
        sizes.append(len(jpeg))
        w.write_jpeg(jpeg)
    w.close()
    scan = scan_avi(tmp_path / "v.avi")
    assert (scan.width, scan.height, [n for _, n in scan.frames]) == (64, 48, sizes)
    data = (tmp_path / "v.avi").read_bytes()
    off, n = scan.frames[3]
    (tmp_path / "cut.avi").write_bytes(data[: off + n // 2])
    cut = scan_avi(tmp_path / "cut.avi")
    assert len(cut.frames) == 3 and cut.truncated_tail
    assert struct.unpack("<I", data[48:52])[0] == 5  # avih.dwTotalFrames
