"""Measurement logs: what a node published, one file per camera, one JSON object per line.

Each line is a wire payload byte for byte (`camnet.protocol`): the camera's `NodeInfo` each time
its source opens, then one `Measurement` per frame, in publishing order. Lines are appended and
flushed one by one, so a crash loses at most the line being written; a torn (incomplete) line is
skipped with a warning when the log is read (the first bad line by its number, the others in one
line: a damaged log is said once), and a node that appends to a log a crash left torn starts on a
new line, so its first payload is whole. The node does not know its own clock offset (the
head measures it, `clock_offsets_ms` in its summary), so no offset is written.

`labnode replay-measurements` serves such logs again (`labnode.replay`).
"""

from __future__ import annotations

import errno
import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from camnet import protocol as P
from camnet.errors import UserError
from recordings.avi import write_all

log = logging.getLogger("labnode.mlog")

SUFFIX = ".jsonl"
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


class LogError(UserError):
    """A measurement log that cannot be written or read (names the file)."""


def log_path(folder: str | Path, camera_id: str) -> Path:
    return Path(folder) / f"{P.validate_name(camera_id, 'camera id')}{SUFFIX}"


class MeasurementLogWriter:
    """Appends one camera's payloads to ``<folder>/<camera>.jsonl`` (thread-safe)."""

    def __init__(self, folder: str | Path, camera_id: str):
        self.path = log_path(folder, camera_id)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = self.path.open("ab", buffering=0)  # unbuffered: every line reaches the OS at once
            torn = _ends_mid_line(self.path)
            if torn:
                self._f.write(b"\n")  # the torn line stays on its own, skipped when read; the next one is whole
        except OSError as exc:
            raise LogError(f"cannot open the measurement log ({exc.strerror})", source=str(self.path)) from None
        if torn:
            log.warning("%s: ended mid-line (a crash or a full disk?): appending on a new line; the torn line is "
                        "skipped when the log is read", self.path)
        self._lock = threading.Lock()
        self.lines = 0
        self.failed = False

    def write(self, payload: bytes) -> None:
        """One line; a full disk is logged once and stops the log, never the camera. The log then
        ends at its last whole line (a line cut by the disk filling is taken back)."""
        if self.failed:
            return
        with self._lock:
            end = self._f.tell()
            try:
                write_all(self._f, payload + b"\n")
                self.lines += 1
            except OSError as exc:
                self.failed = True
                try:
                    self._f.truncate(end)
                except OSError:
                    pass
                what = f"disk full ({exc.strerror})" if exc.errno in DISK_FULL_ERRNOS else exc.strerror or str(exc)
                log.error("%s: %s: the measurement log stopped after %d lines; the camera goes on serving",
                          self.path, what, self.lines)

    def close(self) -> None:
        with self._lock:
            self._f.close()


def _ends_mid_line(path: Path) -> bool:
    """Whether the file is non-empty and its last byte is not a newline."""
    with path.open("rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return False
        f.seek(-1, 2)
        return f.read(1) != b"\n"


MAX_NAMED_LINES = 5  # bad lines' numbers in the one line about the others


@dataclass(frozen=True)
class CameraLog:
    """One camera's log as read: its last NodeInfo (if any) and its measurements in order, each with
    the exact payload bytes that were published."""

    path: Path
    camera_id: str
    room: str
    info: P.NodeInfo | None
    measurements: tuple[P.Measurement, ...]
    payloads: tuple[bytes, ...]
    skipped: int  # lines that were torn or not camnet payloads (warned about)


def _check_camera(path: Path, what: P._Payload, camera: tuple[str, str] | None) -> tuple[str, str]:
    here = (what.room, what.camera_id)  # type: ignore[attr-defined]
    if camera is not None and here != camera:
        raise LogError(f"holds camera {here[1]!r} of room {here[0]!r} after {camera[1]!r} of {camera[0]!r}: "
                       "one camera per log", source=str(path))
    return here


def read_log(path: str | Path) -> CameraLog:
    """Read one camera's log; LogError (one line) if it holds no measurement at all."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LogError(f"cannot read ({exc.strerror})", source=str(path)) from None
    lines = raw.split(b"\n")
    torn_tail = lines[-1] != b""
    body = lines if torn_tail else lines[:-1]
    info, measurements, payloads, skipped, camera = None, [], [], 0, None
    others: list[int] = []  # bad lines after the first, said together
    for number, line in enumerate(body, start=1):
        try:
            what = P.decode(line)
        except P.ProtocolError as exc:
            skipped += 1
            if skipped == 1:
                kind = "torn last line" if number == len(body) and torn_tail else "bad line"
                log.warning("%s:%d: skipped a %s (%s)", path, number, kind, exc)
            else:
                others.append(number)
            continue
        if isinstance(what, P.NodeInfo):
            camera = _check_camera(path, what, camera)
            info = what
        elif isinstance(what, P.Measurement):
            camera = _check_camera(path, what, camera)
            measurements.append(what)
            payloads.append(bytes(line))
        else:
            skipped += 1
            log.warning("%s:%d: skipped a %r payload (a measurement log holds info and measurements)",
                        path, number, what.TYPE)
    if others:
        named = ", ".join(map(str, others[:MAX_NAMED_LINES])) + (", ..." if len(others) > MAX_NAMED_LINES else "")
        log.warning("%s: skipped %d more bad line(s) (line %s): the log is damaged; the %d good measurements are "
                    "served", path, len(others), named, len(measurements))
    if not measurements:
        raise LogError("holds no measurement (is it a camnet measurement log?)", source=str(path))
    return CameraLog(path, camera[1], camera[0], info, tuple(measurements), tuple(payloads), skipped)
