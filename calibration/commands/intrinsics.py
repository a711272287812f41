"""`calibrate intrinsics`: fx, fy, cx, cy and the distortion from views of a board, into the scene.

    calibrate intrinsics --scene SCENE --camera ID (--images DIR | --video FILE) --board SPEC
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from calibration.commands.common import emit_json, print_table, scene_camera, write_scene, written_line
from calibration.commands.flags import MAX_EVERY, add_scene_arguments, naming_flags
from calibration.intrinsics import BOARD_HELP, IntrinsicsFit, calibrate, calibration_flags, parse_board
from calibration.pose import horizontal_fov
from calibration.views import folder_views, video_views
from camnet.cli import number
from camnet.scene import intrinsics_to_table, load_scene


@dataclass(frozen=True)
class ViewReport:
    """One view: used or why not, and its reprojection error (pixels RMS; None when not used)."""

    name: str
    used: bool
    reason: str
    error_px: float | None


@dataclass(frozen=True)
class IntrinsicsReport:
    """What `calibrate intrinsics --json` prints."""

    command: str
    scene: str
    camera: str
    written: bool
    board: str
    rms_px: float
    intrinsics: dict
    std_px: dict  # 1 sigma of fx, fy, cx, cy (pixels)
    fov_deg: float
    views: list[ViewReport]


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("intrinsics", help="fx, fy, cx, cy, distortion from views of a board")
    add_scene_arguments(s)
    s.add_argument("--camera", required=True, help="camera id in the scene")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of images of the board")
    src.add_argument("--video", help="video of the board being moved")
    s.add_argument("--board", required=True, help=BOARD_HELP.replace(" or ", " | "))
    s.add_argument("--glob", default="*", help="images: only files matching this pattern (default *)")
    s.add_argument("--every", type=number(0, MAX_EVERY, integer=True), default=0,
                   help="video: use every N-th frame (default: about 60 frames)")
    s.add_argument("--min-motion", type=number(0, 1, unit="of the image diagonal"), default=0.02,
                   help="video: a view is a duplicate if the board moved less than this fraction of the image "
                        "diagonal (default 0.02)")
    s.add_argument("--fix-aspect", action="store_true", help="fx = fy (CALIB_FIX_ASPECT_RATIO)")
    s.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0")
    s.add_argument("--fix-k3", action="store_true", help="k3 = 0")
    s.add_argument("--rational", action="store_true", help="8-coefficient rational model (wide-angle lenses)")
    s.add_argument("--keep-outliers", action="store_true", help="keep views with a large reprojection error")
    s.set_defaults(func=run)
    return s


def _views(args, board):
    with naming_flags({"every": "--every"}):
        if args.images:
            return folder_views(args.images, args.glob, board)
        return video_views(args.video, board, args.every, args.min_motion)


def _print(cam_id: str, board_text: str, fit: IntrinsicsFit, fov: float) -> None:
    i = fit.intrinsics
    print(f"camera {cam_id}: {board_text}, {len(fit.used)} of {len(fit.views)} views used")
    print_table(["view", "status", "error px"],
                [[v.name, "used" if v.found and not v.reason else v.reason, fit.view_errors.get(v.name, float("nan"))]
                 for v in fit.views])
    print()
    print_table(["camera", "size", "fx", "fy", "cx", "cy", "k1", "k2", "fov deg", "rms px"],
                [[cam_id, f"{i.width}x{i.height}", f"{i.fx:.2f} ±{fit.std.get('fx', 0):.2f}",
                  f"{i.fy:.2f} ±{fit.std.get('fy', 0):.2f}", f"{i.cx:.2f}", f"{i.cy:.2f}", i.distortion[0],
                  i.distortion[1] if len(i.distortion) > 1 else 0.0, math.degrees(fov), fit.rms]])


def run(args) -> int:
    scene_path = Path(args.scene)
    cam = scene_camera(load_scene(scene_path), args.camera)
    with naming_flags({"board": "--board"}):
        board = parse_board(args.board)
    views, size = _views(args, board)
    flags = calibration_flags(args.fix_aspect, args.zero_tangent, args.fix_k3, args.rational)
    fit = calibrate(views, size, flags, cam.id, str(args.images or args.video), drop_outliers=not args.keep_outliers)
    fov = horizontal_fov(fit.intrinsics, cam.tilt, cam.roll)
    update = {"intrinsics": intrinsics_to_table(fit.intrinsics), "fov_deg": round(math.degrees(fov), 6)}
    written = write_scene(scene_path, {cam.id: update}, args.dry_run)
    if args.json:
        emit_json(IntrinsicsReport(
            "intrinsics", str(scene_path), cam.id, written, board.describe(), fit.rms,
            intrinsics_to_table(fit.intrinsics), fit.std, math.degrees(fov),
            [ViewReport(v.name, v.found and not v.reason, v.reason, fit.view_errors.get(v.name)) for v in fit.views]))
        return 0
    _print(cam.id, board.describe(), fit, fov)
    print(written_line(written, scene_path))
    return 0
