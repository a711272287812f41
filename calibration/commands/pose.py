"""`calibrate pose`: each camera's yaw theta (and, if asked, position and focal length) from a
recorded calibration session, into the scene.

    calibrate pose SESSION --scene SCENE [--refine position,focal] [--loss soft_l1] [--plot PNG]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration.commands.common import (SessionInputs, emit_json, print_table, scene_camera, seen_frames,
                                         session_inputs, write_scene, writing, written_line)
from calibration.commands.flags import add_session_arguments, id_list, naming_flags
from calibration.plots import plot_pose
from calibration.pose import (LOSSES, REFINABLE, PoseFit, fit_pose, horizontal_fov, min_points, missed_points,
                              predicted_bearings, scale_focal)
from camnet.errors import UserError
from camnet.scene import intrinsics_to_table
from clusterhead.core.geometry import scene_segments


@dataclass(frozen=True)
class CameraPoseReport:
    """One camera's pose fit as `--json` prints it (angles in degrees, lengths in scene units)."""

    camera: str
    theta_deg: float
    theta_std_deg: float
    theta_before_deg: float
    position: np.ndarray  # (2,) as written (on the wall when it came out outside the room)
    position_std: np.ndarray | None
    focal_scale: float
    position_clamped_from: np.ndarray | None  # the fitted position outside the room, if it was
    points: int
    measurements: int
    rms_deg: float
    rms_lateral: float
    outliers: int
    edge: int
    outlier_frames: np.ndarray
    missed: int
    missed_frames: np.ndarray
    missed_groups: list[int]


@dataclass(frozen=True)
class PoseReport:
    """What `calibrate pose --json` prints."""

    command: str
    scene: str
    session: str
    written: bool
    refine: list[str]
    loss: str
    units: str
    cameras: list[CameraPoseReport]


@dataclass(frozen=True)
class _CameraResult:
    fit: PoseFit
    predicted: np.ndarray  # (N,) bearings of the seen points under the fitted pose, radians
    update: dict[str, Any]  # the scene's new values for this camera
    report: CameraPoseReport
    row: list[Any]  # the text table's row


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("pose", help="theta (and position, focal length) from a calibration session")
    add_session_arguments(s)
    s.add_argument("--refine", default="", help="also refine: position, focal (comma separated)")
    s.add_argument("--loss", default="soft_l1", choices=LOSSES, help="robust loss (default soft_l1)")
    s.set_defaults(func=run)
    return s


def _refine(value: str) -> tuple[str, ...]:
    refine = tuple(id_list(value) or ())
    bad = [r for r in refine if r not in REFINABLE]
    if bad:
        raise UserError(f"cannot refine {', '.join(bad)} (choose from {', '.join(REFINABLE)})", source="--refine")
    return refine


def _onto_wall(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The point of the room's boundary polygon nearest to `p` (scene units)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-300), 0, 1)
    q = a + t[:, None] * ab
    return q[np.argmin(np.linalg.norm(q - p, axis=1))]


def _fit_camera(cid: str, inputs: SessionInputs, refine: tuple[str, ...], loss: str, blockers) -> _CameraResult:
    scene, session = inputs.scene, inputs.session
    cam, k, m = scene_camera(scene, cid), inputs.intrinsics[cid], inputs.measurements[cid]
    vis = seen_frames(m, session, f"pose needs at least {min_points(refine)}")
    with naming_flags({"loss": "--loss"}):
        fit = fit_pose(cid, vis.points, vis.columns, k, cam.position, cam.theta, cam.tilt, refine, loss, cam.height,
                       inputs.marker_height, source=str(session.path), groups=vis.groups, roll=cam.roll)
    k_new = scale_focal(k, fit.focal_scale)
    missed = missed_points(m.points, m.seen, fit.position, fit.theta, k_new, cam.tilt, blockers, roll=cam.roll)
    update: dict[str, Any] = {"theta_deg": round(math.degrees(fit.theta), 6)}
    clamped, pos = None, fit.position
    if "position" in refine:
        if not scene.room.contains(pos[None, :])[0]:
            # a camera on a wall comes out a little outside about half the time: put it on the wall
            clamped, pos = pos, _onto_wall(pos, scene.room.boundary)
        update["position"] = [round(float(x), 6) for x in pos]
    if "focal" in refine:
        update["intrinsics"] = intrinsics_to_table(k_new)
        update["fov_deg"] = round(math.degrees(horizontal_fov(k_new, cam.tilt, cam.roll)), 6)
    report = CameraPoseReport(
        cid, math.degrees(fit.theta), math.degrees(fit.theta_std), math.degrees(cam.theta), pos, fit.position_std,
        fit.focal_scale, clamped, fit.n_points, fit.n_measurements, fit.rms_deg, fit.rms_lateral,
        int(fit.outliers.sum()), int(fit.edge.sum()), vis.frames[fit.outliers], len(missed), m.frames[missed],
        sorted({int(g) for g in m.groups[missed]}))
    row = [cid, f"{math.degrees(cam.theta):.3f}", f"{math.degrees(fit.theta):.3f} ±{math.degrees(fit.theta_std):.3f}",
           f"{pos[0]:.2f}, {pos[1]:.2f}" if "position" in refine else "-",
           f"{k_new.fx:.1f}" if "focal" in refine else "-", fit.n_points, fit.n_measurements,
           fit.rms_deg, fit.rms_lateral, int(fit.outliers.sum()), int(fit.edge.sum()), len(missed)]
    return _CameraResult(fit, predicted_bearings(vis.points, fit.position, fit.theta), update, report, row)


def _print(report: PoseReport, rows: list[list[Any]], units: str) -> None:
    print_table(["camera", "θ before", "θ after (deg)", "position", "fx", "points", "meas", "rms deg",
                 f"rms {units}", "outliers", "edge", "missed"], rows)
    for rep in report.cameras:
        if rep.position_clamped_from is not None:
            x, y = rep.position_clamped_from
            print(f"  {rep.camera}: fitted position ({x:.2f}, {y:.2f}) is outside the room; put on the wall")
        if rep.missed:
            g = rep.missed_groups
            print(f"  {rep.camera}: should have seen the target but did not in {rep.missed} frames "
                  f"(placements {', '.join(map(str, g[:10]))}{', ...' if len(g) > 10 else ''})")


def run(args) -> int:
    refine = _refine(args.refine)
    inputs = session_inputs(args, "pose")
    blockers = scene_segments(inputs.scene)
    results = [_fit_camera(cid, inputs, refine, args.loss, blockers) for cid in inputs.camera_ids]
    if args.plot:  # before the scene: a plot that cannot be written leaves the scene untouched
        fits = [r.fit for r in results]
        predicted = {r.fit.camera_id: r.predicted for r in results}
        writing(args.plot, lambda: plot_pose(fits, predicted, args.plot))
    written = write_scene(inputs.scene_path, {r.fit.camera_id: r.update for r in results}, args.dry_run)
    report = PoseReport("pose", str(inputs.scene_path), str(inputs.session.path), written, list(refine), args.loss,
                        inputs.scene.units, [r.report for r in results])
    if args.json:
        emit_json(report)
        return 0
    _print(report, [r.row for r in results], inputs.scene.units)
    print(written_line(written, inputs.scene_path))
    return 0
