"""Colour codings -> BGR against OpenCV on synthetic buffers, with the padding real frames carry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from labnode.firewire.binding import ByteOrder, ColorCoding
from labnode.firewire.convert import BAYER_CODES, bayer_pattern, to_bgr

H, W, PAD = 48, 64, 16  # PAD bytes of padding at the end of each line (stride > width * bytes per pixel)
RNG = np.random.default_rng(7)


def _padded(pixels: np.ndarray) -> np.ndarray:
    """(H, W*bpp) bytes -> (H, stride) with junk in the padding, as a DMA buffer may hold."""
    junk = RNG.integers(0, 256, (pixels.shape[0], PAD), dtype=np.uint8)
    return np.ascontiguousarray(np.hstack([pixels.reshape(pixels.shape[0], -1), junk]))


def test_yuv422_uyvy_and_yuyv():
    pairs = RNG.integers(0, 256, (H, W, 2), dtype=np.uint8)
    for order, code in ((ByteOrder.UYVY, cv2.COLOR_YUV2BGR_UYVY), (ByteOrder.YUYV, cv2.COLOR_YUV2BGR_YUYV)):
        out = to_bgr(_padded(pairs), W, ColorCoding.YUV422, byte_order=order)
        assert out.shape == (H, W, 3) and out.dtype == np.uint8
        assert np.array_equal(out, cv2.cvtColor(pairs, code))


def test_yuv422_keeps_the_green_marker_green():
    """The fake camera's marker, (0, 200, 0) encoded as IIDC full-range UYVY, stays in the node's HSV range."""
    y, u, v = 117, 62, 44  # JFIF YCbCr of RGB (0, 200, 0)
    uyvy = np.tile(np.array([u, y, v, y], np.uint8), (H, W // 2))
    hsv = cv2.cvtColor(to_bgr(uyvy, W, ColorCoding.YUV422), cv2.COLOR_BGR2HSV)
    h, s, val = hsv[H // 2, W // 2]
    assert 45 <= h <= 75 and s >= 100 and val >= 60


def test_rgb8_and_mono8():
    rgb = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
    assert np.array_equal(to_bgr(_padded(rgb), W, ColorCoding.RGB8), rgb[:, :, ::-1])
    mono = RNG.integers(0, 256, (H, W), dtype=np.uint8)
    out = to_bgr(_padded(mono), W, ColorCoding.MONO8)
    assert np.array_equal(out, cv2.cvtColor(mono, cv2.COLOR_GRAY2BGR))


def _mosaic(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """Sample an RGB image through a Bayer tile named as IIDC does (top-left 2x2, row by row)."""
    channel = {"R": 0, "G": 1, "B": 2}
    out = np.zeros(rgb.shape[:2], np.uint8)
    for k, colour in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = rgb[dy::2, dx::2, channel[colour]]
    return out


@pytest.mark.parametrize("pattern", list(BAYER_CODES))
def test_raw_bayer_each_tile(pattern):
    """A flat colour mosaicked with each tile comes back as that colour (not its mirror), and the
    result equals OpenCV's own demosaicing; RAW8 and MONO8 with a pattern are the same thing."""
    colour = np.array([200, 120, 40], np.uint8)  # R, G, B
    raw = _mosaic(np.broadcast_to(colour, (H, W, 3)).copy(), pattern)
    for coding in (ColorCoding.RAW8, ColorCoding.MONO8):
        out = to_bgr(_padded(raw), W, coding, bayer=pattern)
        assert np.array_equal(out, cv2.cvtColor(raw, BAYER_CODES[pattern]))
        assert np.abs(out[H // 2, W // 2].astype(int) - colour[::-1]).max() <= 2
        assert out[0, 0].any() and out[-1, -1].any()  # the border is not zeroed (libdc1394's debayer would)


def test_results_are_copies_not_views_of_the_buffer():
    for coding, bpp in ((ColorCoding.YUV422, 2), (ColorCoding.RGB8, 3), (ColorCoding.MONO8, 1)):
        raw = _padded(RNG.integers(0, 256, (H, W * bpp), dtype=np.uint8))
        out = to_bgr(raw, W, coding)
        assert not np.shares_memory(out, raw)
    raw = _padded(RNG.integers(0, 256, (H, W), dtype=np.uint8))
    assert not np.shares_memory(to_bgr(raw, W, ColorCoding.RAW8, bayer="RGGB"), raw)


def test_refusals():
    with pytest.raises(ValueError, match="bayer pattern"):
        to_bgr(np.zeros((H, W), np.uint8), W, ColorCoding.RAW8)
    with pytest.raises(ValueError, match="YUV411 is not supported"):
        to_bgr(np.zeros((H, W * 2), np.uint8), W, ColorCoding.YUV411)
    assert bayer_pattern(" rggb ") == "RGGB"
    with pytest.raises(ValueError, match="RGGB, GBRG, GRBG, BGGR"):
        bayer_pattern("RGBG")
