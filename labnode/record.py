"""Recording cameras into a session folder (docs/recordings.md); ``labnode record`` is its command
(labnode/commands/record.py).

One reader thread per camera pulls frames from its source and appends them, with their capture
timestamps, through `recordings.session.SessionWriter`, which checkpoints about every second.
`Recorder.interrupt` (the command calls it on SIGINT/SIGTERM) stops after the current frame and
closes the session normally; a source that ends or is lost stops that camera; a full disk stops
the recording. In every case the folder is a valid session holding what was captured; even after
SIGKILL it holds the last checkpoint.

Step mode (`points` given, for calibration): an empty room first, then the target at each point
in turn (the operator answers `prompt`), the same number of frames from every camera at each step,
and the ground truth (which frames show which point) checkpointed at each step boundary.

Errors name no flag: `SourceProblem` says which camera's source failed to start; the command maps
it to the flag.
"""

from __future__ import annotations

import errno
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from camnet.errors import UserError
from camnet.scene import load_scene
from labnode.reserve import DiskReserve
from labnode.sources import FrameSource, SourceError, open_source, split_uri
from recordings.session import GroundTruth, SessionWriter

log = logging.getLogger(__name__)

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
FAILED_STATUSES = ("lost", "failed", "write failed", "disk full")  # a camera status starting so fails the run
RESERVE_FILE = ".labnode-record.reserve"  # room held for closing the session on a full disk (labnode.reserve)


class SourceProblem(Exception):
    """A camera's source cannot start (bad URI or option, cannot open, no first frame)."""

    def __init__(self, camera_id: str, reason: str):
        super().__init__(f"{camera_id}: {reason}")
        self.camera_id, self.reason = camera_id, reason


@dataclass(frozen=True)
class RecordSettings:
    """What to record, as plain values (counts, seconds, a JPEG quality 1-100)."""

    out: Path
    cameras: tuple[tuple[str, str], ...]  # (camera id, source URI), in session order
    kind: str
    frames: int | None = None  # stop after this many frames per camera
    seconds: float | None = None  # s, stop after this long
    scene: str | None = None  # scene file copied into the session byte for byte
    quality: int = 90
    sync_every_s: float = 1.0  # s between checkpoints
    pace: bool = True  # False: file: sources as fast as they decode
    points: np.ndarray | None = None  # step mode: (P, 2) floor points, scene units
    frames_per_point: int = 15
    background_frames: int = 15


@dataclass(frozen=True)
class RecordResult:
    """How a recording ended: frames per camera, the reason written to the session, exit status."""

    out: Path
    frames: tuple[tuple[str, int], ...]
    end_reason: str
    interrupted: bool  # by the operator (SIGINT)
    failed: bool  # a camera was lost or failed, or the disk filled

    def summary(self) -> str:
        counts = ", ".join(f"{cid} {n}" for cid, n in self.frames)
        return f"recorded {self.out}: {counts} frames ({self.end_reason})"


@dataclass
class _Camera:
    camera_id: str
    uri: str
    source: FrameSource | None = None
    frames: int = 0
    status: str = "recording"  # -> "done" | "ended" | "lost: ..." | "stopped"
    thread: threading.Thread | None = None
    last_t: float = field(default=float("-inf"))  # s, last timestamp written


def _open(cam: _Camera, pace: bool) -> FrameSource:
    try:
        opts = {"pace": False} if not pace and split_uri(cam.uri)[0] == "file" else {}
        return open_source(cam.uri, **opts)
    except (ValueError, SourceError) as exc:
        raise SourceProblem(cam.camera_id, str(exc)) from None


class Recorder:
    """Opens the sources (`open`, before anything is created on disk), then records (`run`)."""

    def __init__(self, settings: RecordSettings, prompt: Callable[[str], str] | None = None,
                 say: Callable[[str], None] | None = None):
        self.settings = settings
        self.cams = [_Camera(cid, uri) for cid, uri in settings.cameras]
        self.prompt = prompt or (lambda text: "")  # step mode: shows text, returns the answer ("" = end)
        self.say = say or log.info
        self.stop = threading.Event()
        self.at_prompt = threading.Event()
        self.reason: list[str] = []
        self.first: dict = {}
        self.fps = 30.0
        self.t_origin = 0.0
        self.writer: SessionWriter | None = None
        self.steps: _Steps | None = None
        self.reserve: DiskReserve | None = None
        self.disk_full = False

    # -- start
    def open(self) -> None:
        """Open every source and read its first frame, so a bad source leaves no half-made folder."""
        self.t_origin = time.time()  # timestamps in the session count from here
        try:
            for cam in self.cams:
                cam.source = _open(cam, self.settings.pace)
                try:
                    frame = cam.source.read()
                except SourceError as exc:
                    raise SourceProblem(cam.camera_id, f"cannot read a first frame: {exc}") from None
                if frame is None:
                    raise SourceProblem(cam.camera_id, "the source gave no frame")
                self.first[cam.camera_id] = frame
        except BaseException:
            self._close_sources()
            raise
        self.fps = next((float(c.source.fps) for c in self.cams if getattr(c.source, "fps", 0) > 0), 30.0)

    def interrupt(self, reason: str) -> None:
        """Stop after the current frame (signal-safe); leaves a step-mode prompt at once."""
        if not self.stop.is_set():
            self.reason.append(reason)
            self.stop.set()
        if self.at_prompt.is_set():
            raise KeyboardInterrupt  # the step-mode prompt blocks in readline: leave it

    # -- record
    def run(self) -> RecordResult:
        """Record until the limit, the sources' end, `interrupt` or a full disk; close the session."""
        s = self.settings
        sources = " ".join(f"{c.camera_id}={c.uri}" for c in self.cams)
        try:
            self.writer = SessionWriter(
                s.out, fps=self.fps, kind=s.kind, scene=s.scene, quality=s.quality, sync_every_frames=None,
                sync_every_seconds=s.sync_every_s, time_origin=self.t_origin,
                meta={"recorded_by": "labnode record", "sources": sources})
            for cam in self.cams:
                h, w = self.first[cam.camera_id].image.shape[:2]
                self.writer.add_camera(cam.camera_id, w, h)
            self.reserve = DiskReserve(s.out / RESERVE_FILE)
            self._hold_room()
            self.steps = _Steps(self.cams) if s.points is not None else None
            deadline = time.monotonic() + s.seconds if s.seconds else None
            for cam in self.cams:
                cam.thread = threading.Thread(target=self._camera_loop, args=(cam, deadline),
                                              name=f"record-{cam.camera_id}", daemon=True)
                cam.thread.start()
            if self.steps is not None:
                try:
                    self._run_steps()
                except KeyboardInterrupt:
                    pass
                self.stop.set()
            while any(c.thread.is_alive() for c in self.cams):
                for c in self.cams:
                    c.thread.join(timeout=0.1)
                self.writer.sync_if_due()
                self._hold_room()
        finally:
            self._finish()
        end = self.reason[0] if self.reason else self._end_reason()
        return RecordResult(s.out, tuple((c.camera_id, c.frames) for c in self.cams), end,
                            bool(self.reason) and self.reason[0] == "interrupted",
                            self.disk_full or any(c.status.startswith(FAILED_STATUSES) for c in self.cams))

    def _camera_loop(self, cam: _Camera, deadline: float | None) -> None:
        pending = self.first.pop(cam.camera_id)
        try:
            while not self.stop.is_set():
                if self._limit_reached(cam, deadline):
                    cam.status = "done"
                    return
                try:
                    frame, pending = (pending, None) if pending is not None else (cam.source.read(), None)
                except SourceError as exc:
                    cam.status = f"lost: {exc}"
                    log.warning("%s: source lost: %s", cam.camera_id, exc)
                    return
                if frame is None:
                    cam.status = "ended"
                    return
                if self.stop.is_set():
                    break
                self._store(cam, frame)
            cam.status = "stopped"
        except OSError as exc:
            self._write_failed(cam, exc)
        except Exception as exc:  # noqa: BLE001 - one camera's failure must not lose the others' frames
            cam.status = f"failed: {exc!r}"
            log.exception("%s: recording failed", cam.camera_id)

    def _limit_reached(self, cam: _Camera, deadline: float | None) -> bool:
        frames = self.settings.frames
        return (frames is not None and cam.frames >= frames) or (deadline is not None and time.monotonic() >= deadline)

    def _store(self, cam: _Camera, frame) -> None:
        steps = self.steps
        if steps is not None and not steps.take(cam.camera_id):
            return  # between steps: keep the stream fresh, store nothing
        t = max(frame.timestamp - self.t_origin, cam.last_t + 1e-6)  # s, strictly increasing
        self.writer.write(cam.camera_id, frame.image, t)
        if steps is not None:
            steps.written(cam.camera_id)
        cam.last_t = t
        cam.frames += 1

    def _hold_room(self) -> None:
        """Keep room for closing the session ahead of the frames; the disk filling stops the recording."""
        try:
            self.reserve.ensure(sum(c.frames for c in self.cams))
        except OSError as exc:
            self._stop_disk_full(exc)

    def _stop_disk_full(self, exc: OSError) -> None:
        self.disk_full = True
        if not self.stop.is_set():
            self.reason.append(f"disk full ({exc.strerror or exc})")
            self.stop.set()

    def _write_failed(self, cam: _Camera, exc: OSError) -> None:
        if exc.errno in DISK_FULL_ERRNOS or exc.errno is None:
            self._stop_disk_full(exc)
            cam.status = "disk full"
        else:
            cam.status = f"write failed: {exc}"
            self.reason.append(f"write failed ({exc})")
            self.stop.set()

    def _close_sources(self) -> None:
        for cam in self.cams:
            if cam.source is not None:
                try:
                    cam.source.close()
                except Exception:  # noqa: BLE001 - closing a dead device may fail too
                    pass

    def _finish(self) -> None:
        for cam in self.cams:
            if cam.thread is not None and cam.thread.is_alive():
                self.stop.set()
                cam.thread.join(timeout=5.0)
        self._close_sources()
        if self.writer is None:
            return
        if self.steps is not None:
            self._finish_steps()
        end = self.reason[0] if self.reason else self._end_reason()
        if self.reserve is not None:
            self.reserve.release()  # the room closing needs, held since the start
        try:
            self.writer.close(end)
        except OSError as exc:
            self.say(f"warning: could not finish the session ({exc.strerror}); it keeps the last checkpoint")

    def _end_reason(self) -> str:
        bad = [f"{c.camera_id} {c.status}" for c in self.cams if c.status not in ("done", "stopped")]
        if bad:
            return "; ".join(bad)
        if self.settings.frames is not None:
            return f"{self.settings.frames} frames"
        if self.settings.seconds is not None:
            return f"{self.settings.seconds:g} s"
        return "done"

    # -- step mode
    def _step_list(self) -> list[tuple[int, str]]:
        points, s = self.settings.points, self.settings
        steps = [(-1, "clear the view of every camera (no target)")] if s.background_frames else []
        return steps + [(i, f"place the target at point {i + 1}/{len(points)} ({points[i][0]:g}, {points[i][1]:g})")
                        for i in range(len(points))]

    def _ask(self, what: str) -> str | None:
        """The operator's answer to a step's prompt; None when stopped meanwhile."""
        self.at_prompt.set()
        try:
            if self.stop.is_set():
                return None
            line = self.prompt(f"{what}, then press Enter (s: skip, q: stop) ")
        finally:
            self.at_prompt.clear()
        return None if self.stop.is_set() else line

    def _run_steps(self) -> None:
        s, steps = self.settings, self.steps
        for placement, what in self._step_list():
            n = s.background_frames if placement < 0 else s.frames_per_point
            line = self._ask(what)
            if line is None:
                return
            if not line or line.strip().lower() == "q":
                self.reason.append("stopped at the prompt" if line else "input ended")
                return
            if line.strip().lower() == "s":
                continue
            steps.arm(placement, n)
            if not steps.wait_done(self.stop, self.cams):
                return
            steps.frame_placement += [placement] * n
            self.writer.set_ground_truth(GroundTruth.from_placements(s.points, steps.frame_placement))
            self.writer.sync()  # a step boundary: every camera has the same frames
            self.say(f"  recorded {n} frames")
        self.reason.append(f"all {len(s.points)} points")

    def _finish_steps(self) -> None:
        """Label the frames of an interrupted step (the target was at its point) and line cameras up."""
        steps = self.steps
        n = self.writer.trim_to_common()
        fp = steps.frame_placement[:n] + [steps.current] * max(0, n - len(steps.frame_placement))
        self.writer.set_ground_truth(GroundTruth.from_placements(self.settings.points, fp))


class _Steps:
    """Step mode: every camera stores exactly `n` frames per step, then waits for the next."""

    def __init__(self, cams: Sequence[_Camera]):
        self.remaining = {c.camera_id: 0 for c in cams}
        self.writing = {c.camera_id: 0 for c in cams}  # frames taken but not yet written
        self.cond = threading.Condition()
        self.frame_placement: list[int] = []  # per stored frame index, complete steps only
        self.current = -1  # placement index of the step being recorded

    def arm(self, placement: int, n: int) -> None:
        with self.cond:
            self.current = placement
            for k in self.remaining:
                self.remaining[k] = n

    def take(self, camera_id: str) -> bool:
        with self.cond:
            if self.remaining[camera_id] <= 0:
                return False
            self.remaining[camera_id] -= 1
            self.writing[camera_id] += 1
            return True

    def written(self, camera_id: str) -> None:
        with self.cond:
            self.writing[camera_id] -= 1
            self.cond.notify_all()

    def wait_done(self, stop: threading.Event, cams: Sequence[_Camera]) -> bool:
        with self.cond:
            while any(self.remaining.values()) or any(self.writing.values()):
                if stop.is_set() or any(not c.thread.is_alive() for c in cams):
                    return False
                self.cond.wait(timeout=0.1)
            return True


def check_scene_cameras(scene_path: str, camera_ids: Sequence[str]) -> None:
    """Refuse a scene file that lacks one of the cameras (one line naming the file)."""
    scene = load_scene(scene_path)
    missing = [c for c in camera_ids if c not in scene.camera_ids]
    if missing:
        raise UserError(f"camera {missing[0]!r} is not in the scene (has {', '.join(scene.camera_ids)})",
                        source=scene_path, field="cameras")
