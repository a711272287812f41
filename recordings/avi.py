"""A minimal MJPEG-in-AVI muxer and a RIFF walker, so recordings survive interruption.

Why not cv2.VideoWriter: it buffers frames we cannot flush, so after a SIGKILL we would not know
which frames are on disk. Here every frame is one '00dc' chunk appended to the file; `sync()`
flushes, fsyncs and rewrites the (fixed-size) header with the counts so far, and `close()` adds
the idx1 index. A file cut anywhere still plays in OpenCV's FFmpeg backend up to its last whole
frame, and `scan_avi` counts the whole frames without decoding them. Output is a pure function
of the JPEG bytes, so synthetic sessions are bit-for-bit reproducible.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

AVIF_HASINDEX = 0x10
AVIIF_KEYFRAME = 0x10
FRAME_CHUNK_IDS = (b"00dc", b"00db")
# AVI 1.0 offsets are 32-bit; stay well clear of readers that treat them as signed.
MAX_AVI_BYTES = 2**31 - 2**24


class AviLimitError(OSError):
    """The next frame would make the AVI larger than MAX_AVI_BYTES."""


def _rate(fps: float) -> tuple[int, int]:
    """fps as (rate, scale) integers, e.g. 15 -> (15, 1), 29.97 -> (2997, 100)."""
    f = Fraction(fps).limit_denominator(1001)
    return f.numerator, f.denominator


def _header(width: int, height: int, fps: float, n_frames: int, max_chunk: int, movi_bytes: int,
            file_bytes: int, indexed: bool) -> bytes:
    rate, scale = _rate(fps)
    avih = struct.pack("<14I", int(round(1e6 * scale / rate)), 0, 0, AVIF_HASINDEX if indexed else 0,
                       n_frames, 0, 1, max_chunk, width, height, 0, 0, 0, 0)
    strh = b"vids" + b"MJPG" + struct.pack("<IHHIIIIIIII4h", 0, 0, 0, 0, scale, rate, 0, n_frames, max_chunk,
                                           0xFFFFFFFF, 0, 0, 0, width, height)
    strf = struct.pack("<IiiHH4sIiiII", 40, width, height, 1, 24, b"MJPG", width * height * 3, 0, 0, 0, 0)
    strl = (b"LIST" + struct.pack("<I", 4 + 8 + len(strh) + 8 + len(strf)) + b"strl"
            + b"strh" + struct.pack("<I", len(strh)) + strh + b"strf" + struct.pack("<I", len(strf)) + strf)
    hdrl = b"LIST" + struct.pack("<I", 4 + 8 + len(avih) + len(strl)) + b"hdrl" + b"avih" + struct.pack(
        "<I", len(avih)) + avih + strl
    return b"RIFF" + struct.pack("<I", file_bytes - 8) + b"AVI " + hdrl + b"LIST" + struct.pack(
        "<I", movi_bytes) + b"movi"


HEADER_BYTES = len(_header(1, 1, 1.0, 0, 0, 4, 8, False))


def write_all(f, data: bytes) -> None:
    """Write every byte to an unbuffered file; a write that makes no progress means the disk is full."""
    view = memoryview(data)
    while view:
        n = f.write(view)
        if not n:
            raise OSError(28, "No space left on device")
        view = view[n:]


class MjpegAviWriter:
    """Appends JPEG frames to an AVI file; see the module docstring for the crash behaviour."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, quality: int = 90):
        self.path = Path(path)
        self.width, self.height, self.fps, self.quality = int(width), int(height), float(fps), int(quality)
        self._file = open(self.path, "wb", buffering=0)  # raw: we know exactly what reached the file
        self._index: list[tuple[int, int]] = []  # (offset from the 'movi' fourcc, jpeg bytes)
        self._data = 0  # bytes of chunks after the 'movi' fourcc
        self._max_chunk = 0
        self._write_all(_header(self.width, self.height, self.fps, 0, 0, 4, HEADER_BYTES, False))
        self.synced_frames = 0

    def _write_all(self, data: bytes) -> None:
        write_all(self._file, data)

    @property
    def n_frames(self) -> int:
        return len(self._index)

    def encode(self, image: np.ndarray) -> bytes:
        if image.shape[:2] != (self.height, self.width):
            raise ValueError(f"frame is {image.shape[1]}x{image.shape[0]}, video is {self.width}x{self.height}")
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality, cv2.IMWRITE_JPEG_OPTIMIZE, 1])
        if not ok:
            raise ValueError("JPEG encoding failed")
        return buf.tobytes()

    def write(self, image: np.ndarray) -> None:
        self.write_jpeg(self.encode(image))

    def write_jpeg(self, jpeg: bytes) -> None:
        pad = len(jpeg) % 2
        if HEADER_BYTES + self._data + 8 + len(jpeg) + pad + 16 * (len(self._index) + 1) + 8 > MAX_AVI_BYTES:
            raise AviLimitError(f"{self.path.name} would exceed the AVI size limit ({MAX_AVI_BYTES >> 20} MiB)")
        chunk = b"00dc" + struct.pack("<I", len(jpeg)) + jpeg + b"\0" * pad
        start = self._file.tell()
        try:
            self._write_all(chunk)
        except OSError:
            # Disk full mid-chunk: cut the partial chunk so the file ends on a whole frame.
            try:
                self._file.seek(start)
                self._file.truncate(start)
            except OSError:
                pass
            raise
        self._index.append((4 + self._data, len(jpeg)))
        self._data += len(chunk)
        self._max_chunk = max(self._max_chunk, len(jpeg))

    def drop_last(self) -> None:
        """Remove the last frame (its timestamp could not be written)."""
        off, size = self._index.pop()
        chunk = 8 + size + (size & 1)
        self._data -= chunk
        self._file.seek(HEADER_BYTES + self._data)
        self._file.truncate()

    def _write_header(self, indexed: bool, file_bytes: int) -> None:
        end = self._file.tell()
        self._file.seek(0)
        self._write_all(_header(self.width, self.height, self.fps, self.n_frames, self._max_chunk, 4 + self._data,
                                file_bytes, indexed))
        self._file.seek(end)

    def sync(self) -> int:
        """Make every frame written so far durable; returns that frame count."""
        self._write_header(False, HEADER_BYTES + self._data)
        os.fsync(self._file.fileno())
        self.synced_frames = self.n_frames
        return self.synced_frames

    def close(self) -> int:
        """Write the index and the final header; returns the frame count."""
        if self._file.closed:
            return self.n_frames
        try:
            idx = b"".join(b"00dc" + struct.pack("<III", AVIIF_KEYFRAME, off, size) for off, size in self._index)
            self._write_all(b"idx1" + struct.pack("<I", len(idx)) + idx)
            self._write_header(True, self._file.tell())
        except OSError:
            # No room for the index: an un-indexed AVI still plays; keep the frames we have.
            self._file.seek(HEADER_BYTES + self._data)
            try:
                self._file.truncate()
            except OSError:
                pass
            self._write_header(False, HEADER_BYTES + self._data)
        finally:
            try:
                os.fsync(self._file.fileno())
            finally:
                self._file.close()
        self.synced_frames = self.n_frames
        return self.n_frames


@dataclass(frozen=True)
class AviScan:
    """What a RIFF walk found: whole frames (offset of the JPEG data in the file, length)."""

    width: int
    height: int
    frames: tuple[tuple[int, int], ...]
    truncated_tail: bool  # a partial chunk follows the last whole frame


def scan_avi(path: str | os.PathLike) -> AviScan:
    """Count the whole video frames of an AVI without decoding; raises ValueError if not an AVI."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
            raise ValueError("not an AVI file (no RIFF AVI header)")
        width = height = 0
        frames: list[tuple[int, int]] = []
        truncated = False
        pos = 12
        movi_found = False
        while pos + 8 <= size:
            f.seek(pos)
            cid, csize = struct.unpack("<4sI", f.read(8))
            if cid == b"LIST":
                kind = f.read(4)
                if kind == b"hdrl":
                    data = f.read(min(csize - 4, 4096))
                    i = data.find(b"avih")
                    if i >= 0 and len(data) >= i + 8 + 40:
                        width, height = struct.unpack("<II", data[i + 8 + 32:i + 8 + 40])
                elif kind == b"movi":
                    movi_found = True
                    frames, truncated = _walk_movi(f, pos + 12, size)
                    break
                pos += 8 + csize + (csize & 1)
            else:
                pos += 8 + csize + (csize & 1)
        if not movi_found:
            raise ValueError("no 'movi' list (no frames were ever written)")
    return AviScan(int(width), int(height), tuple(frames), truncated)


def _walk_movi(f, pos: int, size: int) -> tuple[list[tuple[int, int]], bool]:
    """Walk chunks to the end of the file (a killed writer leaves the declared movi size stale)."""
    frames = []
    while pos + 8 <= size:
        f.seek(pos)
        cid, csize = struct.unpack("<4sI", f.read(8))
        if cid == b"idx1" or not all(32 <= b < 127 for b in cid):
            return frames, False
        if cid == b"LIST":
            pos += 12  # descend into 'rec ' lists
            continue
        if pos + 8 + csize > size:
            return frames, True
        if cid in FRAME_CHUNK_IDS and csize > 0:
            frames.append((pos + 8, csize))
        pos += 8 + csize + (csize & 1)
    return frames, pos != size


def read_frame_bytes(path: str | os.PathLike, offset: int, length: int) -> bytes:
    with open(path, "rb") as f:
        f.seek(offset)
        return f.read(length)


def reindex(path: str | os.PathLike, scan: AviScan, n_frames: int, fps: float) -> None:
    """Finish an AVI a killed writer left open, in place: cut a partial chunk after the last whole
    frame (never a whole frame), append the idx1 index of its first `n_frames` frames and rewrite the
    header with that count. Each step leaves a file `scan_avi` and OpenCV read: the index is written
    and fsync'd before the header points at it.
    """
    path = Path(path)
    if n_frames > len(scan.frames):
        raise ValueError(f"{path.name} holds {len(scan.frames)} whole frames, cannot index {n_frames}")
    movi_fourcc = HEADER_BYTES - 4  # the writer's layout: the 'movi' fourcc ends the header
    with open(path, "r+b", buffering=0) as f:
        head = f.read(HEADER_BYTES)
        if len(head) < HEADER_BYTES or head[movi_fourcc:HEADER_BYTES] != b"movi":
            raise ValueError(f"{path.name} was not written by camnet's muxer (no 'movi' at {movi_fourcc})")
        if scan.frames:
            off, size = scan.frames[-1]
            end = off + size + (size & 1)
        else:
            end = HEADER_BYTES
        f.seek(0, os.SEEK_END)
        if f.tell() > end:
            f.truncate(end)  # a partial chunk (or an old index): no whole frame lies here
        f.seek(end)
        frames = scan.frames[:n_frames]
        idx = b"".join(b"00dc" + struct.pack("<III", AVIIF_KEYFRAME, off - 8 - movi_fourcc, size)
                       for off, size in frames)
        write_all(f, b"idx1" + struct.pack("<I", len(idx)) + idx)
        os.fsync(f.fileno())
        max_chunk = max((size for _, size in frames), default=0)
        f.seek(0)
        write_all(f, _header(scan.width, scan.height, fps, n_frames, max_chunk, 4 + end - HEADER_BYTES,
                             end + 8 + len(idx), True))
        os.fsync(f.fileno())
