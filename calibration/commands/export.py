"""`calibrate export`: the scene's cameras as an aniposelib calibration.toml (world = the floor
frame, X and Y on the floor, Z up; lengths in the scene's units or --world-units).

    calibrate export --scene SCENE -o calibration.toml [--cameras ID,...] [--world-units m]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from calibration.commands.common import emit_json, print_table, scene_camera, writing
from calibration.commands.flags import add_cameras_argument, add_world_units_argument, id_list, units_scale
from calibration.interop import aniposelib_toml
from camnet.files import atomic_write_text
from camnet.scene import load_scene


@dataclass(frozen=True)
class ExportReport:
    """What `calibrate export --json` prints."""

    command: str
    scene: str
    output: str
    world_units: str
    cameras: list[str]


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("export", help="write the scene's cameras as an aniposelib calibration.toml")
    s.add_argument("--scene", required=True, help="scene file (TOML) to read")
    s.add_argument("-o", "--output", required=True, help="calibration.toml to write")
    add_cameras_argument(s)
    add_world_units_argument(s, None, "length unit of the file (default: the scene's)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.set_defaults(func=run)
    return s


def run(args) -> int:
    scene = load_scene(args.scene)
    ids = id_list(args.cameras)
    cams = tuple(scene_camera(scene, c) for c in ids) if ids else scene.cameras
    units = args.world_units or scene.units
    text = aniposelib_toml(cams, 1.0 / units_scale(units, scene.units))
    writing(args.output, lambda: atomic_write_text(args.output, text))
    if args.json:
        emit_json(ExportReport("export", str(args.scene), str(args.output), units, [c.id for c in cams]))
        return 0
    print_table(["camera", "cam", "size", "fx", "height"],
                [[c.id, f"cam_{i}", f"{c.intrinsics.width}x{c.intrinsics.height}", c.intrinsics.fx, c.height]
                 for i, c in enumerate(cams)])
    print(f"wrote {args.output} (aniposelib layout, world = floor frame, Z up, {units})")
    return 0
