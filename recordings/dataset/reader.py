"""Reading a dataset: `load_dataset` validates dataset.toml, people.csv and boxes.csv and raises
a one-line `DatasetError` naming the file, the key or line, and the reason."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from camnet.errors import read_user_text, read_user_toml
from camnet.fields import FieldReader
from camnet.images import MAX_IMAGE_SIDE
from camnet.scene import UNITS, Scene, load_scene
from recordings.dataset.model import (BOXES_FILE, BOXES_HEADER, DATASET_FILE, FORMAT_VERSION, MAX_FRAME_NUMBER,
                                      PEOPLE_FILE, PEOPLE_HEADER, Dataset, DatasetCamera, DatasetError)
from recordings.session.model import MAX_FPS

_TOP_KEYS = ("format_version", "units", "scene", "fps", "frames", "cameras", "meta")
_CAMERA_KEYS = ("id", "width", "height")


class _Check(FieldReader):
    error = DatasetError


def load_dataset(path: str | os.PathLike, with_scene: bool = True) -> Dataset:
    """Read and validate a dataset folder (or its dataset.toml); raises DatasetError in one line.

    `with_scene`: load and check the scene file named by dataset.toml (its units, cameras and room);
    off, the dataset is read alone (`scene` is None, `scene_file` still says which file it names).
    """
    path = Path(path)
    folder = path.parent if path.name == DATASET_FILE else path
    toml_path = folder / DATASET_FILE
    c = _Check(str(toml_path))
    if not folder.is_dir():
        raise DatasetError("no such dataset folder", source=str(folder))
    data = read_user_toml(toml_path, DatasetError, missing="no such file (not a dataset folder?)")
    c.keys(data, "", _TOP_KEYS)
    version = c.integer(c.require(data, "", "format_version"), "format_version", minimum=1)
    if version > FORMAT_VERSION:
        raise c.fail("format_version", f"is {version}, this camnet reads format {FORMAT_VERSION} (upgrade camnet)")
    units = c.string(c.require(data, "", "units"), "units", UNITS)
    fps = c.number(data["fps"], "fps", positive=True, maximum=MAX_FPS) if "fps" in data else None
    frames = _read_frames(c, c.require(data, "", "frames"))
    cameras = _read_cameras(c, c.require(data, "", "cameras"))
    meta = dict(c.table(data.get("meta", {}), "meta"))
    scene_file = _scene_name(c, folder, data["scene"]) if "scene" in data else None
    scene = _read_scene(c, folder / scene_file, units, cameras) if scene_file and with_scene else None

    rows = _read_people(folder / PEOPLE_FILE, frames)
    row_frame, person, positions, line_of = rows
    if scene is not None:
        _check_in_room(folder / PEOPLE_FILE, scene, positions, line_of)
    boxes = _read_boxes(folder / BOXES_FILE, frames, cameras, row_frame, person)
    return Dataset(units, cameras, frames, row_frame, person, positions, boxes, scene, scene_file, fps, meta, folder)


def _read_frames(c: _Check, value: Any) -> np.ndarray:
    if not isinstance(value, list):
        raise c.fail("frames", "must be an array of frame numbers")
    out = [c.integer(v, f"frames[{i}]", minimum=0, maximum=MAX_FRAME_NUMBER) for i, v in enumerate(value)]
    for i in range(1, len(out)):
        if out[i] <= out[i - 1]:
            raise c.fail(f"frames[{i}]", f"frame {out[i]} is not after {out[i - 1]}: frames must increase")
    return np.asarray(out, np.int64)


def _read_cameras(c: _Check, value: Any) -> tuple[DatasetCamera, ...]:
    if not isinstance(value, list) or not value:
        raise c.fail("cameras", "must be a non-empty array of tables ([[cameras]])")
    cams: list[DatasetCamera] = []
    for i, cd in enumerate(value):
        key = f"cameras[{i}]"
        cd = c.table(cd, key)
        c.keys(cd, key, _CAMERA_KEYS)
        cid = c.string(c.require(cd, key, "id"), f"{key}.id")
        if "," in cid or cid != cid.strip():
            raise c.fail(f"{key}.id", f"a camera id in a CSV column cannot hold commas or edge spaces: {cid!r}")
        if any(cam.camera_id == cid for cam in cams):
            raise c.fail(f"{key}.id", f"duplicate camera id {cid!r}")
        w = c.integer(c.require(cd, key, "width"), f"{key}.width", minimum=1, maximum=MAX_IMAGE_SIDE)
        h = c.integer(c.require(cd, key, "height"), f"{key}.height", minimum=1, maximum=MAX_IMAGE_SIDE)
        cams.append(DatasetCamera(cid, w, h))
    return tuple(cams)


def _scene_name(c: _Check, folder: Path, value: Any) -> str:
    name = c.string(value, "scene")
    p = Path(name)
    if p.is_absolute() or ".." in p.parts:
        raise c.fail("scene", f"must be a file inside the dataset folder, got {name!r}")
    if not (folder / p).is_file():
        raise c.fail("scene", f"{folder / p} is missing")
    return name


def _read_scene(c: _Check, path: Path, units: str, cameras: tuple[DatasetCamera, ...]) -> Scene:
    scene = load_scene(path)
    if scene.units != units:
        raise c.fail("units", f"is {units!r} but the scene {path} is in {scene.units!r}")
    for i, cam in enumerate(cameras):
        if cam.camera_id not in scene.camera_ids:
            raise c.fail(f"cameras[{i}].id", f"camera {cam.camera_id!r} is not in the scene {path}")
        intr = scene.cameras[scene.camera_ids.index(cam.camera_id)].intrinsics
        if intr is not None and (intr.width, intr.height) != (cam.width, cam.height):
            raise c.fail(f"cameras[{i}].width", f"the boxes are in {cam.width}x{cam.height} images but the scene's "
                                                f"intrinsics of {cam.camera_id!r} are for {intr.width}x{intr.height}")
    return scene


def _csv_rows(path: Path, header: tuple[str, ...]) -> list[tuple[int, list[str]]]:
    """(line number, fields) of a CSV file after its header line; blank lines skipped."""
    text = read_user_text(path, DatasetError).removeprefix("\ufeff")  # a spreadsheet's byte-order mark
    lines = text.splitlines()
    if not lines or tuple(f.strip() for f in lines[0].split(",")) != header:
        got = lines[0][:60] if lines else "an empty file"
        raise DatasetError(f"line 1: the header must be {','.join(header)!r}, got {got!r}", source=str(path))
    out = []
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = [f.strip() for f in line.split(",")]
        if len(fields) != len(header):
            raise DatasetError(f"line {no}: {len(fields)} fields, the header has {len(header)}", source=str(path))
        out.append((no, fields))
    return out


def _parse(path: Path, no: int, name: str, text: str, kind: Callable[[str], Any]) -> Any:
    try:
        v = kind(text)
    except ValueError:
        raise DatasetError(f"line {no}: {name} must be {'an integer' if kind is int else 'a number'}, "
                           f"got {text[:30]!r}", source=str(path)) from None
    if kind is float and not math.isfinite(v):
        raise DatasetError(f"line {no}: {name} must be finite, got {text!r}", source=str(path))
    return v


def _frame_index(path: Path, no: int, text: str, index: Mapping[int, int]) -> int:
    f = _parse(path, no, "frame", text, int)
    if f not in index:
        raise DatasetError(f"line {no}: frame {f} is not in dataset.toml's frames", source=str(path))
    return index[f]


def _read_people(path: Path, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """people.csv: (row_frame, person, positions, line numbers), sorted by frame then person."""
    index = {int(f): i for i, f in enumerate(frames)}
    rows = _csv_rows(path, PEOPLE_HEADER)
    n = len(rows)
    fr, pid, pos, line = np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 2)), np.empty(n, np.int64)
    for i, (no, (f, p, x, y)) in enumerate(rows):
        fr[i] = _frame_index(path, no, f, index)
        pid[i] = _parse(path, no, "person", p, int)
        if not 0 <= pid[i] < 2**31:
            raise DatasetError(f"line {no}: person must be an integer in [0, 2^31), got {p}", source=str(path))
        pos[i] = (_parse(path, no, "x", x, float), _parse(path, no, "y", y, float))
        line[i] = no
    order = np.lexsort((pid, fr))
    fr, pid, pos, line = fr[order], pid[order], pos[order], line[order]
    dup = np.flatnonzero((np.diff(fr) == 0) & (np.diff(pid) == 0))
    if len(dup):
        a, b = sorted((int(line[dup[0]]), int(line[dup[0] + 1])))
        raise DatasetError(f"line {b}: person {pid[dup[0]]} of frame {frames[fr[dup[0]]]} is also on line {a}",
                           source=str(path))
    return fr, pid, pos, line


def _check_in_room(path: Path, scene: Scene, positions: np.ndarray, line_of: np.ndarray) -> None:
    if not len(positions):
        return
    inside = scene.room.contains(positions, tolerance=1e-3)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise DatasetError(f"line {line_of[i]}: position {positions[i].tolist()} is outside the scene's room "
                           f"({scene.source})", source=str(path))


def _read_boxes(path: Path, frames: np.ndarray, cameras: tuple[DatasetCamera, ...], row_frame: np.ndarray,
                person: np.ndarray) -> np.ndarray:
    """boxes.csv as an (N, C, 4) array aligned with people.csv's rows, NaN where there is no box."""
    index = {int(f): i for i, f in enumerate(frames)}
    cam_index = {c.camera_id: i for i, c in enumerate(cameras)}
    row_of = {(int(f), int(p)): i for i, (f, p) in enumerate(zip(row_frame, person))}
    boxes = np.full((len(person), len(cameras), 4), np.nan)
    for no, (f, p, cid, *coords) in _csv_rows(path, BOXES_HEADER):
        fi = _frame_index(path, no, f, index)
        pi = _parse(path, no, "person", p, int)
        row = row_of.get((fi, pi))
        if row is None:
            raise DatasetError(f"line {no}: person {pi} of frame {f} is not in {PEOPLE_FILE} (a box needs its ground "
                               "truth)", source=str(path))
        ci = cam_index.get(cid)
        if ci is None:
            raise DatasetError(f"line {no}: camera {cid!r} is not in dataset.toml's cameras "
                               f"({', '.join(cam_index)})", source=str(path))
        if not np.isnan(boxes[row, ci, 0]):
            raise DatasetError(f"line {no}: a second box of person {pi} in frame {f} for camera {cid!r}",
                               source=str(path))
        b = [_parse(path, no, name, v, float) for name, v in zip(BOXES_HEADER[3:], coords)]
        _check_box(path, no, b, cameras[ci])
        boxes[row, ci] = b
    return boxes


def _check_box(path: Path, no: int, b: list[float], cam: DatasetCamera) -> None:
    xmin, ymin, xmax, ymax = b
    if not (xmin < xmax and ymin < ymax):
        raise DatasetError(f"line {no}: an empty box (xmin < xmax and ymin < ymax are needed), got {b}",
                           source=str(path))
    if xmax < 0 or xmin > cam.width or ymax < 0 or ymin > cam.height:
        raise DatasetError(f"line {no}: the box {b} lies outside camera {cam.camera_id!r}'s {cam.width}x{cam.height} "
                           "image (a person out of view has no box)", source=str(path))


def describe(d: Dataset) -> str:
    """One line about a dataset, for commands that read one."""
    boxes = int(d.seen.sum())
    return (f"{d.path}: {d.n_frames} frames, {d.n_rows} person-frames, {len(set(d.person.tolist()))} people, "
            f"{len(d.cameras)} cameras, {boxes} boxes, units {d.units}")

