"""WILDTRACK, in its own layout, as a camnet scene and dataset (`calibrate dataset wildtrack`).

    DIR/calibrations/intrinsic_zero/intr_<camera>.xml     camera_matrix, distortion_coefficients (zero)
    DIR/calibrations/intrinsic_original/intr_<camera>.xml the same for the original, distorted videos
    DIR/calibrations/extrinsic/extr_<camera>.xml          rvec, tvec: world -> camera, world in cm, floor z = 0
    DIR/annotations_positions/<frame>.json                the people of one annotated frame

WILDTRACK's annotated images were undistorted, so `intrinsic_zero` goes with its boxes (the
default). A person is `{"personID", "positionID", "views": [{"viewNum", "xmin", "ymin", "xmax",
"ymax"}, ...]}` with one view per camera (viewNum 0..6 = `CAMERAS`); all four values -1 means the
person is outside that camera's image. The ground position is on a 480 x 1440 grid of 2.5 cm cells:
X = -300 + 2.5 (id % 480), Y = -900 + 2.5 (id // 480) cm. The world is the floor frame itself
(x, y on the floor, z up, cm), so scene positions are WILDTRACK's X, Y.

Chavdarova et al., "WILDTRACK: A Multi-camera HD Dataset for Dense Unscripted Pedestrian
Detection", CVPR 2018 (research use; see tests/data/wildtrack/README.md).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.interop import FloorFrame, WorldCamera, floor_pose
from calibration.opencv_storage import opencv_cameras
from calibration.pose import horizontal_fov
from camnet.camera import PinholeCamera, undistort
from camnet.errors import UserError
from camnet.scene import Camera, GaussianPrior, MovingOccluders, Room, Scene, parse_scene, scene_to_toml
from recordings.dataset import Dataset, DatasetCamera

CAMERAS = ("CVLab1", "CVLab2", "CVLab3", "CVLab4", "IDIAP1", "IDIAP2", "IDIAP3")
"""The cameras in viewNum order 0..6."""
IMAGE_SIZE = (1920, 1080)
INTRINSICS = ("zero", "original")
UNITS = "cm"
GRID_COLUMNS, GRID_ROWS, GRID_CELL = 480, 1440, 2.5  # cm
GRID_ORIGIN = (-300.0, -900.0)  # cm
ANNOTATED_AREA = (-300.0, -900.0, 900.0, 2700.0)  # xmin, ymin, xmax, ymax, cm
FPS = 10.0  # frame numbers per second (the annotations are every 5th frame: 2 per second)
ROOM_MARGIN = 10.0  # cm around the annotated area and the cameras
OCCLUDER_DIAMETER = 50.0  # cm: a person, as `clusterhead score` takes them
INITIAL_SIGMA_O, INITIAL_ZETA = 2.54, 0.0012  # the paper's measured noise (1 in, 0.0012), until `calibrate noise`
_BOX_KEYS = ("xmin", "ymin", "xmax", "ymax")


@dataclass(frozen=True)
class Frames:
    """The annotations, one row per person-frame, sorted by frame then person (a Dataset's rows)."""

    frames: np.ndarray  # (F,) frame numbers
    row_frame: np.ndarray  # (N,) index into frames
    person: np.ndarray  # (N,)
    positions: np.ndarray  # (N, 2) cm
    boxes: np.ndarray  # (N, 7, 4) px, NaN = outside that camera's image


def grid_position(position_id: int) -> tuple[float, float]:
    """WILDTRACK's positionID as a floor position (cm)."""
    return (GRID_ORIGIN[0] + GRID_CELL * (position_id % GRID_COLUMNS),
            GRID_ORIGIN[1] + GRID_CELL * (position_id // GRID_COLUMNS))


def _folder(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise UserError(f"missing: not a WILDTRACK folder ({what})", source=str(path))
    return path


def read_cameras(folder: Path, intrinsics: str = "zero") -> list[WorldCamera]:
    """The 7 cameras, viewNum order, from calibrations/intrinsic_<zero|original>/ and extrinsic/."""
    if intrinsics not in INTRINSICS:
        raise UserError(f"must be one of {', '.join(INTRINSICS)}, got {intrinsics!r}", source="--intrinsics")
    calib = _folder(folder / "calibrations", "calibrations/intrinsic_zero, intrinsic_original and extrinsic")
    intr_dir = _folder(calib / f"intrinsic_{intrinsics}", "intr_<camera>.xml per camera")
    extr_dir = _folder(calib / "extrinsic", "extr_<camera>.xml per camera")
    paths = []
    for name in CAMERAS:
        for p in (intr_dir / f"intr_{name}.xml", extr_dir / f"extr_{name}.xml"):
            if not p.is_file():
                raise UserError(f"missing: camera {name} needs it (WILDTRACK's cameras: {', '.join(CAMERAS)})",
                                source=str(p))
            paths.append(p)
    return opencv_cameras(paths, IMAGE_SIZE)


def _person(p: object, where: str, source: str) -> tuple[int, tuple[float, float], np.ndarray]:
    """(person id, floor position, (7, 4) boxes with NaN rows outside the image) of one entry."""
    if not isinstance(p, dict):
        raise UserError("must be an object with personID, positionID and views", source=source, field=where)
    for key in ("personID", "positionID", "views"):
        if key not in p:
            raise UserError("missing", source=source, field=f"{where}.{key}")
    pid, pos = p["personID"], p["positionID"]
    for key, v, top in (("personID", pid, 2**31), ("positionID", pos, GRID_COLUMNS * GRID_ROWS)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < top:
            raise UserError(f"must be an integer in [0, {top}), got {v!r}", source=source, field=f"{where}.{key}")
    views = p["views"]
    if not isinstance(views, list):
        raise UserError("must be a list of views", source=source, field=f"{where}.views")
    boxes = np.full((len(CAMERAS), 4), np.nan)
    found: set[int] = set()
    for j, v in enumerate(views):
        num, b = _view(v, found, f"{where}.views[{j}]", source)
        found.add(num)
        if b is not None:
            boxes[num] = b
    missing = [str(n) for n in range(len(CAMERAS)) if n not in found]
    if missing:
        raise UserError(f"has no view {', '.join(missing)} (WILDTRACK annotates every person in all "
                        f"{len(CAMERAS)} cameras; -1 boxes when out of view)", source=source, field=f"{where}.views")
    return pid, grid_position(pos), boxes


def _view(v: object, found: set[int], where: str, source: str) -> tuple[int, list[float] | None]:
    """(viewNum, box or None when the person is outside that camera's image) of one view."""
    if not isinstance(v, dict) or any(k not in v for k in ("viewNum",) + _BOX_KEYS):
        raise UserError("must be an object with viewNum, xmin, ymin, xmax, ymax", source=source, field=where)
    num = v["viewNum"]
    if isinstance(num, bool) or not isinstance(num, int) or not 0 <= num < len(CAMERAS) or num in found:
        raise UserError(f"viewNum must be a new integer in 0..{len(CAMERAS) - 1}, got {num!r}", source=source,
                        field=where)
    b = [v[k] for k in _BOX_KEYS]
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in b):
        raise UserError(f"xmin, ymin, xmax, ymax must be numbers, got {b}", source=source, field=where)
    if b == [-1, -1, -1, -1]:
        return num, None
    if not (b[0] < b[2] and b[1] < b[3]):
        raise UserError(f"an empty box {b}", source=source, field=where)
    return num, [float(x) for x in b]


def _frame_file(path: Path) -> list[tuple[int, tuple[float, float], np.ndarray]]:
    source = str(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read ({exc})", source=source) from None
    except json.JSONDecodeError as exc:
        raise UserError(f"not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})", source=source) from None
    if not isinstance(data, list):
        raise UserError("must be a JSON list of people", source=source)
    people = [_person(p, f"[{i}]", source) for i, p in enumerate(data)]
    ids = [p[0] for p in people]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise UserError(f"personID {dup} appears twice", source=source)
    return sorted(people, key=lambda p: p[0])


def read_frames(folder: Path, max_frames: int | None = None) -> Frames:
    """annotations_positions/<frame>.json, in frame order (the first `max_frames` when given)."""
    ann = _folder(folder / "annotations_positions", "annotations_positions/<frame>.json")
    files = []
    for p in ann.glob("*.json"):
        if not p.stem.isdigit():
            raise UserError("the name must be the frame number (00000000.json)", source=str(p))
        files.append((int(p.stem), p))
    if not files:
        raise UserError("holds no <frame>.json annotation", source=str(ann))
    files.sort()
    files = files[:max_frames] if max_frames else files
    rows_f, rows_p, rows_xy, rows_b = [], [], [], []
    for i, (_, path) in enumerate(files):
        for pid, xy, boxes in _frame_file(path):
            rows_f.append(i)
            rows_p.append(pid)
            rows_xy.append(xy)
            rows_b.append(boxes)
    boxes = np.array(rows_b).reshape(-1, len(CAMERAS), 4)
    return Frames(np.array([f for f, _ in files], np.int64), np.array(rows_f, np.int64), np.array(rows_p, np.int64),
                  np.array(rows_xy, float).reshape(-1, 2), boxes)


def _room(cams: list[WorldCamera]) -> Room:
    """The annotated area, grown to hold the cameras (the scene keeps every camera in its room)."""
    x0, y0, x1, y1 = ANNOTATED_AREA
    centres = np.array([c.center[:2] for c in cams])
    x0, y0 = min(x0, centres[:, 0].min()) - ROOM_MARGIN, min(y0, centres[:, 1].min()) - ROOM_MARGIN
    x1, y1 = max(x1, centres[:, 0].max()) + ROOM_MARGIN, max(y1, centres[:, 1].max()) + ROOM_MARGIN
    return Room(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), name="wildtrack")


def scene_cameras(cams: list[WorldCamera]) -> tuple[Camera, ...]:
    """The cameras' floor poses (the world is the floor frame), with the paper's noise until fitted."""
    floor = FloorFrame.make(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    out = []
    for c in cams:
        p = floor_pose(c, floor)
        out.append(Camera(c.name, p.position, p.theta, horizontal_fov(p.intrinsics, p.tilt, p.roll), INITIAL_SIGMA_O,
                          INITIAL_ZETA, p.height, p.tilt, p.intrinsics, None, p.roll))
    return tuple(out)


def centre_heights(cameras: tuple[Camera, ...], frames: Frames) -> np.ndarray:
    """Per box, the height (cm) of the point on the person's vertical axis the box centre's row sees.

    The ray through the box centre's row meets the vertical line above the ground truth at one
    height: in undistorted normalized coordinates y = (r1 . (X - C)) / (r2 . (X - C)) is linear in
    the height, so it is solved exactly. NaN where the camera has no box.
    """
    out = np.full(frames.boxes.shape[:2], np.nan)
    for ci, cam in enumerate(cameras):
        k = cam.intrinsics
        pc = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, k, cam.roll)
        b = frames.boxes[:, ci]
        ok = ~np.isnan(b[:, 0])
        u, v = (b[ok, 0] + b[ok, 2]) / 2, (b[ok, 1] + b[ok, 3]) / 2
        _, yu = undistort((u - k.cx) / k.fx, (v - k.cy) / k.fy, k.distortion)
        rel = np.column_stack([frames.positions[ok] - pc.centre[:2], np.full(ok.sum(), -pc.centre[2])])
        r = pc.rotation
        # yu (r2.rel + r2z h) = r1.rel + r1z h  ->  h = (r1.rel - yu r2.rel) / (yu r2z - r1z)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[ok, ci] = (rel @ r[1] - yu * (rel @ r[2])) / (yu * r[2, 2] - r[1, 2])
    return out


def wildtrack(folder: str | Path, intrinsics: str = "zero", max_frames: int | None = None) -> Dataset:
    """WILDTRACK's folder as a Dataset with its scene (cm; `scene_file` "scene.toml").

    The scene's `[target] height` is the median height of the box centres on the people (the
    point whose row `clusterhead score` reports), measured through the calibration, and its
    `height_sd` their robust spread (people's heights, loose boxes), so rows inform the Bayes fix.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError("no such folder", source=str(folder))
    cams = read_cameras(folder, intrinsics)
    frames = read_frames(folder, max_frames)
    cameras = scene_cameras(cams)
    heights = centre_heights(cameras, frames)
    target_height = height_sd = None
    if np.isfinite(heights).any():  # the median and a robust spread (1.4826 MAD: loose boxes do not inflate it)
        target_height = float(np.nanmedian(heights))
        height_sd = max(1.4826 * float(np.nanmedian(np.abs(heights - target_height))), 0.1)
    x0, y0, x1, y1 = ANNOTATED_AREA
    prior = GaussianPrior(np.array([(x0 + x1) / 2, (y0 + y1) / 2]), np.diag([((x1 - x0) / 4) ** 2,
                                                                              ((y1 - y0) / 4) ** 2]))
    scene = Scene(UNITS, _room(cams), cameras, (), prior, MovingOccluders(OCCLUDER_DIAMETER), source="scene.toml",
                  target_height=None if target_height is None else round(target_height, 1),
                  target_height_sd=None if height_sd is None else round(height_sd, 1))
    scene = parse_scene(scene_to_toml(scene), "scene.toml")  # checked as a user's, at the file's precision
    meta = {"source": "WILDTRACK (EPFL CVLab, Idiap, ETH Zurich), its own layout", "intrinsics": intrinsics,
            "citation": "Chavdarova et al., WILDTRACK: A Multi-camera HD Dataset for Dense Unscripted Pedestrian "
                        "Detection, CVPR 2018",
            "terms": "research use only; no redistribution", "annotated_area": list(ANNOTATED_AREA),
            "boxes": "annotated by hand (in the undistorted images)"}
    return Dataset(UNITS, tuple(DatasetCamera(c.id, *IMAGE_SIZE) for c in cameras), frames.frames, frames.row_frame,
                   frames.person, frames.positions, frames.boxes, scene, "scene.toml", FPS, meta)
