"""Recovering the frames a hard-stopped recording wrote after its last checkpoint (`repair_session`).

A SIGKILLed or powered-off `SessionWriter` leaves `status = "recording"` and the counts of its last
checkpoint, while the videos and timestamp files usually hold more: each frame is one AVI chunk
appended unbuffered, then one timestamp line. Repair rescans what is on disk and commits every frame
that is whole *and* has its timestamp, so nothing recorded is lost and nothing is invented:

- per camera, n = min(whole frames in the AVI, the timestamp file's valid prefix: complete lines,
  finite, strictly increasing); n is never below the committed count (a committed frame that is no
  longer on disk is refused, not hidden);
- the AVI is finished in place (`recordings.avi.reindex`: a partial last chunk cut off, the idx1
  index of the n frames appended, the header rewritten), so every player sees n frames;
- session.toml is edited in place through tomlkit (meta, scene, ground truth and comments kept) and
  replaced atomically: `status = "repaired"`, the new `n_frames`, the original `end_reason` untouched,
  and a `[repair]` table (`previous_status`, `recovered_frames`, `time`).

A session that is already complete is left alone; repairing twice changes nothing the second time.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import tomlkit

from camnet.errors import read_user_text
from camnet.files import atomic_write_text
from recordings.avi import AviScan, reindex, scan_avi
from recordings.session.model import SESSION_FILE, SessionError
from recordings.session.reader import _Check


@dataclass(frozen=True)
class CameraRepair:
    """What one camera's files hold against what session.toml committed (frame counts)."""

    camera_id: str
    committed: int  # n_frames in session.toml before the repair
    video_frames: int  # whole frames in the AVI
    timestamps: int  # valid timestamp lines (the prefix that is complete, finite and increasing)

    @property
    def frames(self) -> int:
        """Frames that can be committed: whole and timed."""
        return min(self.video_frames, self.timestamps)

    @property
    def recovered(self) -> int:
        return self.frames - self.committed


@dataclass(frozen=True)
class RepairReport:
    """The outcome of `repair_session`: per camera counts, and whether anything was written."""

    folder: Path
    previous_status: str
    cameras: tuple[CameraRepair, ...]
    written: bool

    @property
    def recovered(self) -> int:
        return sum(c.recovered for c in self.cameras)

    def describe(self) -> str:
        if self.previous_status == "complete":
            return f"{self.folder}: complete, nothing to repair"
        per = ", ".join(f"{c.camera_id} {c.committed} -> {c.frames}" for c in self.cameras)
        verb = "repaired" if self.written else "would repair"
        return f"{self.folder}: {verb} ({self.previous_status}): {self.recovered} frames recovered ({per})"


def valid_timestamps(path: Path) -> int:
    """How many leading lines of a timestamp file are whole (newline-terminated), finite numbers
    that increase strictly: what a killed writer had finished writing."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SessionError(f"cannot read ({exc.strerror})", source=str(path)) from None
    count, last = 0, -math.inf
    for line in data.split(b"\n")[:-1]:  # the piece after the last newline is unfinished
        try:
            t = float(line)
        except ValueError:
            break
        if not math.isfinite(t) or t <= last:
            break
        count, last = count + 1, t
    return count


def _survey(c: _Check, folder: Path, i: int, cam) -> tuple[CameraRepair, Path, AviScan | None]:
    key = f"cameras[{i}]"
    cam = c.table(cam, key)
    cid = c.string(c.require(cam, key, "id"), f"{key}.id")
    video = c.relpath(folder, c.require(cam, key, "video"), f"{key}.video")
    ts = c.relpath(folder, c.require(cam, key, "timestamps"), f"{key}.timestamps")
    committed = c.integer(c.require(cam, key, "n_frames"), f"{key}.n_frames", minimum=0)
    scan = None
    if video.suffix.lower() == ".avi":
        try:
            scan = scan_avi(video)
        except ValueError as exc:
            raise c.fail(f"{key}.video", f"{video}: {exc}") from None
        n_video = len(scan.frames)
    else:
        n_video = committed  # not camnet's muxer: nothing to rescan
    rep = CameraRepair(cid, committed, n_video, valid_timestamps(ts))
    if rep.frames < committed:
        what = f"{video} holds {n_video} whole frames" if n_video < committed else \
            f"{ts} has {rep.timestamps} valid timestamps"
        raise c.fail(f"{key}.n_frames", f"{what} but {committed} are committed: files damaged, not repairing")
    return rep, video, scan


def repair_session(path: str | os.PathLike, dry_run: bool = False) -> RepairReport:
    """Commit the frames on disk after the last checkpoint (module docstring); SessionError in one
    line naming the file and key when the folder cannot be repaired."""
    path = Path(path)
    folder = path.parent if path.name == SESSION_FILE else path
    toml_path = folder / SESSION_FILE
    if not folder.is_dir():
        raise SessionError("no such session folder", source=str(folder))
    text = read_user_text(toml_path, SessionError, missing="no such file (not a session folder?)")
    try:
        doc = tomlkit.parse(text)
    except tomlkit.exceptions.ParseError as exc:
        raise SessionError(f"invalid TOML: {exc}", source=str(toml_path)) from None
    c = _Check(str(toml_path))
    status = str(doc.get("status", "complete"))
    fps = c.number(c.require(doc, "", "fps"), "fps", positive=True)
    cams = doc.get("cameras")
    if not isinstance(cams, list) or not cams:
        raise c.fail("cameras", "no cameras: nothing was recorded")
    if status == "complete":
        return RepairReport(folder, status, (), False)
    surveyed = [_survey(c, folder, i, cam) for i, cam in enumerate(cams)]
    unchanged = status == "repaired" and all(r.recovered == 0 for r, _, _ in surveyed)
    report = RepairReport(folder, status, tuple(r for r, _, _ in surveyed), not (dry_run or unchanged))
    if not report.written:
        return report
    for rep, video, scan in surveyed:
        if scan is not None:
            reindex(video, scan, rep.frames, fps)
    for cam, (rep, _, _) in zip(cams, surveyed):
        cam["n_frames"] = rep.frames
    before = doc.get("repair", {}) if status == "repaired" else {}
    table = tomlkit.table()
    table.add("previous_status", str(before.get("previous_status", status)))
    table.add("recovered_frames", int(before.get("recovered_frames", 0)) + report.recovered)
    table.add("time", round(time.time(), 3))
    doc["status"] = "repaired"
    if "repair" in doc:
        del doc["repair"]
    doc.add("repair", table)
    atomic_write_text(toml_path, tomlkit.dumps(doc))
    return report

