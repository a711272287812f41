"""IIDC colour codings -> the node's BGR uint8 (H, W, 3), with OpenCV.

OpenCV rather than libdc1394's own ``dc1394_debayer_frames``: that one zeroes a border of the
image (its methods end with ``ClearBorders``), which background subtraction would see as a
fixed dark frame. Every function here returns a new array, so the
caller may hand the DMA buffer back to the driver as soon as it returns.
"""

from __future__ import annotations

import cv2
import numpy as np

from labnode.firewire.binding import ByteOrder, ColorCoding, ColorFilter

# The Bayer tile as IIDC names it (top-left 2x2 block, row by row) -> OpenCV's code.
BAYER_CODES = {
    "RGGB": cv2.COLOR_BayerRGGB2BGR,
    "GBRG": cv2.COLOR_BayerGBRG2BGR,
    "GRBG": cv2.COLOR_BayerGRBG2BGR,
    "BGGR": cv2.COLOR_BayerBGGR2BGR,
}
FILTER_NAMES = {ColorFilter.RGGB: "RGGB", ColorFilter.GBRG: "GBRG", ColorFilter.GRBG: "GRBG",
                ColorFilter.BGGR: "BGGR"}
BYTES_PER_PIXEL = {ColorCoding.MONO8: 1, ColorCoding.RAW8: 1, ColorCoding.YUV422: 2, ColorCoding.RGB8: 3}
SUPPORTED = tuple(BYTES_PER_PIXEL)  # 8-bit codings; YUV411/444 and the 16-bit ones are refused at open


def bayer_pattern(value: object) -> str:
    """A Bayer tile name (RGGB, GBRG, GRBG, BGGR), case-insensitive; checked with the options."""
    text = str(value).strip().upper()
    if text not in BAYER_CODES:
        raise ValueError(f"bayer pattern {value!r} must be one of {', '.join(BAYER_CODES)}")
    return text


def to_bgr(raw: np.ndarray, width: int, coding: int, *, byte_order: int = ByteOrder.UYVY,
           bayer: str | None = None) -> np.ndarray:
    """One frame -> BGR uint8 (H, W, 3), a new array.

    ``raw`` is the frame as (H, stride) bytes, padding included; ``width`` in pixels. ``bayer``
    (a tile name) demosaics RAW8 frames, and MONO8 ones too: many IIDC colour cameras send their
    raw sensor data in the MONO8 modes.
    """
    if coding == ColorCoding.YUV422:
        pairs = raw[:, : width * 2].reshape(raw.shape[0], width, 2)
        code = cv2.COLOR_YUV2BGR_YUYV if byte_order == ByteOrder.YUYV else cv2.COLOR_YUV2BGR_UYVY
        return cv2.cvtColor(pairs, code)
    if coding == ColorCoding.RGB8:
        return cv2.cvtColor(raw[:, : width * 3].reshape(raw.shape[0], width, 3), cv2.COLOR_RGB2BGR)
    if coding in (ColorCoding.MONO8, ColorCoding.RAW8):
        plane = raw[:, :width]
        if bayer is not None:
            return cv2.cvtColor(np.ascontiguousarray(plane), BAYER_CODES[bayer])
        if coding == ColorCoding.RAW8:
            raise ValueError("RAW8 frames need a bayer pattern (the camera reports none: give bayer=RGGB, ...)")
        return cv2.cvtColor(plane, cv2.COLOR_GRAY2BGR)
    name = ColorCoding(coding).name if coding in ColorCoding._value2member_map_ else str(coding)
    raise ValueError(f"colour coding {name} is not supported (use YUV422, RGB8, MONO8 or RAW8)")
