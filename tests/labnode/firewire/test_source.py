"""The dc1394: source end to end through the ctypes binding, against the fake libdc1394 in C."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from labnode.firewire import BUSES, Dc1394ConfigError, Dc1394Source
from labnode.firewire.source import parse_target
from labnode.scanline import CameraProcessor
from labnode.sources import ResilientSource, SourceError, check_source_uri, open_source, split_uri

from tests.labnode.firewire.conftest import FAKE_GUID

URI = f"dc1394:guid=0x{FAKE_GUID:016x}"
MANUAL, AUTO = 736, 737


def test_frames_carry_the_bus_timestamp_not_the_dequeue_time(fake):
    fake.set(lag_us=250_000)  # the fake's bus clock runs 0.25 s behind the host's
    with open_source(URI, fps=30) as src:
        assert (src.size, src.fps, src.bandwidth_units) == ((640, 480), 30.0, 2572)
        frames = []
        for _ in range(5):
            frames.append(src.read())
            assert frames[-1].timestamp == fake.get("last_timestamp_us") / 1e6
            assert 0.2 < time.time() - frames[-1].timestamp < 1.5
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert all(f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8 for f in frames)
    steps = np.diff([round(f.timestamp * 1e6) for f in frames])
    assert np.all(steps % 33_333 == 0) and np.all(steps > 0)  # whole frame periods on the bus clock


def test_transmission_is_switched_off_at_open_and_at_close(fake):
    fake.set(transmission0=1)  # a crashed earlier run left the camera streaming
    with open_source(URI) as src:
        assert fake.get("mode_while_streaming") == 0  # off before mode, rate and roi were set
        assert fake.get("transmission0") == 1 and fake.get("captures") == 1
        src.read()
    assert fake.get("transmission0") == 0 and fake.get("open_handles") == 0


def test_each_frame_is_copied_out_before_its_buffer_goes_back(fake):
    fake.set(poison=1)  # enqueue overwrites the buffer: a view into it would read 0x5A everywhere
    with open_source(URI, mode="640x480_RGB8", n_buffers=2) as src:
        frames = [src.read() for _ in range(4)]
        assert fake.get("enqueues") == fake.get("served") >= 4
    for f in frames:
        row = f.image[10]
        assert row[0, 0] == 60 and row[-1, 0] >= 150 and not (f.image == 0x5A).all()


def test_a_stalled_camera_never_blocks_read(fake):
    fake.set(stall=1)  # transmission on, but no frame ever comes: the fd never becomes readable
    with open_source(URI, timeout_s=0.3) as src:
        t0 = time.monotonic()
        with pytest.raises(SourceError, match=r"no frame for 0\.3 s"):
            src.read()
        assert time.monotonic() - t0 < 0.6


def test_a_failed_dequeue_is_a_source_failure_that_the_wrapper_recovers_from(fake):
    fake.set(fail_dequeue_at=3)
    src = ResilientSource(lambda: open_source(URI, fps=30), backoff_s=0.05)
    try:
        frames = [src.read() for _ in range(4)]
    finally:
        src.close()
    assert all(f is not None for f in frames)
    assert src.status.failures == 1 and src.status.reopens == 1
    assert "dequeue: Generic failure" in src.status.last_error


def test_an_unplugged_camera_is_retried_until_it_is_back(fake):
    """A camera that was open and vanishes (unplugged, bus reset) is a SourceError each time, never
    a set-up error: the wrapper keeps trying and picks it up again."""
    fake.set(drop_after=3, drop_ms=600)
    src = ResilientSource(lambda: open_source(URI, fps=30, timeout_s=0.5), backoff_s=0.1, backoff_max_s=0.2)
    try:
        for _ in range(3):
            src.read()
        with pytest.raises(SourceError) as gone:
            open_source(URI)  # during the outage
        assert not isinstance(gone.value, ValueError) and "no FireWire bus" in str(gone.value)
        t0 = time.monotonic()
        after = src.read()
    finally:
        src.close()
    assert after is not None and after.index == 0 and time.monotonic() - t0 >= 0.3
    assert src.status.failures >= 2 and src.status.reopens >= 1 and BUSES.used("0") == 0


def test_two_30fps_cameras_do_not_fit_one_bus(fake):
    fake.set(cameras=2)
    second = f"dc1394:guid=0x{FAKE_GUID + 1:016x}"
    with open_source(URI, fps=30):
        with pytest.raises(Dc1394ConfigError) as refused:
            open_source(second, fps=30)
        msg = str(refused.value)
        assert isinstance(refused.value, ValueError) and "\n" not in msg
        assert "needs 2572 units (640x480_YUV422 at 30 fps, S400)" in msg and "5144 > 4915" in msg
        assert "15 fps needs 1292" in msg and msg.startswith(second)
        # Claimed to be on another card, it passes the node's own check; the fake's single bus then
        # refuses it at capture setup (its isochronous resource manager), with libdc1394's words.
        with pytest.raises(Dc1394ConfigError, match="Could not allocate bandwidth: the bus has fewer than 2572"):
            open_source(second, fps=30, bus="1")
        assert BUSES.used("0") == 2572 and BUSES.used("1") == 0
    with open_source(URI, fps=15), open_source(second, fps=15):  # the paper's set-up: two per PC
        assert BUSES.used("0") == 2584
    assert BUSES.used("0") == 0


def test_a_bus_without_room_at_capture_setup(fake):
    fake.set(irm_used=4000)  # another process holds most of the bus
    with pytest.raises(Dc1394ConfigError, match="Could not allocate bandwidth: the bus has fewer than 1292 units"):
        open_source(URI)
    assert BUSES.used("0") == 0 and fake.get("open_handles") == 0


def test_zero_cameras_names_both_causes(fake):
    fake.set(cameras=0)
    with pytest.raises(Dc1394ConfigError) as exc:
        open_source(URI)
    msg = str(exc.value)
    assert f"no camera with GUID 0x{FAKE_GUID:016x}" in msg and "no FireWire bus" in msg
    assert "/dev/fw*" in msg and "group video" in msg and "udev rule" in msg and "\n" not in msg
    with pytest.raises(Dc1394ConfigError, match="among the 1 found .0x00b09d01004b3c2a."):
        fake.set(cameras=1)
        open_source("dc1394:guid=0x1")
    fake.set(no_context=1)
    with pytest.raises(Dc1394ConfigError, match="libdc1394 cannot start"):
        open_source("dc1394:")


def test_first_camera_and_modes_through_the_scanline(fake):
    """Every colour coding the fake serves reaches the scan-line as BGR; in colour the marker is
    found at the column the fake drew it (frame number from the fake, so skipped frames do not matter)."""
    for mode, opts in (("640x480_YUV422", {}), ("640x480_RGB8", {}), ("FORMAT7_0", {"coding": "RAW8"}),
                       ("FORMAT7_0", {"coding": "MONO8", "bayer": "RGGB"})):
        proc = CameraProcessor()
        with open_source(f"dc1394:?mode={mode}", **opts) as src:
            assert src.uri == "dc1394:" and src.camera.guid == FAKE_GUID
            for _ in range(4):
                frame = src.read()
                result = proc.process(frame.image, frame.index, frame.timestamp)
                expected = fake.target_center(fake.get("last_frame"))
                if opts.get("coding") != "MONO8":
                    assert result.seen and abs(result.center_col - expected) <= 1.0, (mode, opts)
    with open_source(URI, mode="640x480_MONO8") as src:
        img = src.read().image
        assert (img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all()


def test_format7_roi_and_packet_size(fake):
    with open_source(URI, mode="FORMAT7_0", roi="8,8,320,240", packet_size=1024, coding="MONO8") as src:
        assert src.size == (320, 240) and src.fps == pytest.approx(8000 / 75)
        assert src.bandwidth_units == (1024 // 4 + 3) * 4
        assert src.read().image.shape == (240, 320, 3)
    with pytest.raises(Dc1394ConfigError, match="Invalid argument value"):
        open_source(URI, mode="FORMAT7_0", roi="0,0,700,480")
    with pytest.raises(ValueError, match="packet_size, not fps"):
        open_source(URI, mode="FORMAT7_0", fps=30)
    with pytest.raises(ValueError, match="for Format7 modes"):
        open_source(URI, roi="0,0,64,64")


def test_features_manual_values_and_auto_locked_after_settling(fake):
    with open_source(URI, shutter=800, gain=100, white_balance="500,600", settle_frames=3) as src:
        assert (fake.get("value:shutter"), fake.get("mode:shutter")) == (800, MANUAL)
        assert (fake.get("value:gain"), fake.get("mode:gain")) == (100, MANUAL)
        assert (fake.get("value:wb_ub"), fake.get("value:wb_vr"), fake.get("mode:white_balance")) == (500, 600, MANUAL)
        src.read(), src.read()
        assert fake.get("mode:exposure") == AUTO  # still settling
        src.read()
        assert fake.get("mode:exposure") == MANUAL and fake.get("mode:brightness") == MANUAL
    with pytest.raises(Dc1394ConfigError, match=r"shutter=5000 is outside fake IIDC camera's range 1\.\.4095"):
        open_source(URI, shutter=5000)
    fake.reset()  # registers back to auto: a camera keeps its settings across opens, as a real one does
    with open_source(URI, lock=False) as src:
        for _ in range(3):
            src.read()
    assert fake.get("mode:exposure") == AUTO


def test_serves_the_newest_frame_and_drops_corrupt_ones(fake):
    with open_source(URI, fps=30, n_buffers=4) as src:
        first = src.read()
        time.sleep(0.3)  # ~9 frames arrive; the ring holds 4
        late = src.read()
        assert src.skipped >= 2 and late.timestamp - first.timestamp >= 0.25
    fake.set(corrupt_every=2)
    with open_source(URI, fps=30) as src:
        for _ in range(3):
            src.read()
        assert src.dropped >= 2


def test_iso_800_switches_to_1394b(fake):
    with open_source(URI, iso=800, fps=30) as src:
        assert src.bandwidth_units == (640 + 3) * 2  # S800: half the S400 cost
        src.read()


def test_uri_and_option_checks():
    assert split_uri("dc1394:guid=0x00b09d01004b3c2a?fps=30") == ("dc1394", "guid=0x00b09d01004b3c2a", {"fps": "30"})
    assert parse_target("") == (None, -1) and parse_target("guid=0x1,unit=2") == (1, 2)
    check_source_uri("dc1394:guid=0x00b09d01004b3c2a?mode=640x480_mono8&fps=30&iso=400&bayer=rggb&n_buffers=4")
    check_source_uri("dc1394:", mode="FORMAT7_0", roi=[0, 0, 320, 240], white_balance=[500, 600], bus="1")
    for bad, words in ((dict(fps=25), "not an IIDC rate"), (dict(mode="640x480_YUV411"), "is not one of"),
                       (dict(iso=500), "iso"), (dict(bayer="RGBG"), "bayer"), (dict(roi="1,2,3"), "roi"),
                       (dict(colour="x"), "unknown option")):
        with pytest.raises(ValueError, match=words):
            check_source_uri("dc1394:", **bad)
    with pytest.raises(ValueError, match="dc1394:guid=0x"):
        Dc1394Source("serial=123")
    with pytest.raises(ValueError, match="dc1394:guid=0xGUID"):
        split_uri("firewire:0")


def test_importing_labnode_does_not_load_libdc1394():
    code = ("import labnode.sources, labnode.node, labnode.cli, labnode.firewire, sys\n"
            "maps = open('/proc/self/maps').read()\n"
            "print('dc1394' in maps, 'labnode.firewire.source' in sys.modules)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.stdout.split() == ["False", "True"], run.stderr
    code = "import labnode.sources, sys; print('labnode.firewire' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.stdout.strip() == "False", run.stderr
