"""Reading a session: `load_session` validates every key, file, timestamp and video a replay relies
on and raises a one-line `SessionError`; `iter_frames` decodes a camera's frames."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterator, Mapping

import cv2
import numpy as np

from camnet.errors import read_user_toml
from camnet.fields import FieldReader, shape_str
from camnet.protocol import ProtocolError, validate_name
from camnet.scene import Scene, load_scene, scene_from_dict
from camnet.scene import METRES_PER_UNIT
from recordings.avi import read_frame_bytes, scan_avi
from camnet.images import MAX_IMAGE_SIDE, budget_reason, check_image
from recordings.session.model import (FORMAT_VERSION, KINDS, MAX_FPS, MAX_FRAMES, MAX_MARKER_M, MAX_TIME_ORIGIN,
                                      SESSION_FILE, STATUSES, CameraRecording, GroundTruth, Person, Session,
                                      SessionError)


class _Check(FieldReader):
    """The scene file's TOML checks, failing with SessionError; arrays may hold NaN, paths stay inside the folder."""

    def fail(self, key: str, reason: str) -> SessionError:
        return SessionError(reason, source=self.source, field=key)

    def array(self, value: Any, key: str, shape: tuple[int | None, ...], allow_nan: bool = False) -> np.ndarray:
        bad = _not_a_number(value)
        if bad is not None:  # numpy would read true as 1.0 and "2.5" as 2.5: a silent change of value
            raise self.fail(key, f"must be a numeric array of shape {shape_str(shape)}, holds {bad!r}")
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


def _not_a_number(value: Any) -> Any:
    """The first element of a (nested) array that is not an int or float, or None."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, list):
            stack.extend(v)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            return v
    return None


_TOP_KEYS = ("format_version", "kind", "status", "end_reason", "fps", "scene", "time_origin", "meta", "cameras",
             "ground_truth", "repair")
_REPAIR_KEYS = ("previous_status", "recovered_frames", "time")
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
    fps = c.number(c.require(data, "", "fps"), "fps", positive=True, maximum=MAX_FPS)
    time_origin = None
    if "time_origin" in data:
        time_origin = c.number(data["time_origin"], "time_origin", minimum=0, maximum=MAX_TIME_ORIGIN)
    meta = _read_meta(c, data.get("meta", {}))
    repair = _read_repair(c, data["repair"], status) if "repair" in data else {}

    scene = _read_scene(c, folder, data["scene"]) if "scene" in data else None
    cameras = _read_cameras(c, folder, c.require(data, "", "cameras"), scene, status, check_videos)
    gt = None
    if "ground_truth" in data:
        gt = _read_ground_truth(c, c.table(data["ground_truth"], "ground_truth"), cameras, scene)
        cameras, gt = _line_up(c, cameras, gt, status)
    return Session(folder, version, scene, fps, tuple(cameras), gt, kind, status, end_reason, time_origin, meta,
                   repair)


def _read_meta(c: _Check, value: Any) -> dict[str, Any]:
    """[meta]: free-form strings, booleans and finite numbers (or arrays of them)."""
    meta = dict(c.table(value, "meta"))
    for k, v in meta.items():
        items = v if isinstance(v, list) else [v]
        for item in items:
            if isinstance(item, float) and not math.isfinite(item):
                raise c.fail(f"meta.{k}", f"must be finite, got {item!r}")
            if not isinstance(item, (str, int, float, bool)):
                raise c.fail(f"meta.{k}", f"must be a string, a number or an array of them, got {item!r}")
    return meta


def _read_repair(c: _Check, value: Any, status: str) -> dict[str, Any]:
    """[repair], written by `repair_session`: only in a repaired session."""
    d = c.table(value, "repair")
    c.keys(d, "repair", _REPAIR_KEYS)
    if status != "repaired":
        raise c.fail("repair", f'only a "repaired" session has one (status is {status!r})')
    out: dict[str, Any] = {}
    if "previous_status" in d:
        out["previous_status"] = c.string(d["previous_status"], "repair.previous_status", ("recording", "repaired"))
    if "recovered_frames" in d:
        out["recovered_frames"] = c.integer(d["recovered_frames"], "repair.recovered_frames", minimum=0)
    if "time" in d:
        out["time"] = c.number(d["time"], "repair.time", minimum=0, maximum=MAX_TIME_ORIGIN)
    return out


def _read_scene(c: _Check, folder: Path, s: Any) -> Scene:
    """The session's scene: a file in the folder, or inline as a table."""
    if isinstance(s, str):
        return load_scene(c.relpath(folder, s, "scene"))
    return scene_from_dict(c.table(s, "scene"), f"{c.source}: scene")


def _read_cameras(c: _Check, folder: Path, cams_data: Any, scene: Scene | None, status: str,
                  check_videos: bool) -> list[CameraRecording]:
    """[[cameras]]: unique ids, each a camera of the scene with the scene's image size."""
    if not isinstance(cams_data, list) or not cams_data:
        raise c.fail("cameras", "must be a non-empty array of tables ([[cameras]])")
    cameras = []
    seen: dict[str, int] = {}
    for i, cd in enumerate(cams_data):
        key = f"cameras[{i}]"
        rec = _read_camera(c, folder, c.table(cd, key), key, status, check_videos)
        cameras.append(rec)
        cid = rec.camera_id
        if cid in seen:
            raise c.fail(f"{key}.id", f"duplicate camera id {cid!r} (also cameras[{seen[cid]}])")
        seen[cid] = i
        if scene is not None:
            _check_scene_camera(c, scene, rec, key)
    return cameras


def _check_scene_camera(c: _Check, scene: Scene, rec: CameraRecording, key: str) -> None:
    cid = rec.camera_id
    if cid not in scene.camera_ids:
        raise c.fail(f"{key}.id", f"camera {cid!r} is not in the scene {scene.source}")
    intr = scene.cameras[scene.camera_index([cid])[0]].intrinsics
    if intr is not None and (intr.width, intr.height) != (rec.width, rec.height):
        raise c.fail(f"{key}.width", f"the video is {rec.width}x{rec.height} but the scene's intrinsics of "
                                     f"{cid!r} are for {intr.width}x{intr.height} images")


def _line_up(c: _Check, cameras: list[CameraRecording], gt: GroundTruth,
             status: str) -> tuple[list[CameraRecording], GroundTruth]:
    """Every camera has the ground truth's frames; a "recording" session is cut to the common ones."""
    counts = {cam.n_frames for cam in cameras}
    if status != "complete":
        # Stopped hard: keep the frames every camera and the ground truth have.
        n = min(min(counts), gt.n_frames)
        return [_cut(cam, n) for cam in cameras], _cut_gt(gt, n)
    if counts != {gt.n_frames}:
        bad = next(i for i, cam in enumerate(cameras) if cam.n_frames != gt.n_frames)
        raise c.fail(f"cameras[{bad}].n_frames",
                     f"is {cameras[bad].n_frames} but the ground truth has {gt.n_frames} frames")
    return cameras, gt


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
    try:
        validate_name(cid, "camera id")  # it names the camera's zenoh keys on replay (as the writer checks)
    except ProtocolError as exc:
        raise c.fail(f"{key}.id", str(exc)) from None
    video = c.relpath(folder, c.require(d, key, "video"), f"{key}.video")
    n = c.integer(c.require(d, key, "n_frames"), f"{key}.n_frames", minimum=0, maximum=MAX_FRAMES)
    width = c.integer(c.require(d, key, "width"), f"{key}.width", minimum=1, maximum=MAX_IMAGE_SIDE)
    height = c.integer(c.require(d, key, "height"), f"{key}.height", minimum=1, maximum=MAX_IMAGE_SIDE)
    reason = budget_reason(width, height)
    if reason:
        raise c.fail(f"{key}.height", reason)
    ts_path = c.relpath(folder, c.require(d, key, "timestamps"), f"{key}.timestamps")
    timestamps = _read_timestamps(c, ts_path, n, status, f"{key}.timestamps")
    background = None
    if "background" in d:
        background = c.relpath(folder, d["background"], f"{key}.background")
        if check_videos:
            check_image(background, SessionError, source=c.source, field=f"{key}.background")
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
    placement, positions = _read_frames(c, d, k, placements)
    if scene is not None:
        _inside_room(c, scene, placements, f"{k}.placements")
        _inside_room(c, scene, positions, f"{k}.positions")
    F = len(placement)
    # Lengths a room can hold: at most MAX_MARKER_M metres in the scene's units (unbounded without a scene).
    top = MAX_MARKER_M / METRES_PER_UNIT[scene.units] if scene is not None else None
    mh = md = sig = zeta = None
    if "marker_height" in d:
        mh = c.number(d["marker_height"], f"{k}.marker_height", positive=True, maximum=top)
    if "marker_diameter" in d:
        md = c.number(d["marker_diameter"], f"{k}.marker_diameter", positive=True, maximum=top)
    if "noise" in d:
        nd = c.table(d["noise"], f"{k}.noise")
        c.keys(nd, f"{k}.noise", ("sigma_o", "zeta"))
        sig = c.number(c.require(nd, f"{k}.noise", "sigma_o"), f"{k}.noise.sigma_o", nonneg=True, maximum=top)
        # zeta = 1 is a standard deviation as large as the distance itself: no detector is that bad.
        zeta = c.number(c.require(nd, f"{k}.noise", "zeta"), f"{k}.noise.zeta", nonneg=True, maximum=1.0)
    offsets = _read_offsets(c, d["offsets"], f"{k}.offsets", cameras, F) if "offsets" in d else None
    people = _read_people(c, d.get("people", []), f"{k}.people", F, top)
    real = _read_real(c, d.get("real_static_occluders", []), f"{k}.real_static_occluders", scene)
    return GroundTruth(positions, placement, placements, mh, md, sig, zeta, offsets, people, real)


def _read_frames(c: _Check, d: Mapping[str, Any], k: str, placements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frame_placement (F,), positions (F, 2)): either may be derived from the other."""
    positions = None
    if "positions" in d:
        positions = c.array(d["positions"], f"{k}.positions", (None, 2), allow_nan=True)
    if "frame_placement" in d:
        placement = _read_placement(c, d["frame_placement"], f"{k}.frame_placement", len(placements))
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
    return placement, positions


def _read_placement(c: _Check, fp: Any, key: str, n_placements: int) -> np.ndarray:
    if not isinstance(fp, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in fp):
        raise c.fail(key, "must be an array of integers")
    placement = np.asarray(fp, dtype=np.int64)
    bad = (placement < -1) | (placement >= n_placements)
    if bad.any():
        i = int(np.argmax(bad))
        raise c.fail(key, f"frame {i}: placement {placement[i]} is not -1 or an index "
                          f"into placements (0..{n_placements - 1})")
    return placement


def _read_offsets(c: _Check, value: Any, key: str, cameras: list[CameraRecording], F: int) -> np.ndarray:
    od = c.table(value, key)
    ids = [cam.camera_id for cam in cameras]
    c.keys(od, key, tuple(ids))
    offsets = np.zeros((F, len(ids)))
    for j, cid in enumerate(ids):
        offsets[:, j] = c.array(c.require(od, key, cid), f"{key}.{cid}", (F,))
    return offsets


def _inside_room(c: _Check, scene: Scene, points: np.ndarray, key: str) -> None:
    """Every known floor point inside the scene's room (within 1 % of its size): a point outside
    is a typo or a unit mix-up, and calibration would fit it silently."""
    known = np.all(np.isfinite(points), axis=1)
    with np.errstate(over="ignore", invalid="ignore"):  # 1e300 is simply outside
        outside = known & ~scene.room.contains(np.where(known[:, None], points, 0.0).reshape(-1, 2), tolerance=1e-2)
    if outside.any():
        i = int(np.argmax(outside))
        raise c.fail(key, f"[{i}] = {points[i].tolist()} is outside the room of the scene ({scene.units})")


def _read_people(c: _Check, pl: Any, key: str, F: int, top: float | None) -> tuple[Person, ...]:
    if not isinstance(pl, list):
        raise c.fail(key, "must be an array of tables ([[ground_truth.people]])")
    people = []
    for i, pd in enumerate(pl):
        pk = f"{key}[{i}]"
        pd = c.table(pd, pk)
        c.keys(pd, pk, ("positions", "diameter", "height"))
        people.append(Person(c.array(c.require(pd, pk, "positions"), f"{pk}.positions", (F, 2), allow_nan=True),
                             c.number(c.require(pd, pk, "diameter"), f"{pk}.diameter", positive=True, maximum=top),
                             c.number(c.require(pd, pk, "height"), f"{pk}.height", positive=True, maximum=top)))
    return tuple(people)


def _read_real(c: _Check, real: Any, key: str, scene: Scene | None) -> tuple[int, ...]:
    if not isinstance(real, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in real):
        raise c.fail(key, "must be an array of integers")
    n_static = len(scene.static_occluders) if scene is not None else 0
    for v in real:
        if not 0 <= v < n_static:
            raise c.fail(key, f"{v} is not an index into the scene's {n_static} static occluders")
    return tuple(real)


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
