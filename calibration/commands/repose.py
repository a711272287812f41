"""`calibrate repose`: a bumped camera's new theta and tilt from a short recording of it, against its
view reference, without recalibrating the room (docs/calibration.md, "A bumped camera").

    calibrate repose CAMERA SESSION [--scene SCENE] [--reference FILE] [--dry-run] [--json]

The scene's camera entry gets the new theta_deg and tilt_deg (in place, atomically, keeping the
file's comments), and the reference the new view (so the node, which rereads it, sees its camera
back at its reference); bad input is one line and exit code 2, the files untouched.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from calibration.commands.common import emit_json, print_table, scene_camera, write_scene, writing, written_line
from calibration.repose import check_reference_pose, png_bytes, repose, session_background
from camnet.errors import UserError
from camnet.scene import load_scene
from camnet.view_reference import load_view_reference, reference_path, write_view_reference
from labnode.images import ImageError, read_image
from recordings.session import load_session


@dataclass(frozen=True)
class ReposeReport:
    """What `calibrate repose --json` prints (degrees)."""

    command: str
    scene: str
    session: str
    reference: str
    camera: str
    pan_change_deg: float
    tilt_change_deg: float
    theta_before_deg: float
    theta_deg: float
    tilt_before_deg: float
    tilt_deg: float
    written: bool


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("repose", help="a bumped camera's new theta and tilt from a short recording")
    s.add_argument("camera", help="the camera's id")
    s.add_argument("session", help="a short recording of the camera as it is now (folder; a few seconds)")
    s.add_argument("--scene", help="scene file (TOML) to update in place (default: the one the session names)")
    s.add_argument("--reference", metavar="FILE", help="the camera's view reference (default: references/CAMERA.toml "
                                                       "beside the scene)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.add_argument("--dry-run", action="store_true", help="compute and print, do not write the scene")
    s.set_defaults(func=run)
    return s


def _scene_path(args, session) -> Path:
    if args.scene:
        return Path(args.scene)
    names = session.path / "scene.toml"
    if session.scene is None or not names.is_file():
        raise UserError("names no scene file: give --scene", source=str(session.path))
    return names


def run(args) -> int:
    session = load_session(args.session)
    if args.camera not in session.camera_ids:
        raise UserError(f"has no camera {args.camera!r} (it has {', '.join(session.camera_ids)})",
                        source=str(session.path))
    scene_path = _scene_path(args, session)
    cam = scene_camera(load_scene(scene_path), args.camera)
    ref_path = Path(args.reference) if args.reference else reference_path(scene_path, args.camera)
    if not ref_path.is_file():
        raise UserError(f"no view reference of camera {args.camera!r} here: take one after the room's calibration "
                        "(calibrate reference), or give --reference", source=str(ref_path))
    ref = load_view_reference(ref_path)
    if ref.camera_id != args.camera:
        raise UserError(f"is camera {ref.camera_id!r}'s reference, not {args.camera!r}'s", source=str(ref_path))
    check_reference_pose(cam, ref, str(ref_path))
    try:
        reference_image = read_image(ref.image)
    except ImageError as exc:
        raise UserError(str(exc), source=str(ref.image)) from None
    result = repose(cam, ref, reference_image, session_background(session, args.camera))
    update = {args.camera: {"theta_deg": round(math.degrees(result.theta), 6),
                            "tilt_deg": round(math.degrees(result.tilt), 6)}}
    try:
        written = write_scene(scene_path, update, args.dry_run)
    except OSError as exc:  # a disk that fails: the scene is as it was (it is replaced by rename)
        raise UserError(f"cannot write ({exc.strerror or exc})", source=str(scene_path)) from None
    if written:
        png = png_bytes(result.background)
        writing(ref_path, lambda: write_view_reference(ref_path, result.reference, png))
    t = result.turn
    if args.json:
        emit_json(ReposeReport("repose", str(scene_path), str(session.path), str(ref_path), args.camera, t.pan_deg,
                               t.tilt_deg, math.degrees(result.theta_before), math.degrees(result.theta),
                               math.degrees(result.tilt_before), math.degrees(result.tilt), written))
        return 0
    print_table(["camera", "turn_deg", "tilt_change_deg", "theta_deg", "tilt_deg"],
                [[args.camera, t.pan_deg, t.tilt_deg,
                  f"{math.degrees(result.theta_before):.3f} -> {math.degrees(result.theta):.3f}",
                  f"{math.degrees(result.tilt_before):.3f} -> {math.degrees(result.tilt):.3f}"]])
    print(written_line(written, scene_path, f" and the new view in {ref_path} (the node rereads it)"))
    return 0
