"""The one decoding budget for images and video frames, and the file-header check that applies it
before anything is decoded (standard library only: the callers decode, with OpenCV).

A 10 kB PNG or JPEG may declare 60 000 x 60 000 pixels (10 GB once decoded): OpenCV would try to
allocate it, or refuse with a message naming no file. `header_size` reads the width and height a
file declares (JPEG SOF, PNG IHDR, BMP, TIFF, PPM/PGM) without decoding it, `budget_reason` says why
a size is over `MAX_IMAGE_PIXELS` / `MAX_IMAGE_SIDE`, and `check_image` refuses such a file in one
line naming it. Videos are checked the same way from their container's properties
(`check_video_frame`). Used by the session reader and synth (recordings), calibration's views and
the node's background image (labnode.images).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from camnet.errors import UserError

MAX_IMAGE_PIXELS = 1 << 26
"""The decoding budget: 67 108 864 pixels per image or video frame (8192 x 8192; 192 MiB as 8-bit
BGR). The largest machine-vision sensors are about 50 Mpx (a lab camera is rarely over 12 Mpx), and
a node's background image has its camera's size, so the one budget must hold a 50 Mpx frame: the
node's former 40 Mpx would have refused the background of a camera whose recordings pass here."""
MAX_IMAGE_SIDE = 1 << 15
"""Pixels along one side (32 768): JPEG's own limit is 65 535, OpenCV's array limit 2^31 bytes."""

_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def header_size(path: str | os.PathLike) -> tuple[int, int] | None:
    """(width, height) in pixels as the file's header declares them; None for a format not known
    here. Raises ValueError when the header of a known format is broken; OSError when unreadable."""
    with open(path, "rb") as f:
        head = f.read(32)
        f.seek(0)
        if head.startswith(b"\x89PNG\r\n\x1a\n"):
            if head[12:16] != b"IHDR":
                raise ValueError("PNG without an IHDR header")
            return struct.unpack(">II", head[16:24])
        if head.startswith(b"\xff\xd8"):
            return _jpeg_size(f)
        if head.startswith(b"BM") and len(head) >= 26:
            w, h = struct.unpack("<ii", head[18:26])
            return abs(w), abs(h)
        if head[:4] in (b"II*\0", b"MM\0*"):
            return _tiff_size(f, "<" if head[:2] == b"II" else ">")
        if head[:2] in (b"P5", b"P6", b"P2", b"P3"):
            fields = head[2:].split()
            if len(fields) >= 2 and fields[0].isdigit() and fields[1].isdigit():
                return int(fields[0]), int(fields[1])
            raise ValueError("PNM header without a size")
    return None


def _jpeg_size(f) -> tuple[int, int]:
    """Walk the JPEG markers to the first start-of-frame (SOFn) segment."""
    f.seek(2)
    while True:
        byte = f.read(1)
        while byte and byte != b"\xff":
            byte = f.read(1)
        while byte == b"\xff":
            byte = f.read(1)
        if not byte:
            raise ValueError("JPEG without a start-of-frame header")
        marker = byte[0]
        if marker in (0x01, *range(0xD0, 0xD9)):
            continue  # markers without a length
        seg = f.read(2)
        if len(seg) < 2:
            raise ValueError("JPEG header cut short")
        length = struct.unpack(">H", seg)[0]
        if marker in _JPEG_SOF:
            data = f.read(5)
            if len(data) < 5:
                raise ValueError("JPEG header cut short")
            h, w = struct.unpack(">HH", data[1:5])
            return w, h
        f.seek(length - 2, os.SEEK_CUR)


def _tiff_size(f, order: str) -> tuple[int, int]:
    """ImageWidth (256) and ImageLength (257) of the first IFD."""
    f.seek(4)
    (ifd,) = struct.unpack(order + "I", f.read(4))
    f.seek(ifd)
    raw = f.read(2)
    if len(raw) < 2:
        raise ValueError("TIFF without an image directory")
    (n,) = struct.unpack(order + "H", raw)
    size: dict[int, int] = {}
    for _ in range(min(n, 512)):
        entry = f.read(12)
        if len(entry) < 12:
            break
        tag, typ = struct.unpack(order + "HH", entry[:4])
        if tag in (256, 257):
            size[tag] = struct.unpack(order + ("H" if typ == 3 else "I"), entry[8:10] if typ == 3 else entry[8:12])[0]
    if 256 not in size or 257 not in size:
        raise ValueError("TIFF without ImageWidth/ImageLength")
    return size[256], size[257]


def budget_reason(width: int, height: int) -> str | None:
    """Why a `width` x `height` image is over the decoding budget, or None when it is within it."""
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        return (f"{width}x{height} pixels ({width * height / 1e6:.0f} Mpx) is over the decoding budget of "
                f"{MAX_IMAGE_PIXELS / 1e6:.0f} Mpx and {MAX_IMAGE_SIDE} px a side")
    return None


def check_image(path: str | os.PathLike, error: type[UserError] = UserError,
                source: str | None = None, field: str | None = None) -> tuple[int, int] | None:
    """Refuse an image over `MAX_IMAGE_PIXELS` (or with a broken header) before decoding it; returns
    its declared (width, height), None for a format whose header is not read here. The error names
    `source` (default: the file) and `field`."""
    path = Path(path)
    where = source or str(path)
    prefix = f"{path}: " if source else ""
    try:
        size = header_size(path)
    except (ValueError, struct.error) as exc:
        raise error(f"{prefix}not a readable image ({exc})", source=where, field=field) from None
    except OSError as exc:
        raise error(f"{prefix}cannot read ({exc.strerror or exc})", source=where, field=field) from None
    if size is not None:
        reason = budget_reason(*size)
        if reason:
            raise error(f"{prefix}declares {reason}; not decoded", source=where, field=field)
    return size


def check_video_frame(path: str | os.PathLike, width: int, height: int, error: type[UserError] = UserError) -> None:
    """Refuse a video whose frames (`width` x `height`, from its container, e.g. cv2.VideoCapture's
    CAP_PROP_FRAME_WIDTH/HEIGHT) are over the decoding budget, before the first frame is decoded."""
    reason = budget_reason(int(width), int(height))
    if reason:
        raise error(f"its frames are {reason}; not decoded", source=str(path))
