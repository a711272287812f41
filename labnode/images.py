"""Reading an image a user gives the node (a background of the empty scene) within a memory
budget: the decoded size is read from the file's header and an image that would not fit is
refused before anything is decoded (a 30 000 x 30 000 PNG of a few kB must not fill the RAM).

Headers of PNG, JPEG and BMP are parsed here (the formats OpenCV writes and cameras' tools
export); other formats are refused, because their decoded size cannot be known without decoding.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

MAX_IMAGE_PIXELS = 40_000_000
"""The largest image the node decodes: 40 Mpx (120 MB as 8-bit BGR), above any camera's frame."""


class ImageError(ValueError):
    """An image the node cannot use (unreadable, an unknown format, over the budget)."""


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    return None


def _bmp_size(head: bytes) -> tuple[int, int] | None:
    if head[:2] == b"BM" and len(head) >= 26:
        width, height = struct.unpack("<ii", head[18:26])
        return abs(width), abs(height)
    return None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Walk the JPEG markers to the first start-of-frame (its height and width)."""
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker in _JPEG_SOF and i + 9 <= len(data):
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        i += 2 + length
    return None


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) px from the file's header, without decoding; ImageError when unknown."""
    path = Path(path)
    try:
        data = path.read_bytes() if path.stat().st_size <= (1 << 16) else _read_head(path, 1 << 16)
    except OSError as exc:
        raise ImageError(f"cannot read ({exc.strerror})") from None
    for parse in (_png_size, _bmp_size, _jpeg_size):
        size = parse(data)
        if size is not None:
            return int(size[0]), int(size[1])
    if data[:2] == b"\xff\xd8":  # a JPEG whose frame header lies beyond the first 64 kB (large metadata)
        size = _jpeg_size(path.read_bytes())
        if size is not None:
            return int(size[0]), int(size[1])
    raise ImageError("is not a PNG, JPEG or BMP image (the formats whose size the node can check before decoding)")


def _read_head(path: Path, n: int) -> bytes:
    with path.open("rb") as f:
        return f.read(n)


def read_image(path: str | Path, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """The image as 8-bit BGR, refused (ImageError) before decoding when it exceeds `max_pixels`."""
    import cv2

    width, height = image_size(path)
    if width < 1 or height < 1:
        raise ImageError(f"header says {width}x{height} px")
    if width * height > max_pixels:
        raise ImageError(f"is {width}x{height} px, over the node's budget of {max_pixels / 1e6:g} Mpx "
                         f"({width * height * 3 / 1e6:.0f} MB decoded)")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ImageError("cannot be decoded")
    return image
