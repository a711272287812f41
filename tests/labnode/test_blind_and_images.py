"""A camera that cannot see says so (Measurement.blind, the health line), an image over the
memory budget is refused before decoding, and Aravis frames carry the buffer's capture time."""

from __future__ import annotations

import struct
import time
import zlib

import cv2
import numpy as np
import pytest

from camnet import protocol as P
from labnode.blind import BlindDetector
from labnode.images import ImageError, image_size, read_image
from tests.labnode.helpers import alive_cameras, get_one
from tests.support.net import endpoint, free_port
from tests.support.wait import wait_until


def _capped_video(path, n: int = 150) -> None:
    """A lens cap: n black frames with sensor noise of a grey level or so."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    rng = np.random.default_rng(1)
    for _ in range(n):
        w.write(rng.integers(0, 3, (240, 320, 3), dtype=np.uint8))
    w.release()


def test_a_capped_camera_is_blind_in_its_measurements_and_its_health_line(tmp_path, start_node):
    video = tmp_path / "cap.avi"
    _capped_video(video)
    port = free_port()
    node = start_node("run", "--camera", "c1", "--source", f"file:{video}", "--loop", "--room", "cap",
                      "--listen", endpoint(port), "--report-every", "1")
    import zenoh

    from camnet.network import zenoh_config

    with zenoh.open(zenoh_config(connect=[endpoint(port)])) as s:
        wait_until(lambda: "c1" in alive_cameras(s, "cap"), timeout=30, what="node up")
        first = P.Measurement.from_bytes(wait_until(lambda: get_one(s, P.query_key("cap", "c1"))[0]))
        assert not first.blind  # a single dark frame is not blindness
        blind = wait_until(lambda: (m := get_one(s, P.query_key("cap", "c1"))[0]) and P.Measurement.from_bytes(m).blind,
                         timeout=30, what="blind = true after 2 s of dark frames")
        assert blind
    wait_until(lambda: "BLIND (flat or dark frames)" in node.log(), timeout=15, what="the health line")
    assert "camera c1: BLIND: its frames have stayed flat or dark" in node.log()


def test_the_blind_detector_needs_seconds_of_blank_frames_and_clears_at_once():
    d = BlindDetector(after_s=2.0)
    dark = np.zeros((10, 20, 3), np.uint8)
    scene = np.random.default_rng(0).integers(0, 255, (10, 20, 3), dtype=np.uint8)
    assert not d.update(dark, 100.0) and not d.update(dark, 101.9)
    assert d.update(dark, 102.0)
    assert not d.update(scene, 102.1)
    assert not d.update(dark, 102.2)  # the clock starts again


def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk))


def test_an_image_over_the_budget_is_refused_before_decoding(tmp_path):
    """The node's background image within camnet.images' one budget (tests/camnet/test_images.py)."""
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_header(30_000, 30_000) + b"\0" * 100)  # 2.7 GB decoded, 130 bytes on disk
    with pytest.raises(ImageError, match="declares 30000x30000 pixels .* over the decoding budget of 67 Mpx"):
        read_image(bomb)
    for ext in ("png", "jpg", "bmp", "tiff"):
        path = tmp_path / f"ok.{ext}"
        cv2.imwrite(str(path), np.zeros((48, 64, 3), np.uint8))
        assert image_size(path) == (64, 48)
        assert read_image(path).shape == (48, 64, 3)
    gif = tmp_path / "x.gif"  # a format whose size camnet.images does not read: never decoded
    gif.write_bytes(b"GIF89a" + struct.pack("<HH", 30_000, 30_000) + b"\0" * 20)
    with pytest.raises(ImageError, match="not a PNG, JPEG, BMP, TIFF or PNM image"):
        read_image(gif)


def test_a_background_over_the_budget_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    from tests.labnode.helpers import REPO

    (tmp_path / "bomb.png").write_bytes(_png_header(30_000, 30_000))
    cfg = tmp_path / "node.toml"
    cfg.write_text(f'listen = ["{endpoint(free_port())}"]\n[[camera]]\nid = "c1"\nsource = "file:x.avi"\n'
                   'background = "bomb.png"\n')
    run = subprocess.run([sys.executable, "-m", "labnode", "run", "--config", str(cfg)], capture_output=True,
                         text=True, cwd=REPO, timeout=60)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "bomb.png declares 30000x30000 pixels (900 Mpx) is over the decoding budget" in lines[0]


@pytest.mark.slow  # streams Aravis's fake camera in real time
def test_aravis_frames_carry_the_buffer_capture_time(aravis):
    """Aravis's fake camera gives system timestamps in ns on the time.time() clock: the frame's
    timestamp is its capture, before the frame is returned (not the decode time after it)."""
    from labnode.sources import AravisSource

    with AravisSource("Fake_1", fps=30.0) as src:
        for _ in range(5):
            frame = src.read()
            returned = time.time()
            assert returned - 1.0 < frame.timestamp <= returned
