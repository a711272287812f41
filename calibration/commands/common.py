"""What the `calibrate` commands share: the scene's cameras, the session's measurements, writing
the scene, and the output (a text table or JSON, from typed records)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from calibration.commands.flags import id_list, marker_height
from calibration.errors import NoGroundTruth
from calibration.measurements import CameraMeasurements
from calibration.sessions import (check_session_against_scene, image_size, measure_session, read_placements_csv,
                                  scanline_configs)
from camnet.errors import UserError
from camnet.scene import Camera, Intrinsics, Scene, SceneError, load_scene, update_cameras
from recordings.session import load_session

# ---------------------------------------------------------------------------- output


def print_table(headers: list[str], rows: list[list[Any]], out=sys.stdout) -> None:
    """A plain-text table: numbers right-aligned, the rest left-aligned."""
    cells = [[_cell(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip(), file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for r in cells:
        print("  ".join(c.rjust(w) if _numeric(c) else c.ljust(w) for c, w in zip(r, widths)).rstrip(), file=out)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _numeric(c: str) -> bool:
    try:
        float(c.split()[0].replace("±", ""))
        return True
    except (ValueError, IndexError):
        return False


def record_json(record: Any) -> Any:
    """A report record (a dataclass, possibly holding others) as the JSON object it prints:
    its fields in order, nested records and lists of them converted too."""
    if hasattr(record, "__dataclass_fields__"):
        return {f.name: record_json(getattr(record, f.name)) for f in fields(record)}
    if isinstance(record, (list, tuple)) and any(hasattr(r, "__dataclass_fields__") for r in record):
        return [record_json(r) for r in record]
    return record


def emit_json(record: Any) -> None:
    """Print a report record (or a dict) as indented JSON; numpy arrays and scalars as lists/numbers."""
    print(json.dumps(record_json(record), indent=2, default=_json_default))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def written_line(written: bool, scene_path: Path, note: str = "") -> str:
    """The last line of a command that writes the scene."""
    return f"{'wrote' if written else 'dry run, not written:'} {scene_path}" + (note if written else "")


# ---------------------------------------------------------------------------- the scene


def scene_camera(scene: Scene, cid: str) -> Camera:
    """The scene's camera `cid`, or one line naming the cameras it has."""
    for c in scene.cameras:
        if c.id == cid:
            return c
    raise UserError(f"no camera {cid!r} in the scene (has {', '.join(scene.camera_ids)})", source=scene.source,
                    field="cameras")


def intrinsics_for(cam: Camera, size: tuple[int, int] | None, where: str) -> Intrinsics:
    """The camera's intrinsics checked against the image size (pixels), or ideal ones from its FOV."""
    if cam.intrinsics is not None:
        i = cam.intrinsics
        if size is not None and (i.width, i.height) != tuple(size):
            raise UserError(f"camera {cam.id!r}: the images are {size[0]}x{size[1]} but the scene's intrinsics are "
                            f"for {i.width}x{i.height} (calibrate intrinsics at this resolution)", source=where)
        return i
    if size is None:
        raise UserError(f"camera {cam.id!r} has no intrinsics and the image size is unknown", source=where)
    return Intrinsics.from_fov(int(size[0]), int(size[1]), cam.fov)


def write_scene(scene_path: Path, updates: dict, dry_run: bool, hint: str = "") -> bool:
    """Update the scene's cameras in place (atomically) unless a dry run; True when written.
    `hint` is added to a refusal of the new scene (e.g. which flags to check)."""
    if dry_run or not updates:
        return False
    try:
        update_cameras(scene_path, updates)
    except SceneError as exc:
        if hint:
            raise UserError(f"{exc.reason} ({hint})", source=exc.source, field=exc.field) from None
        raise
    return True


def writing(path, write) -> None:
    """Run a file write; an OS error (no such folder, no permission, disk full) is the user's."""
    try:
        write()
    except OSError as exc:
        raise UserError(f"cannot write ({exc.strerror or exc})", source=str(path)) from None


# ---------------------------------------------------------------------------- the session


@dataclass(frozen=True)
class SessionInputs:
    """A calibration session measured against the scene: per camera, intrinsics and measurements."""

    scene_path: Path
    scene: Scene
    session: Any  # recordings.session.Session
    camera_ids: list[str]
    intrinsics: dict[str, Intrinsics]
    measurements: dict[str, CameraMeasurements]
    marker_height: float | None  # scene units above the floor, if known


def session_inputs(args, command: str) -> SessionInputs:
    """Read the scene and the session, check they fit, and run the scan-line over the videos."""
    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    session = load_session(args.session)
    marker_height(args.marker_height, session, scene)  # a bad flag is refused before the videos are measured
    timed = read_placements_csv(args.placements, scene) if args.placements else None
    try:
        ids = check_session_against_scene(session, scene, id_list(args.cameras), str(scene_path), timed)
    except NoGroundTruth as exc:
        raise UserError(f"{exc.reason}; `calibrate {command}` needs a calibration session with the target at known "
                        "points (or --placements CSV)", source=exc.source) from None
    intr = {cid: intrinsics_for(scene_camera(scene, cid), image_size(session, cid), str(session.path)) for cid in ids}
    configs = scanline_configs(args.node_config)
    meas = measure_session(session, scene, ids, configs, progress=not args.json, timed=timed)
    return SessionInputs(scene_path, scene, session, ids, intr, meas,
                         marker_height(args.marker_height, session, scene))


def seen_frames(m: CameraMeasurements, session, needs: str) -> CameraMeasurements:
    """The frames where the camera saw the target; none at all is the user's error."""
    vis = m.visible()
    if vis.n_seen == 0:
        raise UserError(f"camera {m.camera_id!r} never saw the target in {len(m.frames)} frames with a known position; "
                        f"{needs} distinct floor points", source=str(session.path))
    return vis
