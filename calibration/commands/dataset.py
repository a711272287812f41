"""`calibrate dataset`: a multi-view dataset in its own layout as a camnet dataset and scene.

    calibrate dataset wildtrack DIR -o OUT [--intrinsics zero|original] [--frames N] [--json]

Writes OUT/scene.toml (the cameras' intrinsics, distortion, position, height, theta, tilt, roll;
the room; `[target] height` from the boxes) and OUT/dataset.toml, people.csv, boxes.csv
(recordings.dataset, docs/recordings.md), then prints per camera how far the ground-truth feet
project from the box bottoms. Next: `calibrate noise OUT` fits sigma_o and zeta into OUT/scene.toml.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from calibration.commands.common import emit_json, print_table, writing
from calibration.dataset_fit import feet_check
from calibration.wildtrack import wildtrack
from camnet.cli import number
from camnet.errors import UserError
from recordings.dataset import DATASET_FILE, Dataset, write_dataset

FORMATS = ("wildtrack",)


@dataclass(frozen=True)
class DatasetCameraReport:
    """One camera as written to the scene (degrees, scene units), and its feet check (pixels)."""

    camera: str
    position: list[float]
    height: float
    theta_deg: float
    tilt_deg: float
    roll_deg: float
    fov_deg: float
    fx: float
    boxes: int
    feet_median_px: float
    feet_p90_px: float


@dataclass(frozen=True)
class DatasetReport:
    """What `calibrate dataset --json` prints."""

    command: str
    format: str
    source: str
    output: str
    units: str
    frames: int
    person_frames: int
    people: int
    boxes: int
    target_height: float | None
    cameras: list[DatasetCameraReport]


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("dataset", help="a multi-view dataset (WILDTRACK) as a camnet dataset and scene")
    s.add_argument("format", choices=FORMATS, help="the dataset's layout")
    s.add_argument("dir", metavar="DIR", help="the dataset's folder, in its own layout")
    s.add_argument("-o", "--output", required=True, metavar="OUT", help="folder to write the dataset and scene to")
    s.add_argument("--intrinsics", choices=("zero", "original"), default="zero",
                   help="WILDTRACK's intrinsic_zero (its annotated, undistorted images; default) or "
                        "intrinsic_original (the distorted videos)")
    s.add_argument("--frames", type=number(1, 10**9, integer=True), default=None, metavar="N",
                   help="only the first N annotated frames (default: all)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.set_defaults(func=run)
    return s


def _check_output(out: Path) -> None:
    """OUT is new, empty or a dataset already (rewritten); anything else is kept from harm."""
    if out.exists() and not out.is_dir():
        raise UserError("exists and is not a folder", source=str(out))
    if out.is_dir() and any(out.iterdir()) and not (out / DATASET_FILE).is_file():
        raise UserError(f"is a folder with files but no {DATASET_FILE}: not overwriting it (give a new or empty "
                        "folder)", source=str(out))


def _reports(d: Dataset) -> list[DatasetCameraReport]:
    checks = {c.camera_id: c for c in feet_check(d)}
    out = []
    for cam in d.scene.cameras:
        c = checks[cam.id]
        out.append(DatasetCameraReport(cam.id, [float(x) for x in cam.position], float(cam.height),
                                       math.degrees(cam.theta), math.degrees(cam.tilt), math.degrees(cam.roll),
                                       math.degrees(cam.fov), cam.intrinsics.fx, c.boxes, c.median_px, c.p90_px))
    return out


def _print(report: DatasetReport) -> None:
    u = report.units
    print(f"{report.source} ({report.format}): {report.frames} frames, {report.person_frames} person-frames, "
          f"{report.people} people, {report.boxes} boxes")
    print_table(["camera", f"position ({u})", "height", "θ deg", "tilt deg", "roll deg", "fov deg", "fx", "boxes",
                 "feet px (median)", "p90"],
                [[c.camera, f"{c.position[0]:.1f}, {c.position[1]:.1f}", c.height, c.theta_deg, c.tilt_deg,
                  c.roll_deg, c.fov_deg, c.fx, c.boxes, c.feet_median_px, c.feet_p90_px] for c in report.cameras])
    if report.target_height is not None:
        print(f"target height (box centres above the floor, median): {report.target_height:g} {u}")
    print(f"wrote {report.output} ({DATASET_FILE}, people.csv, boxes.csv, scene.toml); "
          f"next: calibrate noise {report.output}")


def run(args) -> int:
    out = Path(args.output)
    _check_output(out)
    d = wildtrack(args.dir, args.intrinsics, args.frames)
    header = (f"WILDTRACK ({args.dir}, intrinsic_{args.intrinsics}) by `calibrate dataset wildtrack`.\n"
              "sigma_o and zeta are the paper's until `calibrate noise` fits them to the boxes.")
    writing(out, lambda: write_dataset(out, d, header))
    report = DatasetReport("dataset", args.format, str(args.dir), str(out), d.units, d.n_frames, d.n_rows,
                           len(set(d.person.tolist())), int(d.seen.sum()), d.scene.target_height, _reports(d))
    if args.json:
        emit_json(report)
        return 0
    _print(report)
    return 0
