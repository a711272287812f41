"""The recording format (docs/recordings.md): one module owns reading, validating and writing it.

A session is a folder holding `session.toml`, one MJPEG AVI per camera, one timestamp file per
camera (one capture time per line, seconds), optional background images and, usually, the scene
file. `SessionWriter` checkpoints so that an interrupted recording is still a valid session;
`load_session` validates everything a replay relies on and raises a one-line `SessionError`.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

import cv2
import numpy as np

from camnet.files import atomic_write_bytes, atomic_write_text
from camnet.errors import UserError, read_user_toml
from camnet.fields import FieldReader, shape_str
from camnet.scene import Scene, load_scene, save_scene, scene_from_dict

from camnet.protocol import ProtocolError, validate_name
from recordings.avi import MjpegAviWriter, read_frame_bytes, scan_avi, write_all

FORMAT_VERSION = 1
SESSION_FILE = "session.toml"
KINDS = ("tracking", "placements", "calibration")
STATUSES = ("complete", "recording")


class SessionError(UserError):
    """A session that cannot be used: names the file, the key and the reason, in one line."""


# ---------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class CameraRecording:
    camera_id: str
    video: Path  # absolute path of the camera's video
    n_frames: int
    timestamps: np.ndarray  # (n_frames,) capture times, seconds from the session's time origin, increasing
    background: Path | None = None  # an image of the empty scene, if recorded
    width: int = 0  # pixels
    height: int = 0


@dataclass(frozen=True)
class Person:
    """A walking person rendered into a synthetic session: a vertical cylinder (scene units)."""

    positions: np.ndarray  # (F, 2) floor position per frame, NaN while outside the room
    diameter: float
    height: float


@dataclass(frozen=True)
class GroundTruth:
    """Where the target really was, per frame (frame indices are common to all cameras)."""

    positions: np.ndarray  # (F, 2) target floor position, scene units, NaN where unknown / absent
    placement: np.ndarray  # (F,) int, index into `placements`, -1 = none (background, between placements)
    placements: np.ndarray  # (P, 2) the placements' floor positions (empty (0, 2) for a free trajectory)
    marker_height: float | None = None  # centre of the marker above the floor, scene units
    marker_diameter: float | None = None  # scene units
    noise_sigma_o: float | None = None  # synthetic measurement noise injected per camera (paper's model)
    noise_zeta: float | None = None
    offsets: np.ndarray | None = None  # (F, C) injected lateral offset along a_i per camera, scene units
    people: tuple[Person, ...] = ()
    real_static_occluders: tuple[int, ...] = ()  # scene static occluders physically in the footage

    @property
    def n_frames(self) -> int:
        return len(self.placement)

    @staticmethod
    def from_placements(placements: np.ndarray, frame_placement: np.ndarray, **extra: Any) -> "GroundTruth":
        """Ground truth of a placements/calibration session: positions follow the placement index."""
        placements = np.asarray(placements, float).reshape(-1, 2)
        placement = np.asarray(frame_placement, np.int64)
        positions = np.full((len(placement), 2), np.nan)
        on = placement >= 0
        positions[on] = placements[placement[on]]
        return GroundTruth(positions, placement, placements, **extra)


@dataclass(frozen=True)
class Session:
    path: Path  # the session folder
    format_version: int
    scene: Scene | None
    fps: float  # nominal frame rate
    cameras: tuple[CameraRecording, ...]
    ground_truth: GroundTruth | None
    kind: str  # "tracking" | "placements" | "calibration"
    status: str = "complete"  # "recording": the writer was stopped hard; the committed frames are valid
    end_reason: str | None = None
    time_origin: float | None = None  # Unix time of timestamp 0, when recorded live
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(c.camera_id for c in self.cameras)

    def camera(self, camera_id: str) -> CameraRecording:
        for c in self.cameras:
            if c.camera_id == camera_id:
                return c
        raise SessionError(f"no camera {camera_id!r} in the session (has {', '.join(self.camera_ids)})",
                           source=str(self.path / SESSION_FILE), field="cameras")

    @property
    def n_frames(self) -> int:
        """Frames per camera when every camera has the same count (always true with ground truth)."""
        counts = {c.n_frames for c in self.cameras}
        if len(counts) != 1:
            raise SessionError("cameras have different frame counts", source=str(self.path / SESSION_FILE),
                               field="cameras")
        return counts.pop()


# ---------------------------------------------------------------------------- reading


class _Check(FieldReader):
    """The scene file's TOML checks, failing with SessionError; arrays may hold NaN, paths stay inside the folder."""

    def fail(self, key: str, reason: str) -> SessionError:
        return SessionError(reason, source=self.source, field=key)

    def array(self, value: Any, key: str, shape: tuple[int | None, ...], allow_nan: bool = False) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, "must be a numeric array") from None
        if arr.size == 0 and len(shape) == 2 and shape[1] is not None:
            arr = arr.reshape(0, shape[1])
        if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
            raise self.fail(key, f"must have shape {shape_str(shape)}, got {list(arr.shape)}")
        bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
        if bad.any():
            raise self.fail(key, f"holds a non-finite value at index {np.argwhere(bad)[0].tolist()}")
        return arr

    def relpath(self, folder: Path, value: Any, key: str, must_exist: bool = True) -> Path:
        name = self.string(value, key)
        p = Path(name)
        if p.is_absolute() or ".." in p.parts:
            raise self.fail(key, f"must be a path inside the session folder, got {name!r}")
        full = folder / p
        if must_exist and not full.is_file():
            raise self.fail(key, f"{full} is missing")
        return full


_TOP_KEYS = ("format_version", "kind", "status", "end_reason", "fps", "scene", "time_origin", "meta", "cameras",
             "ground_truth")
_CAMERA_KEYS = ("id", "video", "timestamps", "n_frames", "width", "height", "background")
_GT_KEYS = ("placements", "frame_placement", "positions", "marker_height", "marker_diameter", "noise", "offsets",
            "people",
            "real_static_occluders")


def load_session(path: str | os.PathLike, check_videos: bool = True) -> Session:
    """Read and validate a session folder (or its session.toml); raises SessionError in one line.

    `check_videos` walks each AVI's chunks (no decoding, but the last frame is decoded) to catch
    a truncated or mismatched video; turn it off only where speed matters and the data is trusted.
    """
    path = Path(path)
    folder = path.parent if path.name == SESSION_FILE else path
    toml_path = folder / SESSION_FILE
    source = str(toml_path)
    c = _Check(source)
    if not folder.is_dir():
        raise SessionError("no such session folder", source=str(folder))
    data = read_user_toml(toml_path, SessionError, missing="no such file (not a session folder?)")

    c.keys(data, "", _TOP_KEYS)
    version = c.integer(c.require(data, "", "format_version"), "format_version", minimum=1)
    if version > FORMAT_VERSION:
        raise c.fail("format_version", f"is {version}, this camnet reads format {FORMAT_VERSION} (upgrade camnet)")
    kind = c.string(c.require(data, "", "kind"), "kind", KINDS)
    status = c.string(data.get("status", "complete"), "status", STATUSES)
    end_reason = c.string(data["end_reason"], "end_reason") if "end_reason" in data else None
    fps = c.number(c.require(data, "", "fps"), "fps", positive=True)
    time_origin = c.number(data["time_origin"], "time_origin") if "time_origin" in data else None
    meta = dict(c.table(data.get("meta", {}), "meta"))

    scene = None
    if "scene" in data:
        s = data["scene"]
        if isinstance(s, str):
            scene = load_scene(c.relpath(folder, s, "scene"))
        else:
            scene = scene_from_dict(c.table(s, "scene"), f"{source}: scene")

    cams_data = c.require(data, "", "cameras")
    if not isinstance(cams_data, list) or not cams_data:
        raise c.fail("cameras", "must be a non-empty array of tables ([[cameras]])")
    cameras = []
    seen: dict[str, int] = {}
    for i, cd in enumerate(cams_data):
        key = f"cameras[{i}]"
        cameras.append(_read_camera(c, folder, c.table(cd, key), key, status, check_videos))
        cid = cameras[-1].camera_id
        if cid in seen:
            raise c.fail(f"{key}.id", f"duplicate camera id {cid!r} (also cameras[{seen[cid]}])")
        seen[cid] = i
        if scene is not None and cid not in scene.camera_ids:
            raise c.fail(f"{key}.id", f"camera {cid!r} is not in the scene {scene.source}")
        if scene is not None:
            intr = scene.cameras[scene.camera_index([cid])[0]].intrinsics
            rec = cameras[-1]
            if intr is not None and (intr.width, intr.height) != (rec.width, rec.height):
                raise c.fail(f"{key}.width", f"the video is {rec.width}x{rec.height} but the scene's intrinsics of "
                                             f"{cid!r} are for {intr.width}x{intr.height} images")

    gt = None
    if "ground_truth" in data:
        gt = _read_ground_truth(c, c.table(data["ground_truth"], "ground_truth"), cameras, scene)
        counts = {cam.n_frames for cam in cameras}
        if status == "recording":
            # Stopped hard: keep the frames every camera and the ground truth have.
            n = min(min(counts), gt.n_frames)
            cameras = [_cut(cam, n) for cam in cameras]
            gt = _cut_gt(gt, n)
        elif counts != {gt.n_frames}:
            bad = next(i for i, cam in enumerate(cameras) if cam.n_frames != gt.n_frames)
            raise c.fail(f"cameras[{bad}].n_frames",
                         f"is {cameras[bad].n_frames} but the ground truth has {gt.n_frames} frames")
    return Session(folder, version, scene, fps, tuple(cameras), gt, kind, status, end_reason, time_origin, meta)


def _cut(cam: CameraRecording, n: int) -> CameraRecording:
    if cam.n_frames == n:
        return cam
    return CameraRecording(cam.camera_id, cam.video, n, cam.timestamps[:n], cam.background, cam.width, cam.height)


def _cut_gt(gt: GroundTruth, n: int) -> GroundTruth:
    return GroundTruth(gt.positions[:n], gt.placement[:n], gt.placements, gt.marker_height, gt.marker_diameter,
                       gt.noise_sigma_o,
                       gt.noise_zeta, None if gt.offsets is None else gt.offsets[:n],
                       tuple(Person(p.positions[:n], p.diameter, p.height) for p in gt.people),
                       gt.real_static_occluders)


def _read_camera(c: _Check, folder: Path, d: Mapping[str, Any], key: str, status: str,
                 check_videos: bool) -> CameraRecording:
    c.keys(d, key, _CAMERA_KEYS)
    cid = c.string(c.require(d, key, "id"), f"{key}.id")
    video = c.relpath(folder, c.require(d, key, "video"), f"{key}.video")
    n = c.integer(c.require(d, key, "n_frames"), f"{key}.n_frames", minimum=0)
    width = c.integer(c.require(d, key, "width"), f"{key}.width", minimum=1)
    height = c.integer(c.require(d, key, "height"), f"{key}.height", minimum=1)
    ts_path = c.relpath(folder, c.require(d, key, "timestamps"), f"{key}.timestamps")
    timestamps = _read_timestamps(c, ts_path, n, status, f"{key}.timestamps")
    background = None
    if "background" in d:
        background = c.relpath(folder, d["background"], f"{key}.background")
        if check_videos:
            img = cv2.imread(str(background), cv2.IMREAD_COLOR)
            if img is None:
                raise c.fail(f"{key}.background", f"{background} is not a readable image")
            if img.shape[:2] != (height, width):
                raise c.fail(f"{key}.background",
                             f"{background} is {img.shape[1]}x{img.shape[0]}, the video is {width}x{height}")
    if check_videos:
        _check_video(c, video, n, width, height, status, f"{key}.video")
    return CameraRecording(cid, video, n, timestamps, background, width, height)


def _read_timestamps(c: _Check, path: Path, n: int, status: str, key: str) -> np.ndarray:
    try:
        lines = path.read_text(encoding="ascii").split("\n")
    except (OSError, UnicodeDecodeError) as exc:
        raise c.fail(key, f"cannot read {path} ({exc})") from None
    if lines and lines[-1] == "":
        lines.pop()
    if len(lines) < n or (status == "complete" and len(lines) != n):
        raise c.fail(key, f"{path} has {len(lines)} timestamps, n_frames = {n}")
    out = np.empty(n)
    for i in range(n):
        try:
            out[i] = float(lines[i])
        except ValueError:
            raise c.fail(key, f"{path} line {i + 1}: not a number: {lines[i][:30]!r}") from None
        if not math.isfinite(out[i]):
            raise c.fail(key, f"{path} line {i + 1}: timestamp is {lines[i].strip()}")
        if i and out[i] <= out[i - 1]:
            raise c.fail(key, f"{path} line {i + 1}: timestamp {out[i]:.6f} s is not after the previous "
                              f"({out[i - 1]:.6f} s): timestamps must increase")
    return out


def _check_video(c: _Check, video: Path, n: int, width: int, height: int, status: str, key: str) -> None:
    if video.stat().st_size == 0:
        raise c.fail(key, f"{video} is empty")
    if video.suffix.lower() == ".avi":
        try:
            scan = scan_avi(video)
        except ValueError as exc:
            raise c.fail(key, f"{video}: {exc}") from None
        have = len(scan.frames)
        if have < n:
            raise c.fail(key, f"{video} is truncated: it holds {have} whole frames, n_frames = {n}")
        if have > n and status == "complete":
            raise c.fail(key, f"frame-count mismatch: {video} holds {have} frames, n_frames = {n}")
        if (scan.width, scan.height) != (width, height):
            raise c.fail(key, f"{video} is {scan.width}x{scan.height}, session.toml says {width}x{height}")
        if n:
            off, length = scan.frames[n - 1]
            img = cv2.imdecode(np.frombuffer(read_frame_bytes(video, off, length), np.uint8), cv2.IMREAD_COLOR)
            if img is None or img.shape[:2] != (height, width):
                raise c.fail(key, f"{video}: frame {n - 1} does not decode to a {width}x{height} image")
        return
    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise c.fail(key, f"{video}: OpenCV cannot open it")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if count > 0 and (count < n or (count > n and status == "complete")):
            raise c.fail(key, f"frame-count mismatch: {video} holds {count} frames, n_frames = {n}")
    finally:
        cap.release()


def _read_ground_truth(c: _Check, d: Mapping[str, Any], cameras: list[CameraRecording],
                       scene: Scene | None) -> GroundTruth:
    k = "ground_truth"
    c.keys(d, k, _GT_KEYS)
    placements = c.array(d.get("placements", []), f"{k}.placements", (None, 2))
    positions = None
    if "positions" in d:
        positions = c.array(d["positions"], f"{k}.positions", (None, 2), allow_nan=True)
    if "frame_placement" in d:
        fp = d["frame_placement"]
        if not isinstance(fp, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in fp):
            raise c.fail(f"{k}.frame_placement", "must be an array of integers")
        placement = np.asarray(fp, dtype=np.int64)
        bad = (placement < -1) | (placement >= len(placements))
        if bad.any():
            i = int(np.argmax(bad))
            raise c.fail(f"{k}.frame_placement", f"frame {i}: placement {placement[i]} is not -1 or an index "
                                                 f"into placements (0..{len(placements) - 1})")
    elif positions is not None:
        placement = np.full(len(positions), -1, dtype=np.int64)
    else:
        raise c.fail(f"{k}.frame_placement", "missing (give frame_placement with placements, or positions)")
    if positions is None:
        positions = np.full((len(placement), 2), np.nan)
        on = placement >= 0
        positions[on] = placements[placement[on]]
    elif len(positions) != len(placement):
        raise c.fail(f"{k}.positions", f"has {len(positions)} frames, frame_placement has {len(placement)}")
    F = len(placement)
    mh = c.number(d["marker_height"], f"{k}.marker_height", positive=True) if "marker_height" in d else None
    md = c.number(d["marker_diameter"], f"{k}.marker_diameter", positive=True) if "marker_diameter" in d else None
    sig = zeta = None
    if "noise" in d:
        nd = c.table(d["noise"], f"{k}.noise")
        c.keys(nd, f"{k}.noise", ("sigma_o", "zeta"))
        sig = c.number(c.require(nd, f"{k}.noise", "sigma_o"), f"{k}.noise.sigma_o", nonneg=True)
        zeta = c.number(c.require(nd, f"{k}.noise", "zeta"), f"{k}.noise.zeta", nonneg=True)
    offsets = None
    if "offsets" in d:
        od = c.table(d["offsets"], f"{k}.offsets")
        ids = [cam.camera_id for cam in cameras]
        c.keys(od, f"{k}.offsets", tuple(ids))
        offsets = np.zeros((F, len(ids)))
        for j, cid in enumerate(ids):
            offsets[:, j] = c.array(c.require(od, f"{k}.offsets", cid), f"{k}.offsets.{cid}", (F,))
    people = []
    pl = d.get("people", [])
    if not isinstance(pl, list):
        raise c.fail(f"{k}.people", "must be an array of tables ([[ground_truth.people]])")
    for i, pd in enumerate(pl):
        pk = f"{k}.people[{i}]"
        pd = c.table(pd, pk)
        c.keys(pd, pk, ("positions", "diameter", "height"))
        people.append(Person(c.array(c.require(pd, pk, "positions"), f"{pk}.positions", (F, 2), allow_nan=True),
                             c.number(c.require(pd, pk, "diameter"), f"{pk}.diameter", positive=True),
                             c.number(c.require(pd, pk, "height"), f"{pk}.height", positive=True)))
    real = d.get("real_static_occluders", [])
    if not isinstance(real, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in real):
        raise c.fail(f"{k}.real_static_occluders", "must be an array of integers")
    n_static = len(scene.static_occluders) if scene is not None else 0
    for v in real:
        if not 0 <= v < n_static:
            raise c.fail(f"{k}.real_static_occluders", f"{v} is not an index into the scene's {n_static} "
                                                       "static occluders")
    return GroundTruth(positions, placement, placements, mh, md, sig, zeta, offsets, tuple(people), tuple(real))


# ---------------------------------------------------------------------------- frames


def iter_frames(session: Session, camera_id: str, start: int = 0,
                stop: int | None = None) -> Iterator[tuple[int, float, np.ndarray]]:
    """Yield (frame index, timestamp [s], BGR image) of one camera, decoded by OpenCV (FFmpeg)."""
    cam = session.camera(camera_id)
    stop = cam.n_frames if stop is None else min(stop, cam.n_frames)
    cap = cv2.VideoCapture(str(cam.video), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            raise SessionError(f"OpenCV cannot open {cam.video}", source=str(session.path / SESSION_FILE),
                               field=f"cameras.{camera_id}.video")
        if start:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
        for i in range(start, stop):
            ok, img = cap.read()
            if not ok:
                raise SessionError(f"{cam.video} ends at frame {i}, n_frames = {cam.n_frames}",
                                   source=str(session.path / SESSION_FILE), field=f"cameras.{camera_id}.video")
            yield i, float(cam.timestamps[i]), img
    finally:
        cap.release()


def read_background(session: Session, camera_id: str) -> np.ndarray | None:
    cam = session.camera(camera_id)
    return None if cam.background is None else cv2.imread(str(cam.background), cv2.IMREAD_COLOR)


# ---------------------------------------------------------------------------- writing


def _fmt(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return _fmt(v)
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def ground_truth_to_toml(gt: GroundTruth, camera_ids: list[str], n: int | None = None) -> list[str]:
    """TOML lines of the [ground_truth] table (first `n` frames)."""
    n = gt.n_frames if n is None else n
    out = ["", "[ground_truth]"]
    if len(gt.placements):
        out.append(f"placements = {_toml_value(gt.placements)}")
    out.append(f"frame_placement = {_toml_value(gt.placement[:n])}")
    derived = np.full((n, 2), np.nan)
    on = gt.placement[:n] >= 0
    if len(gt.placements):
        derived[on] = gt.placements[gt.placement[:n][on]]
    if not np.array_equal(derived, gt.positions[:n], equal_nan=True):
        out.append(f"positions = {_toml_value(gt.positions[:n])}")
    if gt.marker_height is not None:
        out.append(f"marker_height = {_fmt(gt.marker_height)}")
    if gt.marker_diameter is not None:
        out.append(f"marker_diameter = {_fmt(gt.marker_diameter)}")
    out.append(f"real_static_occluders = {_toml_value(list(gt.real_static_occluders))}")
    if gt.noise_sigma_o is not None:
        out += ["", "[ground_truth.noise]", f"sigma_o = {_fmt(gt.noise_sigma_o)}", f"zeta = {_fmt(gt.noise_zeta)}"]
    if gt.offsets is not None:
        out += ["", "[ground_truth.offsets]"]
        out += [f"{cid} = {_toml_value(gt.offsets[:n, j])}" for j, cid in enumerate(camera_ids)]
    for p in gt.people:
        out += ["", "[[ground_truth.people]]", f"diameter = {_fmt(p.diameter)}", f"height = {_fmt(p.height)}",
                f"positions = {_toml_value(p.positions[:n])}"]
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
    """

    def __init__(self, path: str | os.PathLike, *, fps: float, kind: str = "tracking",
                 scene: Scene | str | os.PathLike | None = None, quality: int = 90,
                 sync_every_frames: int | None = 30, sync_every_seconds: float | None = 1.0,
                 time_origin: float | None = None, meta: Mapping[str, Any] | None = None):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}")
        if not fps > 0:
            raise ValueError("fps must be > 0")
        self.folder = Path(path)
        if (self.folder / SESSION_FILE).exists():
            raise SessionError("already holds a session; choose another folder or delete it",
                               source=str(self.folder))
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
        self._write_toml("recording")

    # -- cameras and frames
    def add_camera(self, camera_id: str, width: int, height: int) -> None:
        try:
            validate_name(camera_id, "camera id")  # it names the camera's zenoh keys on replay
        except ProtocolError as exc:
            raise SessionError(str(exc), source="--camera") from None
        with self._lock:
            if camera_id in self._sinks:
                raise SessionError(f"camera {camera_id!r} given twice", source="--camera")
            self._sinks[camera_id] = _CameraSink(self.folder, camera_id, int(width), int(height), self.fps,
                                                 self.quality)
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
        with self._lock:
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
            n = min((s.video.n_frames for s in self._sinks.values()), default=0)
            for sink in self._sinks.values():
                while sink.video.n_frames > n:
                    sink.video.drop_last()
                keep = _ts_bytes(self.folder / sink.ts_name, n)
                sink.ts.truncate(keep)
                sink.ts.seek(keep)
                sink.committed = min(sink.committed, n)
            self._write_toml("recording")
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
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if end_reason is not None:
                self.end_reason = end_reason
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
            out.append(f"end_reason = {_toml_value(self.end_reason)}")
        out.append(f"fps = {_fmt(self.fps)}")
        if self.scene_file:
            out.append(f"scene = {_toml_value(self.scene_file)}")
        if self.time_origin is not None:
            out.append(f"time_origin = {_fmt(self.time_origin)}")
        if self.meta:
            out += ["", "[meta]"] + [f"{k} = {_toml_value(v)}" for k, v in self.meta.items()]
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


def _ts_bytes(path: Path, n: int) -> int:
    """Byte length of the first n lines of a timestamp file."""
    data = path.read_bytes()
    pos = 0
    for _ in range(n):
        pos = data.index(b"\n", pos) + 1
    return pos


# ---------------------------------------------------------------------------- CLI


def describe(session: Session) -> str:
    """A few human lines about a session."""
    lines = [f"{session.path}: {session.kind} session, format {session.format_version}, {session.status}"
             + (f" ({session.end_reason})" if session.end_reason else "") + f", {session.fps:g} fps"]
    if session.scene is not None:
        lines.append(f"  scene: {session.scene.source} ({len(session.scene.cameras)} cameras, {session.scene.units})")
    for c in session.cameras:
        span = f"{c.timestamps[-1] - c.timestamps[0]:.2f} s" if c.n_frames > 1 else "-"
        lines.append(f"  {c.camera_id}: {c.n_frames} frames {c.width}x{c.height}, {span}, {c.video.name}"
                     + (f", background {c.background.name}" if c.background else ""))
    gt = session.ground_truth
    if gt is not None:
        lines.append(f"  ground truth: {gt.n_frames} frames, {len(gt.placements)} placements, "
                     f"{int(np.isfinite(gt.positions).all(1).sum())} frames with the target"
                     + (f", {len(gt.people)} people" if gt.people else "")
                     + (f", noise sigma_o={gt.noise_sigma_o:g} zeta={gt.noise_zeta:g}" if gt.noise_sigma_o is not None
                        else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m recordings.session",
                                description="Validate session folders and describe them (exit 2 on the first bad one).")
    p.add_argument("sessions", nargs="+", metavar="DIR")
    args = p.parse_args(argv)
    for path in args.sessions:
        print(describe(load_session(path)))
    return 0


if __name__ == "__main__":
    import sys

    from camnet.errors import run_cli

    sys.exit(run_cli(main))
