"""Writing a dataset: `write_dataset` checks it (`check_dataset`) and writes people.csv,
boxes.csv, the scene (when it has one) and dataset.toml last, each atomically, so a folder with a
dataset.toml holds a whole dataset."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from camnet.files import atomic_write_text, toml_float, toml_value
from camnet.scene import save_scene
from recordings.dataset.model import (BOXES_FILE, BOXES_HEADER, DATASET_FILE, FORMAT_VERSION, PEOPLE_FILE,
                                      PEOPLE_HEADER, Dataset, check_dataset)


def _num(v: float) -> str:
    """A CSV number: integral values without a decimal point (pixel boxes), others round-tripping."""
    v = float(v)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def people_csv(d: Dataset) -> str:
    lines = [",".join(PEOPLE_HEADER)]
    frames = d.frames[d.row_frame]
    lines += [f"{f},{p},{_num(x)},{_num(y)}" for f, p, (x, y) in zip(frames.tolist(), d.person.tolist(),
                                                                       d.positions.tolist())]
    return "\n".join(lines) + "\n"


def boxes_csv(d: Dataset) -> str:
    """One line per box: frame, person, camera, then rows in people.csv's order, cameras in dataset order."""
    lines = [",".join(BOXES_HEADER)]
    seen = d.seen
    frames = d.frames[d.row_frame].tolist()
    persons = d.person.tolist()
    ids = d.camera_ids
    for row, ci in zip(*np.nonzero(seen)):
        b = d.boxes[row, ci]
        lines.append(f"{frames[row]},{persons[row]},{ids[ci]},{_num(b[0])},{_num(b[1])},{_num(b[2])},{_num(b[3])}")
    return "\n".join(lines) + "\n"


def dataset_toml(d: Dataset) -> str:
    out = ["# camnet dataset: detections and ground truth, no video; format: docs/recordings.md",
           f"format_version = {FORMAT_VERSION}", f'units = "{d.units}"']
    if d.scene_file:
        out.append(f"scene = {toml_value(d.scene_file)}")
    if d.fps is not None:
        out.append(f"fps = {toml_float(d.fps)}")
    out.append(f"frames = {toml_value([int(f) for f in d.frames])}")
    if d.meta:
        out += ["", "[meta]"] + [f"{k} = {toml_value(v)}" for k, v in d.meta.items()]
    for cam in d.cameras:
        out += ["", "[[cameras]]", f"id = {toml_value(cam.camera_id)}", f"width = {cam.width}",
                f"height = {cam.height}"]
    return "\n".join(out) + "\n"


def write_dataset(folder: str | os.PathLike, d: Dataset, scene_header: str = "") -> Path:
    """Write `d` into `folder` (created if needed); its scene too when `d.scene` and `d.scene_file`
    are set. Returns the folder. Raises DatasetError (one line) if `d` breaks the format's laws."""
    folder = Path(folder)
    check_dataset(d, str(folder / DATASET_FILE))
    if d.scene is not None and d.scene.units != d.units:
        raise ValueError(f"the dataset is in {d.units} but its scene in {d.scene.units}")
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / PEOPLE_FILE, people_csv(d))
    atomic_write_text(folder / BOXES_FILE, boxes_csv(d))
    if d.scene is not None and d.scene_file:
        save_scene(d.scene, folder / d.scene_file, scene_header)
    atomic_write_text(folder / DATASET_FILE, dataset_toml(d))
    return folder
