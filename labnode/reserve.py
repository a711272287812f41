"""Room kept on the disk for finishing a file when the disk fills (`labnode record`).

A recording that fills its disk must still close: each AVI's index (16 bytes a frame), the last
timestamp lines and session.toml (written atomically: a second copy for a moment) need room that a
full disk no longer has. A `DiskReserve` holds that room in a hidden file beside the recording,
grown ahead of the frames (`ensure`: the disk filling shows here first, as an OSError, before a
frame is lost) and given back just before closing (`release`)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

BASE_BYTES = 64 * 1024  # session.toml twice, the timestamp files' last lines, the AVI headers
PER_FRAME_BYTES = 32  # each frame's AVI index entry (16 bytes), twice over


class DiskReserve:
    """A file of `ensure(n)` bytes (allocated, not sparse), removed by `release`."""

    def __init__(self, path: Path):
        self.path = path
        self.size = 0
        self.capped = False
        self._fd: int | None = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)

    def ensure(self, frames: int) -> None:
        """Hold room for closing a recording of `frames` frames; OSError (ENOSPC) when the disk has none."""
        want = BASE_BYTES + PER_FRAME_BYTES * frames
        if self._fd is None or self.capped or want <= self.size:
            return
        want = max(want, 2 * self.size)  # grow by doubling: a few allocations per recording
        try:
            os.posix_fallocate(self._fd, 0, want)
        except OSError as exc:
            if exc.errno != errno.EFBIG:
                raise
            self.capped = True  # a limit per file (RLIMIT_FSIZE), not a full disk: the reserve stays as it is
            return
        self.size = want

    def release(self) -> None:
        """Give the room back (before closing the recording); idempotent."""
        if self._fd is None:
            return
        os.close(self._fd)
        self._fd = None
        self.path.unlink(missing_ok=True)
