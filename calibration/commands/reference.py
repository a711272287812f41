"""`calibrate reference`: each camera's view reference from the room's calibration session, for the
nodes' bump watch (camnet.view_reference; docs/calibration.md, "A bumped camera").

    calibrate reference SESSION --scene SCENE [--cameras ID,...] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from calibration.commands.common import emit_json, intrinsics_for, print_table, scene_camera, writing
from calibration.commands.flags import add_cameras_argument, id_list
from calibration.repose import calibrated_background, png_bytes, reference_of
from calibration.sessions import image_size
from camnet.errors import UserError
from camnet.scene import load_scene
from camnet.view_reference import REFERENCES_FOLDER, write_view_reference
from recordings.session import load_session


@dataclass(frozen=True)
class ReferenceReport:
    """What `calibrate reference --json` prints: the files written, per camera."""

    command: str
    scene: str
    session: str
    references: dict[str, str]  # camera -> its reference file


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("reference", help="keep each camera's calibrated view, for the nodes' bump watch")
    s.add_argument("session", help="the recorded calibration session (folder)")
    s.add_argument("--scene", required=True, help="the calibrated scene file (TOML) to read")
    add_cameras_argument(s)
    s.add_argument("--out", metavar="DIR", help=f"folder of the references (default: {REFERENCES_FOLDER}/ beside "
                                                "the scene)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.set_defaults(func=run)
    return s


def run(args) -> int:
    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    session = load_session(args.session)
    ids = id_list(args.cameras) or [c for c in scene.camera_ids if c in session.camera_ids]
    missing = [c for c in ids if c not in session.camera_ids]
    if missing or not ids:
        raise UserError(f"the session has no camera {', '.join(missing) or 'of the scene'} (it has "
                        f"{', '.join(session.camera_ids)})", source=str(session.path))
    folder = Path(args.out) if args.out else scene_path.parent / REFERENCES_FOLDER
    written, rows = {}, []
    for cid in ids:
        cam = scene_camera(scene, cid)
        intr = intrinsics_for(cam, image_size(session, cid), str(session.path))
        path = folder / f"{cid}.toml"
        ref = reference_of(cam, intr, folder / f"{cid}.png")
        png = png_bytes(calibrated_background(session, cid))
        writing(path, lambda: write_view_reference(path, ref, png))
        written[cid] = str(path)
        rows.append([cid, f"{intr.width}x{intr.height}", math.degrees(cam.theta), math.degrees(cam.tilt), str(path)])
    if args.json:
        emit_json(ReferenceReport("reference", str(scene_path), str(session.path), written))
        return 0
    print_table(["camera", "size", "theta_deg", "tilt_deg", "reference"], rows)
    print(f"wrote {len(written)} view reference(s) in {folder}: give each node its camera's with "
          "reference = \"...\" in node.toml (docs/labnode.md)")
    return 0
