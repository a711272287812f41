"""Writing a session incrementally (`SessionWriter`), so that after any interruption the folder is a
valid session; session.toml is written line by line through camnet's one TOML writer."""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from camnet.cli import interrupts_deferred
from camnet.errors import UserError
from camnet.files import atomic_write_bytes, atomic_write_text, toml_float, toml_value
from camnet.protocol import ProtocolError, validate_name
from camnet.scene import Scene, load_scene, save_scene
from recordings.avi import MjpegAviWriter, write_all
from recordings.session.model import FORMAT_VERSION, KINDS, SESSION_FILE, GroundTruth, SessionError


def ground_truth_to_toml(gt: GroundTruth, camera_ids: list[str], n: int | None = None) -> list[str]:
    """TOML lines of the [ground_truth] table (first `n` frames)."""
    n = gt.n_frames if n is None else n
    out = ["", "[ground_truth]"]
    if len(gt.placements):
        out.append(f"placements = {toml_value(gt.placements)}")
    out.append(f"frame_placement = {toml_value(gt.placement[:n])}")
    derived = np.full((n, 2), np.nan)
    on = gt.placement[:n] >= 0
    if len(gt.placements):
        derived[on] = gt.placements[gt.placement[:n][on]]
    if not np.array_equal(derived, gt.positions[:n], equal_nan=True):
        out.append(f"positions = {toml_value(gt.positions[:n])}")
    if gt.marker_height is not None:
        out.append(f"marker_height = {toml_float(gt.marker_height)}")
    if gt.marker_diameter is not None:
        out.append(f"marker_diameter = {toml_float(gt.marker_diameter)}")
    out.append(f"real_static_occluders = {toml_value(list(gt.real_static_occluders))}")
    if gt.noise_sigma_o is not None:
        out += ["", "[ground_truth.noise]", f"sigma_o = {toml_float(gt.noise_sigma_o)}",
                f"zeta = {toml_float(gt.noise_zeta)}"]
    if gt.offsets is not None:
        out += ["", "[ground_truth.offsets]"]
        out += [f"{cid} = {toml_value(gt.offsets[:n, j])}" for j, cid in enumerate(camera_ids)]
    for p in gt.people:
        out += ["", "[[ground_truth.people]]", f"diameter = {toml_float(p.diameter)}",
                f"height = {toml_float(p.height)}", f"positions = {toml_value(p.positions[:n])}"]
    return out


class _CameraSink:
    def __init__(self, folder: Path, camera_id: str, width: int, height: int, fps: float, quality: int):
        self.camera_id = camera_id
        self.width, self.height = width, height
        self.video_name = f"{camera_id}.avi"
        self.ts_name = f"{camera_id}.timestamps.txt"
        self.background_name: str | None = None
        self.video = MjpegAviWriter(folder / self.video_name, width, height, fps, quality)
        self.ts = open(folder / self.ts_name, "wb", buffering=0)
        self.last_t = -math.inf
        self.committed = 0
        self.closed = False


class SessionWriter:
    """Writes a session folder incrementally; after any interruption the folder is a valid session.

    Every `sync_every_frames` frames per camera or `sync_every_seconds` (whichever first; None
    disables that trigger) it makes the frames durable and rewrites session.toml atomically with
    `status = "recording"` and the committed counts; `close()` finishes the videos and writes
    `status = "complete"`. A killed writer therefore leaves the last checkpoint; a closed one all.
    Use as a context manager: an exception closes the session with `end_reason` saying why.

    `cameras` (id -> (width, height) in pixels) are listed from the first session.toml on, so an
    interruption before the first frame still leaves a session that reads back. A frame is written
    and closing runs under `camnet.cli.interrupts_deferred` (a command's Ctrl-C waits for them);
    closing keeps, per camera, the frames that have their timestamp and, with ground truth, the
    frames every camera has (frame indices line up with the per-frame ground truth). A bad camera
    id is a SessionError naming the folder and, as its field, the camera id.
    """

    def __init__(self, path: str | os.PathLike, *, fps: float, kind: str = "tracking",
                 scene: Scene | str | os.PathLike | None = None, quality: int = 90,
                 sync_every_frames: int | None = 30, sync_every_seconds: float | None = 1.0,
                 time_origin: float | None = None, meta: Mapping[str, Any] | None = None,
                 cameras: Mapping[str, tuple[int, int]] | None = None):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}")
        if not fps > 0:
            raise ValueError("fps must be > 0")
        self.folder = Path(path)
        if (self.folder / SESSION_FILE).exists():
            raise SessionError("already holds a session; choose another folder or delete it",
                               source=str(self.folder))
        for camera_id in cameras or {}:
            self._check_camera_id(camera_id, ())
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SessionError(f"cannot create the folder ({exc.strerror})", source=str(self.folder)) from None
        self.fps, self.kind, self.quality = float(fps), kind, int(quality)
        self.sync_every_frames, self.sync_every_seconds = sync_every_frames, sync_every_seconds
        self.time_origin = time_origin
        self.meta = dict(meta or {})
        self.ground_truth: GroundTruth | None = None
        self.end_reason: str | None = None
        self._sinks: dict[str, _CameraSink] = {}
        self._lock = threading.RLock()
        self._since_sync = 0
        self._last_sync = time.monotonic()
        self._closed = False
        self.scene_file: str | None = None
        if scene is not None:
            self.scene_file = "scene.toml"
            if isinstance(scene, Scene):
                save_scene(scene, self.folder / self.scene_file, header="scene of this recording session")
            else:
                load_scene(scene)  # refuse a bad scene before recording anything
                atomic_write_bytes(self.folder / self.scene_file, Path(scene).read_bytes())
        for camera_id, (width, height) in (cameras or {}).items():
            self._sinks[camera_id] = self._sink(camera_id, width, height)
        self._write_toml("recording")

    # -- cameras and frames
    def _check_camera_id(self, camera_id: str, known) -> None:
        try:
            validate_name(camera_id, "camera id")  # it names the camera's zenoh keys on replay
        except ProtocolError as exc:
            raise SessionError(str(exc), source=str(self.folder), field=str(camera_id)) from None
        if camera_id in known:
            raise SessionError(f"camera {camera_id!r} given twice", source=str(self.folder), field=camera_id)

    def _sink(self, camera_id: str, width: int, height: int) -> _CameraSink:
        return _CameraSink(self.folder, camera_id, int(width), int(height), self.fps, self.quality)

    def add_camera(self, camera_id: str, width: int, height: int) -> None:
        """Another camera (width x height pixels), listed in session.toml from now on."""
        with self._lock:
            self._check_camera_id(camera_id, self._sinks)
            self._sinks[camera_id] = self._sink(camera_id, width, height)
            self._write_toml("recording")

    def n_frames(self, camera_id: str) -> int:
        return self._sinks[camera_id].video.n_frames

    def write(self, camera_id: str, image: np.ndarray, timestamp: float) -> int:
        """Append one BGR frame with its capture time (seconds); returns its frame index."""
        sink = self._sinks[camera_id]
        t = float(timestamp)
        if not math.isfinite(t) or t <= sink.last_t:
            raise ValueError(f"{camera_id}: timestamp {t!r} is not after the previous one ({sink.last_t!r})")
        jpeg = sink.video.encode(image)  # encode outside the lock: cameras encode in parallel
        with self._lock, interrupts_deferred():  # a frame is its chunk and its timestamp line, or neither
            if sink.closed:
                raise ValueError(f"{camera_id} is closed")
            sink.video.write_jpeg(jpeg)
            line = f"{t:.6f}\n".encode("ascii")
            ts_end = sink.ts.tell()
            try:
                write_all(sink.ts, line)
            except OSError:
                sink.video.drop_last()
                try:
                    sink.ts.truncate(ts_end)
                    sink.ts.seek(ts_end)
                except OSError:
                    pass
                raise
            sink.last_t = t
            self._since_sync += 1
            index = sink.video.n_frames - 1
            due = (self.sync_every_frames is not None
                   and self._since_sync >= self.sync_every_frames * max(1, len(self._sinks)))
            due |= (self.sync_every_seconds is not None
                    and time.monotonic() - self._last_sync >= self.sync_every_seconds)
            if due:
                self.sync()
            return index

    def trim_to_common(self) -> int:
        """Drop each camera's last frames so that all have as many as the one with fewest (before
        close, so frame indices line up with per-frame ground truth); returns that count."""
        with self._lock:
            n = self._trim_to_common()
            self._write_toml("recording")
            return n

    def _trim_to_common(self) -> int:
        n = min((s.video.n_frames for s in self._sinks.values()), default=0)
        for sink in self._sinks.values():
            while sink.video.n_frames > n:
                sink.video.drop_last()
            keep = _ts_bytes(self.folder / sink.ts_name, n)
            sink.ts.truncate(keep)
            sink.ts.seek(keep)
            sink.committed = min(sink.committed, n)
        return n

    def set_background(self, camera_id: str, image: np.ndarray, jpeg_quality: int | None = None) -> None:
        """An image of the empty scene: PNG (lossless), or JPEG when `jpeg_quality` is given."""
        sink = self._sinks[camera_id]
        if jpeg_quality is None:
            ok, buf = cv2.imencode(".png", image)
            name = f"{camera_id}.background.png"
        else:
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality),
                                                   cv2.IMWRITE_JPEG_OPTIMIZE, 1])
            name = f"{camera_id}.background.jpg"
        if not ok:
            raise ValueError("background image encoding failed")
        atomic_write_bytes(self.folder / name, buf.tobytes())
        with self._lock:
            sink.background_name = name

    def set_ground_truth(self, gt: GroundTruth | None) -> None:
        with self._lock:
            self.ground_truth = gt

    # -- durability
    def sync(self) -> None:
        """Checkpoint: make the frames so far durable, then commit them in session.toml."""
        with self._lock:
            for s in self._sinks.values():
                if not s.closed:
                    s.committed = s.video.sync()
                    os.fsync(s.ts.fileno())
            self._write_toml("recording")
            self._since_sync = 0
            self._last_sync = time.monotonic()

    def sync_if_due(self) -> None:
        """Checkpoint when frames are pending and the interval has passed (for slow sources)."""
        with self._lock:
            if (not self._closed and self._since_sync and self.sync_every_seconds is not None
                    and time.monotonic() - self._last_sync >= self.sync_every_seconds):
                self.sync()

    def close(self, end_reason: str | None = None) -> None:
        """Finish the videos and write `status = "complete"` (a Ctrl-C meanwhile waits for it)."""
        with self._lock, interrupts_deferred():
            if self._closed:
                return
            self._closed = True
            if end_reason is not None:
                self.end_reason = end_reason
            for s in self._sinks.values():
                _drop_untimed(s, self.folder / s.ts_name)
            if self.ground_truth is not None:
                self._trim_to_common()
            for s in self._sinks.values():
                s.committed = s.video.close()
                s.ts.truncate(_ts_bytes(self.folder / s.ts_name, s.committed))
                os.fsync(s.ts.fileno())
                s.ts.close()
                s.closed = True
            self._write_toml("complete")

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close(f"error: {exc}" if isinstance(exc, (OSError, UserError)) else f"error: {exc_type.__name__}")

    def _write_toml(self, status: str) -> None:
        out = ["# camnet recording session; format: docs/recordings.md", f"format_version = {FORMAT_VERSION}",
               f'kind = "{self.kind}"', f'status = "{status}"']
        if self.end_reason:
            out.append(f"end_reason = {toml_value(self.end_reason)}")
        out.append(f"fps = {toml_float(self.fps)}")
        if self.scene_file:
            out.append(f"scene = {toml_value(self.scene_file)}")
        if self.time_origin is not None:
            out.append(f"time_origin = {toml_float(self.time_origin)}")
        if self.meta:
            out += ["", "[meta]"] + [f"{k} = {toml_value(v)}" for k, v in self.meta.items()]
        sinks = list(self._sinks.values())
        for s in sinks:
            out += ["", "[[cameras]]", f'id = "{s.camera_id}"', f'video = "{s.video_name}"',
                    f'timestamps = "{s.ts_name}"', f"n_frames = {s.committed}", f"width = {s.width}",
                    f"height = {s.height}"]
            if s.background_name:
                out.append(f'background = "{s.background_name}"')
        if self.ground_truth is not None and sinks:
            n = min(min(s.committed for s in sinks), self.ground_truth.n_frames)
            out += ground_truth_to_toml(self.ground_truth, [s.camera_id for s in sinks], n)
        atomic_write_text(self.folder / SESSION_FILE, "\n".join(out) + "\n")


def _drop_untimed(sink: _CameraSink, ts_path: Path) -> None:
    """Drop the last video frames that have no timestamp line (a write cut between the two)."""
    lines = ts_path.read_bytes().count(b"\n")
    while sink.video.n_frames > lines:
        sink.video.drop_last()


def _ts_bytes(path: Path, n: int) -> int:
    """Byte length of the first n lines of a timestamp file."""
    data = path.read_bytes()
    pos = 0
    for _ in range(n):
        pos = data.index(b"\n", pos) + 1
    return pos
