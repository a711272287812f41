"""Frame sources: recorded video, Aravis's fake camera, failures and recovery, camera discovery."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from labnode import synthetic as S
from labnode.sources import (
    FileSource,
    ResilientSource,
    SourceError,
    SourceSettingsError,
    check_source_uri,
    list_cameras,
    open_source,
    resolve_v4l2_device,
    split_uri,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> tuple[Path, np.ndarray]:
    path = tmp_path_factory.mktemp("video") / "synthetic.avi"
    cols = S.write_video(path, n_frames=30, fps=30.0, empty_frames=5)
    return path, cols


def test_file_source_reads_every_frame_then_ends(video):
    path, cols = video
    with open_source(f"file:{path}", pace=False) as src:
        assert src.size == (640, 480) and src.fps == pytest.approx(30.0)
        frames = []
        while (f := src.read()) is not None:
            frames.append(f)
    assert [f.index for f in frames] == list(range(30))
    assert all(f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8 for f in frames)
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 60


def test_file_source_loops_and_options_from_the_uri(video):
    path, _ = video
    with open_source(f"file:{path}?loop=true&pace=false") as src:
        indices = [src.read().index for _ in range(65)]
    assert indices[:31] == list(range(30)) + [0]
    assert indices[-5:] == [0, 1, 2, 3, 4]


def test_file_source_paces_at_the_recorded_rate(video):
    path, _ = video
    with open_source(f"file:{path}", pace=True, fps=100.0) as src:
        t0 = time.monotonic()
        for _ in range(11):
            src.read()
        elapsed = time.monotonic() - t0
    assert elapsed >= 0.095  # 10 frame intervals of 10 ms at least (pacing never runs early)


def test_uri_parsing_and_option_checks(video):
    assert split_uri("file:/a/b.mp4?loop=1") == ("file", "/a/b.mp4", {"loop": "1"})
    assert split_uri("v4l2:serial=AB12") == ("v4l2", "serial=AB12", {})
    assert split_uri("aravis:Fake_1") == ("aravis", "Fake_1", {})
    for bad in ("rtsp://cam", "/dev/video0", "file:"):
        with pytest.raises(ValueError):
            open_source(bad)
    with pytest.raises(ValueError, match="unknown option"):
        open_source(f"file:{video[0]}", speed=2)
    with pytest.raises(ValueError, match="boolean"):
        check_source_uri(f"file:{video[0]}?loop=perhaps")
    check_source_uri("aravis:Fake_1", fps=15, pixel_format="Mono8")
    with pytest.raises(ValueError, match="4 characters"):  # caught by a config check, not at open
        check_source_uri("v4l2:/dev/video0?fourcc=MJ")


def test_missing_or_unreadable_file_is_a_source_error(tmp_path):
    with pytest.raises(SourceError, match="no such"):
        open_source(f"file:{tmp_path / 'nope.mp4'}")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(SourceError):
        src = open_source(f"file:{junk}")
        src.read()


def test_truncated_file_fails_mid_stream(video, tmp_path):
    path, _ = video
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data)
    src = FileSource(cut, pace=False)
    for _ in range(5):
        assert src.read() is not None
    cut.write_bytes(data[: len(data) // 3])  # truncated in place while open: the disk filled up, a copy died
    with pytest.raises(SourceError):
        for _ in range(40):
            if src.read() is None:
                pytest.fail("a truncated file must not look like a clean end of stream")
    src.close()


def test_resilient_source_survives_a_dying_file_and_recovers(video, tmp_path):
    """The file disappears, then comes back: failures are counted, reads resume, nothing raises."""
    path, _ = video
    live = tmp_path / "live.avi"
    shutil.copy(path, live)
    states: list[str] = []
    src = ResilientSource(lambda: FileSource(live, pace=False, loop=True), name="cam", backoff_s=0.01,
                          backoff_max_s=0.05, on_state=lambda s, st: states.append(s))
    assert src.read().index == 0
    live.unlink()  # removed mid-stream: the open file plays to its end, then the rewind fails
    restored = threading.Timer(0.3, lambda: shutil.copy(path, live))
    restored.start()
    frames = [src.read() for _ in range(80)]
    restored.join()
    src.close()
    assert all(f is not None for f in frames)
    assert src.status.failures >= 1 and src.status.reopens >= 1
    assert "failed" in states and states[-1] == "running"
    assert src.status.last_error


def test_resilient_source_stop_interrupts_back_off(tmp_path):
    src = ResilientSource(lambda: FileSource(tmp_path / "never.mp4"), backoff_s=5.0)
    threading.Timer(0.2, src.stop).start()
    t0 = time.monotonic()
    assert src.read() is None
    assert time.monotonic() - t0 < 3.0
    assert src.status.state == "stopped" and src.status.failures == 1


def test_resilient_source_reports_a_clean_end(video):
    src = ResilientSource(lambda: FileSource(video[0], pace=False))
    n = 0
    while src.read() is not None:
        n += 1
    assert n == 30 and src.status.state == "ended" and src.status.failures == 0


def test_resilient_source_gives_up_on_a_refused_setting_and_retries_anything_else(video):
    """A PermanentError (a bad option) is raised at once; any other failure to open, a ValueError
    from a driver included, is retried until the source opens."""
    opened = []

    def bad_option():
        opened.append("bad")
        return open_source(f"file:{video[0]}", speed=2)

    with pytest.raises(SourceSettingsError, match="unknown option"):
        ResilientSource(bad_option, backoff_s=0.01).read()
    assert opened == ["bad"]  # tried once, never again

    attempts = iter([ValueError("a driver's own ValueError"), None])

    def flaky():
        if (failure := next(attempts)) is not None:
            raise failure
        return FileSource(video[0], pace=False)

    src = ResilientSource(flaky, backoff_s=0.01)
    assert src.read() is not None and src.status.failures == 1
    src.close()


# --------------------------------------------------------------------------- Aravis


@pytest.mark.slow  # streams Aravis's fake camera in real time
def test_aravis_fake_camera_frames(aravis):
    with open_source("aravis:Fake_1", width=320, height=240, fps=50.0) as src:
        assert src.size == (320, 240)
        frames = [src.read() for _ in range(5)]
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert all(f.image.shape == (240, 320, 3) and f.image.dtype == np.uint8 for f in frames)
    assert all(abs(f.timestamp - time.time()) < 5 for f in frames)
    assert not np.array_equal(frames[0].image, frames[-1].image)  # the fake pattern moves


@pytest.mark.slow  # streams Aravis's fake camera in real time
def test_aravis_mono_and_bayer_formats_become_bgr(aravis):
    for fmt in ("Mono8", "BayerRG8"):
        with open_source(f"aravis:Fake_1?pixel_format={fmt}", width=64, height=48) as src:
            assert src.read().image.shape == (48, 64, 3)


@pytest.mark.slow  # Aravis's device scan
def test_aravis_unknown_device_is_a_source_error(aravis):
    with pytest.raises(SourceError):
        open_source("aravis:NoSuchCamera_42")


# --------------------------------------------------------------------------- discovery


def _fake_sysfs(root: Path) -> None:
    """A sysfs tree as the kernel lays it out for one UVC webcam (capture + metadata nodes)."""
    usb = root / "devices" / "pci0000:00" / "0000:00:14.0" / "usb1" / "1-2"
    (usb / "1-2:1.0" / "video4linux" / "video0").mkdir(parents=True)
    (usb / "1-2:1.0" / "video4linux" / "video1").mkdir(parents=True)
    for name, value in dict(idVendor="046d", idProduct="0825", manufacturer="Logitech", product="C270 HD WEBCAM",
                            serial="A1B2C3D4", busnum="1", devnum="4").items():
        (usb / name).write_text(value + "\n")
    v4l = root / "class" / "video4linux"
    v4l.mkdir(parents=True)
    for node, index in (("video0", "0"), ("video1", "1")):
        d = v4l / node
        d.mkdir()
        (d / "index").write_text(index + "\n")
        (d / "name").write_text("C270 HD WEBCAM\n")
        os.symlink(usb / "1-2:1.0", d / "device")


def test_list_cameras_from_sysfs(tmp_path):
    _fake_sysfs(tmp_path)
    cams = list_cameras(tmp_path, use_pyusb=False)
    assert len(cams) == 1
    c = cams[0]
    assert (c.vendor_id, c.product_id, c.serial, c.bus_path) == ("046d", "0825", "A1B2C3D4", "1-2")
    assert c.video_nodes == ("/dev/video0",)  # the metadata node is not a camera
    assert c.uri == "v4l2:serial=A1B2C3D4"
    assert resolve_v4l2_device("serial=A1B2C3D4", tmp_path) == "/dev/video0"
    with pytest.raises(SourceError, match="serial"):
        resolve_v4l2_device("serial=NOPE", tmp_path)


def test_list_cameras_cli_on_this_machine(tmp_path):
    """No camera here: the command says so plainly and exits 0 (with --json too). Run from outside
    the repository, as an installed command is."""
    run = subprocess.run([sys.executable, "-m", "labnode", "list-cameras", "--aravis", "--fake"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert run.returncode == 0, run.stderr
    if not Path("/sys/class/video4linux").is_dir():
        assert "no USB video devices found" in run.stdout
    js = subprocess.run([sys.executable, "-m", "labnode", "list-cameras", "--json"], capture_output=True, text=True,
                        cwd=tmp_path, timeout=60)
    assert js.returncode == 0
    import json

    assert set(json.loads(js.stdout)) == {"usb", "aravis"}


def test_v4l2_missing_device_is_a_source_error():
    with pytest.raises(SourceError):
        open_source("v4l2:/dev/video99")


@pytest.mark.parametrize("required, expected_rc, words", [("1", 1, ("error", "failed")), ("0", 0, ("skipped",))])
def test_aravis_gate_fails_in_ci_and_skips_elsewhere(required, expected_rc, words):
    """With gi unavailable, CAMNET_REQUIRE_ARAVIS=1 (CI) turns the GenICam tests into failures."""
    code = ("import sys; sys.modules['gi'] = None; import pytest; "
            "sys.exit(pytest.main(['-q', '-p', 'no:cacheprovider', "
            "'tests/labnode/test_sources.py::test_aravis_fake_camera_frames']))")
    env = dict(os.environ, CAMNET_REQUIRE_ARAVIS=required)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    assert run.returncode == expected_rc, run.stdout[-2000:]
    last = run.stdout.splitlines()[-1]
    assert any(w in last for w in words) and "passed" not in last


@pytest.mark.slow  # streams Aravis's fake camera in real time
def test_aravis_serves_the_newest_frame_when_processing_lags(aravis):
    """After a stall longer than the buffer pool, read() skips the queued frames (the camera's
    frame counter jumps) and the following read is fresh again."""
    with open_source("aravis:Fake_1", width=64, height=48, fps=100.0, n_buffers=4) as src:
        first = src.read()
        time.sleep(0.3)  # ~30 frames' worth of "processing"
        stale = src.read()
        assert src.skipped >= 2
        fresh = src.read()
    assert abs(time.time() - fresh.timestamp) < 0.5  # generous: only "not a frame from the queue"
    assert fresh.timestamp - first.timestamp >= 0.25
    assert stale.timestamp > first.timestamp
