"""camnet.images: the sizes file headers declare, and the one decoding budget that refuses an image
bomb in one line before anything is decoded (its users: tests/labnode/test_blind_and_images.py,
tests/calibration/test_bad_input.py, tests/recordings/test_session_sweep.py)."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.errors import UserError
from camnet.images import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, budget_reason, check_image, check_video_frame, header_size


def _png(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk))


@settings(max_examples=30, deadline=None)
@given(w=st.integers(1, 300), h=st.integers(1, 300), ext=st.sampled_from([".png", ".jpg", ".bmp", ".tif", ".ppm"]))
def test_header_sizes_match_what_opencv_decodes(tmp_path_factory, w, h, ext):
    path = tmp_path_factory.mktemp("hdr") / f"img{ext}"
    assert cv2.imwrite(str(path), np.zeros((h, w, 3), np.uint8))
    assert header_size(path) == (w, h)


def test_the_budget_is_8192_squared_and_32768_a_side():
    assert MAX_IMAGE_PIXELS == 8192 * 8192 and MAX_IMAGE_SIDE == 32768
    assert budget_reason(8192, 8192) is None and budget_reason(8688, 5792) is None  # a 50 Mpx sensor's frame
    assert "67 Mpx" in budget_reason(8193, 8192) and "32768 px a side" in budget_reason(32769, 16)


def test_an_image_bomb_is_refused_in_one_line_before_decoding(tmp_path):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png(60_000, 60_000) + b"\0" * 64)  # 10 GB decoded, 100 bytes on disk
    with pytest.raises(UserError) as err:
        check_image(bomb, field="background")
    assert str(err.value) == (f"{bomb}: background: declares 60000x60000 pixels (3600 Mpx) is over the decoding "
                              "budget of 67 Mpx and 32768 px a side; not decoded")
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 24)
    with pytest.raises(UserError, match="not a readable image"):
        check_image(broken)
    with pytest.raises(UserError, match="cannot read"):
        check_image(tmp_path / "missing.png")
    gif = tmp_path / "x.gif"
    gif.write_bytes(b"GIF89a" + b"\0" * 26)
    assert check_image(gif) is None  # a format whose header is not read here: the caller decides
    with pytest.raises(UserError, match="its frames are 40000x40000 pixels"):
        check_video_frame(tmp_path / "v.avi", 40_000, 40_000)
