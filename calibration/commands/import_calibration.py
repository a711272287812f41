"""`calibrate import`: intrinsics and the floor pose (position, height, theta, tilt, roll) of each
camera from a caliscope, aniposelib or OpenCV FileStorage calibration, into the scene.

    calibrate import FILE [FILE ...] --scene SCENE --floor SPEC [--floor-x X,Y,Z] [--floor-origin X,Y,Z]
                     [--world-units m] [--map NAME=ID,...] [--image-size WxH]

One caliscope camera_array.toml or aniposelib calibration.toml, or OpenCV FileStorage files (XML or
YAML: camera_matrix, distortion_coefficients, rvec, tvec; a camera split over intr_NAME.xml and
extr_NAME.xml is one camera NAME, `calibration.opencv_storage`).
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.commands.common import emit_json, print_table, write_scene, written_line
from calibration.commands.flags import add_scene_arguments, add_world_units_argument, id_list, naming_flags, units_scale
from calibration.interop import FLOOR_HELP, FloorFrame, FloorPose, WorldCamera, floor_from_spec, floor_pose, \
    parse_calibration
from calibration.opencv_storage import is_opencv_file, opencv_cameras
from calibration.pose import horizontal_fov
from camnet.errors import UserError, read_user_text
from camnet.scene import Scene, intrinsics_to_table, load_scene

FLOOR_FLAGS = {"floor": "--floor", "floor_x": "--floor-x", "floor_origin": "--floor-origin"}
MAX_TILT_DEG = 80.0
"""A camera looking further down than this is not the roughly horizontal camera camnet models."""
ROLL_NOTE_DEG = 5.0
"""Rolls above this get a note: kept in the scene (roll_deg), but more than a mounting's slack."""


@dataclass(frozen=True)
class FloorReport:
    """The floor frame used, in the file's world frame and units."""

    origin: np.ndarray
    normal: np.ndarray
    x: np.ndarray
    scale: float  # scene length per world length


@dataclass(frozen=True)
class CameraImportReport:
    """One imported camera (angles in degrees, lengths in scene units but `center_world`)."""

    name: str
    camera: str
    center_world: np.ndarray
    position: np.ndarray
    theta_deg: float
    height: float
    tilt_deg: float
    roll_deg: float
    fov_deg: float
    intrinsics: dict[str, Any]


@dataclass(frozen=True)
class ImportReport:
    """What `calibrate import --json` prints."""

    command: str
    format: str
    file: str
    scene: str
    written: bool
    floor: FloorReport
    cameras: list[CameraImportReport]


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("import", help="intrinsics and floor pose from caliscope or aniposelib")
    s.add_argument("files", nargs="+", metavar="FILE",
                   help="caliscope camera_array.toml, aniposelib calibration.toml, or OpenCV FileStorage XML/YAML "
                        "files (camera_matrix, distortion_coefficients, rvec, tvec; intr_NAME + extr_NAME pairs)")
    add_scene_arguments(s)
    s.add_argument("--floor", default="xy", help=f"the floor in the file's world frame: {FLOOR_HELP} (default xy)")
    s.add_argument("--floor-x", help="world direction X,Y,Z of the floor's x axis (default: world x on the floor)")
    s.add_argument("--floor-origin", help="world point X,Y,Z that is the scene's (0, 0) (default: the floor point)")
    add_world_units_argument(s, "m", "the file's length unit (default m)")
    s.add_argument("--map", help="NAME=ID,... file camera names to scene ids (default: same names)")
    s.add_argument("--image-size", type=image_size, metavar="WxH",
                   help="image size (pixels) for OpenCV files without image_width/image_height (default: the "
                        "scene's intrinsics of that camera)")
    s.set_defaults(func=run)
    return s


def image_size(value: str) -> tuple[int, int]:
    """--image-size 1920x1080."""
    m = re.fullmatch(r"\s*(\d{1,5})\s*[xX]\s*(\d{1,5})\s*", value)
    if not m or int(m[1]) < 1 or int(m[2]) < 1:
        raise UserError(f"{value!r} is not WIDTHxHEIGHT in pixels (e.g. 1920x1080)", source="--image-size")
    return int(m[1]), int(m[2])


def read_cameras(files: list[str], scene: Scene, mapping: dict[str, str],
                 size: tuple[int, int] | None) -> tuple[str, Path, list[WorldCamera]]:
    """(format, the file(s) named in messages, cameras) of the FILE arguments."""
    paths = [Path(f) for f in files]
    if all(is_opencv_file(p) for p in paths):
        sizes = {}
        for c in scene.cameras:
            if c.intrinsics is not None:
                sizes[c.id] = (c.intrinsics.width, c.intrinsics.height)
        sizes.update({name: sizes[sid] for name, sid in mapping.items() if sid in sizes})
        src = paths[0] if len(paths) == 1 else Path(", ".join(files))
        return "opencv", src, opencv_cameras(paths, size, sizes)
    if len(paths) != 1:
        raise UserError(f"{len(paths)} files: a caliscope or aniposelib calibration is one TOML file (several files "
                        "are OpenCV XML/YAML)", source=files[0])
    fmt, cams = parse_calibration(read_user_text(paths[0]), str(paths[0]))
    return fmt, paths[0], cams


def _parse_map(value: str | None) -> dict[str, str]:
    out = {}
    for item in id_list(value) or []:
        if "=" not in item:
            raise UserError(f"{item!r} is not NAME=ID", source="--map")
        a, b = item.split("=", 1)
        out[a.strip()] = b.strip()
    return out


def _chosen(cams: list[WorldCamera], mapping: dict[str, str], src: Path, scene: Scene,
            scene_path: Path) -> list[tuple[WorldCamera, str]]:
    """(file camera, scene id) of the cameras to import: all, or those --map names."""
    unknown_map = [n for n in mapping if n not in {c.name for c in cams}]
    if unknown_map:
        raise UserError(f"{', '.join(unknown_map)} not in {src} (it has {', '.join(c.name for c in cams)})",
                        source="--map")
    chosen = [(c, mapping.get(c.name, c.name)) for c in cams if not mapping or c.name in mapping]
    missing = [(c.name, sid) for c, sid in chosen if sid not in scene.camera_ids]
    if missing:
        raise UserError(f"{len(missing)} of {len(chosen)} cameras of {src} ({', '.join(n for n, _ in missing)}) are "
                        f"not in the scene (it has {', '.join(scene.camera_ids)}); pass --map NAME=ID,...",
                        source=str(scene_path))
    return chosen


def _camera_pose(c: WorldCamera, floor: FloorFrame, units: str, src: Path) -> FloorPose:
    """The camera's floor pose; one below the floor or looking steeply down is refused."""
    p = floor_pose(c, floor)
    if p.height <= 0:
        raise UserError(f"camera {c.name} is {p.height:.3g} {units} from the floor (not above it): "
                        "check --floor", source=str(src))
    if abs(p.tilt) > math.radians(MAX_TILT_DEG):
        raise UserError(f"camera {c.name} looks {math.degrees(p.tilt):.0f}° down: not a roughly horizontal camera "
                        "(camnet's model); check --floor", source=str(src))
    return p


def _print(src: Path, fmt: str, reports: list[CameraImportReport], units: str) -> None:
    print(f"{src} ({fmt}): {len(reports)} cameras")
    print_table(["name", "camera", f"position ({units})", "θ deg", "height", "tilt deg", "roll deg", "fov deg", "fx"],
                [[r.name, r.camera, f"{r.position[0]:.2f}, {r.position[1]:.2f}", r.theta_deg, r.height, r.tilt_deg,
                  r.roll_deg, r.fov_deg, r.intrinsics["fx"]] for r in reports])
    big_roll = [r.name for r in reports if abs(r.roll_deg) > ROLL_NOTE_DEG]
    if big_roll:
        print(f"note: {', '.join(big_roll)} roll more than 5° about the optical axis (kept in the scene as roll_deg; "
              "check --floor)")


def run(args) -> int:
    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    mapping = _parse_map(args.map)
    fmt, src, cams = read_cameras(args.files, scene, mapping, args.image_size)
    chosen = _chosen(cams, mapping, src, scene, scene_path)
    scale = units_scale(args.world_units, scene.units)
    with naming_flags(FLOOR_FLAGS):
        floor = floor_from_spec(args.floor, cams, args.floor_x, args.floor_origin, scale)
    updates, reports = {}, []
    for c, sid in chosen:
        p = _camera_pose(c, floor, scene.units, src)
        fov = horizontal_fov(p.intrinsics, p.tilt, p.roll)
        updates[sid] = {"position": [round(float(x), 6) for x in p.position],
                        "theta_deg": round(math.degrees(p.theta), 6), "height": round(p.height, 6),
                        "tilt_deg": round(math.degrees(p.tilt), 6), "roll_deg": round(math.degrees(p.roll), 6),
                        "fov_deg": round(math.degrees(fov), 6),
                        "intrinsics": intrinsics_to_table(p.intrinsics)}
        reports.append(CameraImportReport(c.name, sid, c.center, p.position, math.degrees(p.theta), p.height,
                                          math.degrees(p.tilt), math.degrees(p.roll), math.degrees(fov),
                                          intrinsics_to_table(p.intrinsics)))
    written = write_scene(scene_path, updates, args.dry_run,
                          hint=f"check --floor, --floor-origin and --world-units (world {args.world_units}, "
                               f"scene {scene.units})")
    if args.json:
        emit_json(ImportReport("import", fmt, str(src), str(scene_path), written,
                               FloorReport(floor.origin, floor.normal, floor.e1, floor.scale), reports))
        return 0
    _print(src, fmt, reports, scene.units)
    print(written_line(written, scene_path))
    return 0
