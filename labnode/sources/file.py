"""``file:PATH``: recorded video through OpenCV, paced at the recorded frame rate or as fast as it
decodes, optionally looping, or locked to the wall clock (``wall_clock``: several nodes replaying
one session show the same frame at the same time, whenever each started); a file that stops early
is a failure, not an end."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from labnode.sources.base import Frame, FrameSource, SourceError, opencv_warnings_off, to_bgr

# FFmpeg writes its own errors straight to stderr ("moov atom not found", "overread 8"), repeating less
# clearly the one line this source raises or logs. OpenCV reads OPENCV_FFMPEG_LOGLEVEL once, when it first
# uses FFmpeg; -8 is FFmpeg's "quiet". A user who wants FFmpeg's own words sets it (24: warnings).
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
# FFmpeg reads every container OpenCV writes or a lab records; asked for by name, so a file it cannot read
# is not handed on to OpenCV's fallback AVI parser, which prints its own complaints.
VIDEO_BACKEND = cv2.CAP_FFMPEG if cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG) else cv2.CAP_ANY


class FileSource(FrameSource):
    """Recorded video through OpenCV. ``pace``: deliver at the recorded frame rate (else as fast
    as decoding goes); ``loop``: start again at the end; ``fps``: override a missing/odd rate;
    ``wall_clock``: the frame of each period of the wall clock, ``floor(t * fps) mod frame_count``
    at ``time.time()`` = t, stamped with the period's start (looping, paced), so every node playing
    a copy of one session on this machine's clock plays it in step."""

    OPTIONS = {"pace": bool, "loop": bool, "fps": float, "wall_clock": bool}
    TARGET_HINT = "a path, e.g. file:recordings/cam0.mp4"

    def __init__(self, path: str | os.PathLike, *, pace: bool = True, loop: bool = False, fps: float | None = None,
                 wall_clock: bool = False):
        self.path = Path(path)
        self.wall_clock = wall_clock
        self.uri = f"file:{path}"
        self.pace = pace
        self.loop = loop
        self._cap = self._open()
        self._first = self._first_frame()  # decoded now: a file with no readable frame fails to open
        rate = fps or self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(rate) if rate and np.isfinite(rate) and 0 < rate < 1000 else 30.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.size = (int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self._index = 0
        self._slot = -1  # wall_clock: the last frame period delivered
        self._t0 = time.monotonic()
        # Pacing waits on an Event, not time.sleep: under libfaketime with FAKETIME_DONT_FAKE_MONOTONIC=1
        # (how a node with a skewed clock is tested) time.sleep fails with EINVAL while timed waits work.
        self._pause = threading.Event()

    def _open(self) -> cv2.VideoCapture:
        if not self.path.is_file():
            raise SourceError(f"{self.path}: no such video file")
        with opencv_warnings_off():
            cap = cv2.VideoCapture(str(self.path), VIDEO_BACKEND)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"{self.path}: OpenCV cannot open this video")
        return cap

    def _first_frame(self) -> np.ndarray:
        ok, image = self._cap.read()
        if not ok or image is None:
            self._cap.release()
            raise SourceError(f"{self.path}: no frame could be decoded")
        return image

    def read(self) -> Frame | None:
        if self.wall_clock and self.frame_count > 0:
            if self._first is not None:  # decoded at open to check the file: the capture is past it
                self._first, self._index = None, 1
            return self._read_on_the_clock()
        if self._first is not None:
            ok, image, self._first = True, self._first, None
        else:
            ok, image = self._cap.read()
        if not ok:
            # A file that stops well before its announced length was truncated or damaged.
            if self.frame_count and self._index < self.frame_count - 1:
                raise SourceError(f"{self.path}: read failed at frame {self._index} of {self.frame_count}")
            if self._index == 0:
                raise SourceError(f"{self.path}: no frame could be decoded")
            if not self.loop:
                return None
            self._cap.release()
            self._cap = self._open()
            self._index = 0
            self._t0 = time.monotonic()
            ok, image = self._cap.read()
            if not ok:
                raise SourceError(f"{self.path}: read failed after rewinding")
        if self.pace:
            due = self._t0 + self._index / self.fps
            delay = due - time.monotonic()
            if delay > 0:
                self._pause.wait(delay)
            elif delay < -1.0:  # fell far behind (suspended, overloaded): do not burst to catch up
                self._t0 = time.monotonic() - self._index / self.fps
        frame = Frame(to_bgr(image), self._index, time.time())
        self._index += 1
        return frame

    def _read_on_the_clock(self) -> Frame:
        """The frame of the wall clock's current frame period (the next one when this source gave
        the current one already), stamped with that period's start; sought to when the file is not there."""
        now = time.time()
        slot = max(int(now * self.fps), self._slot + 1)
        delay = slot / self.fps - now
        if delay > 0:
            self._pause.wait(delay)
        position = slot % self.frame_count
        if position != self._index:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, position)
        ok, image = self._cap.read()
        if not ok:
            raise SourceError(f"{self.path}: read failed at frame {position} of {self.frame_count}")
        self._index, self._slot = position + 1, slot
        return Frame(to_bgr(image), position, slot / self.fps)

    def close(self) -> None:
        self._cap.release()
