"""``file:PATH``: recorded video through OpenCV, paced at the recorded frame rate or as fast as it
decodes, optionally looping, or locked to the wall clock (``wall_clock``: several nodes replaying
one session show the same frame at the same time, whenever each started). A file that stops
before the length its header announces (cut short, damaged mid-file) is said once and then ends
there (or loops over what it has): reopening it would give the same frames and the same end, over
and over. A file that changed while it played (the disk filled up, a copy died) is a failure: it
may come back."""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from labnode.sources.base import (Frame, FrameSource, SourceError, SourceSettingsError, opencv_warnings_off,
                                  to_bgr)

# FFmpeg writes its own errors straight to stderr ("moov atom not found", "overread 8"), repeating less
# clearly the one line this source raises or logs. OpenCV reads OPENCV_FFMPEG_LOGLEVEL once, when it first
# uses FFmpeg; -8 is FFmpeg's "quiet". A user who wants FFmpeg's own words sets it (24: warnings).
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
# FFmpeg reads every container OpenCV writes or a lab records; asked for by name, so a file it cannot read
# is not handed on to OpenCV's fallback AVI parser, which prints its own complaints.
VIDEO_BACKEND = cv2.CAP_FFMPEG if cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG) else cv2.CAP_ANY
log = logging.getLogger("labnode.sources")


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
        self._short_told = False  # the early end is said once, not at every loop
        self._t0 = time.monotonic()
        # Pacing waits on an Event, not time.sleep: under libfaketime with FAKETIME_DONT_FAKE_MONOTONIC=1
        # (how a node with a skewed clock is tested) time.sleep fails with EINVAL while timed waits work.
        self._pause = threading.Event()

    def _open(self) -> cv2.VideoCapture:
        if not self.path.is_file():
            raise SourceError(f"{self.path}: no such video file")
        self._opened_stat = self._file_stat()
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
            # Decoded at open, delivered now: the recorded rate is paced from the first read, not
            # from the open (sessions, TLS and tokens come between; a burst would compress the
            # first frames' timestamps, which a replay's nearest-frame answers read).
            self._t0 = time.monotonic()
        else:
            ok, image = self._cap.read()
        if not ok:
            image = self._after_the_last_frame()
            if image is None:
                return None
        if self.pace:
            self._wait_until_due()
        frame = Frame(to_bgr(image), self._index, time.time())
        self._index += 1
        return frame

    def _after_the_last_frame(self) -> np.ndarray | None:
        """No frame came: the end (None), a failure, or with `loop` the first frame again."""
        if self._index == 0:
            if self._file_stat() == self._opened_stat:  # the same file again gives no frame again
                raise SourceSettingsError(f"{self.path}: no frame could be decoded (an empty or unreadable "
                                          "video): record it again")
            raise SourceError(f"{self.path}: no frame could be decoded")
        if self.frame_count and self._index < self.frame_count - 1:
            if self._file_stat() != self._opened_stat:
                raise SourceError(f"{self.path}: read failed at frame {self._index} of {self.frame_count} "
                                  "(the file changed while it played)")
            self._tell_short()
        if not self.loop:
            return None
        self._cap.release()
        self._cap = self._open()
        self._index = 0
        self._t0 = time.monotonic()
        ok, image = self._cap.read()
        if not ok:
            raise SourceError(f"{self.path}: read failed after rewinding")
        return image

    def _wait_until_due(self) -> None:
        due = self._t0 + self._index / self.fps
        delay = due - time.monotonic()
        if delay > 0:
            self._pause.wait(delay)
        elif delay < -1.0:  # fell far behind (suspended, overloaded): do not burst to catch up
            self._t0 = time.monotonic() - self._index / self.fps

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

    def _file_stat(self) -> tuple[int, int] | None:
        try:
            st = self.path.stat()
        except OSError:
            return None
        return st.st_size, st.st_mtime_ns

    def _tell_short(self) -> None:
        """A file that stops well before its announced length was cut short or damaged: said once."""
        if self._short_told:
            return
        self._short_told = True
        then = "looping over" if self.loop else "ending after"
        log.warning("%s: the video ends at frame %d of the %d its header announces (cut short or damaged?): %s the "
                    "%d frames it has; record it again, or cut the session to them", self.path, self._index,
                    self.frame_count, then, self._index)

    def close(self) -> None:
        self._cap.release()
