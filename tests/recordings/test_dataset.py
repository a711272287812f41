"""The dataset format (recordings/dataset/): what the writer writes reads back the same, and every
broken file is refused in one line naming the file, the line or key, and the reason."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camnet.scene import Intrinsics
from recordings.dataset import (BOXES_FILE, DATASET_FILE, PEOPLE_FILE, Dataset, DatasetCamera, DatasetError,
                                load_dataset, write_dataset)
from tests.recordings.conftest import run_py, small_scene

NAN4 = [np.nan] * 4


def small_dataset(with_scene: bool = True) -> Dataset:
    """Three frames, two cameras of 320x240, four person-frames, one person out of one camera's view."""
    scene = small_scene(2)
    intr = Intrinsics.from_fov(320, 240, math.radians(60))
    cams = tuple(replace(c, intrinsics=intr) for c in scene.cameras)
    scene = replace(scene, cameras=cams)
    boxes = np.array([
        [[10, 20, 40, 200], [100, 50, 130, 230.5]],
        [[200, 30, 240, 210], NAN4],
        [[-15, 0, 20, 120], [300, 100, 330, 250]],  # boxes may reach past the border
        [[50, 60, 70, 100], [60, 70, 80, 110]],
    ], float)
    return Dataset(scene.units, tuple(DatasetCamera(c.id, 320, 240) for c in cams), np.array([0, 10, 20]),
                   np.array([0, 0, 1, 2]), np.array([3, 7, 3, 7]),
                   np.array([[100.0, 100.0], [150.5, 80.25], [101.0, 99.0], [60.0, 200.0]]), boxes,
                   scene if with_scene else None, "scene.toml" if with_scene else None, 10.0,
                   {"source": "a test"})


def assert_same(a: Dataset, b: Dataset) -> None:
    assert a.units == b.units and a.cameras == b.cameras and a.fps == b.fps and dict(a.meta) == dict(b.meta)
    for name in ("frames", "row_frame", "person", "positions", "boxes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_a_written_dataset_reads_back_the_same(tmp_path):
    d = small_dataset()
    write_dataset(tmp_path / "ds", d)
    back = load_dataset(tmp_path / "ds")
    assert_same(d, back)
    assert back.scene is not None and back.scene.camera_ids == d.scene.camera_ids
    assert back.path == tmp_path / "ds" and back.scene_file == "scene.toml"
    # the accessors a scorer uses
    assert back.rows_of(0) == slice(0, 2) and back.rows_of(1) == slice(2, 3) and back.rows_of(2) == slice(3, 4)
    assert back.seen.tolist() == [[True, True], [True, False], [True, True], [True, True]]
    np.testing.assert_allclose(back.centres()[0, 1], [115.0, 140.25])
    np.testing.assert_allclose(back.bottoms()[2, 0], [2.5, 120.0])
    assert np.isnan(back.centres()[1, 1]).all()
    assert back.camera_index(d.camera_ids[1]) == 1


def test_without_a_scene_and_from_its_toml_path(tmp_path):
    d = small_dataset(with_scene=False)
    write_dataset(tmp_path, d)
    back = load_dataset(tmp_path / DATASET_FILE)
    assert_same(d, back)
    assert back.scene is None and not (tmp_path / "scene.toml").exists()


def test_rows_are_sorted_however_people_csv_lists_them(tmp_path):
    write_dataset(tmp_path, small_dataset())
    lines = (tmp_path / PEOPLE_FILE).read_text().splitlines()
    (tmp_path / PEOPLE_FILE).write_text("\n".join([lines[0]] + lines[:0:-1]) + "\n")
    assert_same(small_dataset(), load_dataset(tmp_path))


def test_a_spreadsheet_s_csv_reads_too(tmp_path):
    """Windows line ends, a byte-order mark, spaces after the commas, blank lines."""
    write_dataset(tmp_path, small_dataset())
    for name in (PEOPLE_FILE, BOXES_FILE):
        text = (tmp_path / name).read_text().replace(",", ", ").replace("\n", "\r\n\r\n")
        (tmp_path / name).write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert_same(small_dataset(), load_dataset(tmp_path))


def test_the_writer_refuses_a_broken_dataset(tmp_path):
    d = small_dataset()
    with pytest.raises(DatasetError, match="sorted by frame then person"):
        write_dataset(tmp_path, replace(d, person=np.array([7, 3, 3, 7])))
    with pytest.raises(DatasetError, match="outside the 320x240 image"):
        write_dataset(tmp_path, replace(d, boxes=d.boxes + 1000))
    assert not (tmp_path / DATASET_FILE).exists()


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, text[:300])
    path.write_text(text.replace(old, new, 1))


BAD = [
    # (file, old, new, what the one line must say)
    (DATASET_FILE, "format_version = 1", "format_version = 9", "format_version: is 9"),
    (DATASET_FILE, 'units = "inch"', 'units = "m"', "units: is 'm' but the scene"),
    (DATASET_FILE, "frames = [0, 10, 20]", "frames = [0, 20, 10]", "frames[2]: frame 10 is not after 20"),
    (DATASET_FILE, "width = 320", "width = 640", "cameras[0].width: the boxes are in 640x240"),
    (DATASET_FILE, "[meta]", "colour = 1\n[meta]", "colour: unknown key"),
    (PEOPLE_FILE, "frame,person,x,y", "frame,id,x,y", "line 1: the header must be"),
    (PEOPLE_FILE, "10,3,", "15,3,", "line 4: frame 15 is not in dataset.toml's frames"),
    (PEOPLE_FILE, "0,7,150.5", "0,3,150.5", "line 3: person 3 of frame 0 is also on line 2"),
    (PEOPLE_FILE, "150.5", "nan", "line 3: x must be finite"),
    (PEOPLE_FILE, "0,7,150.5", "0,7.5,150.5", "line 3: person must be an integer"),
    (PEOPLE_FILE, "0,7,150.5,80.25", "0,7,1e6,80.25", "line 3: position [1000000.0, 80.25] is outside the scene's room"),
    (BOXES_FILE, "\n0,3,", "\n0,4,", "line 2: person 4 of frame 0 is not in people.csv"),
    (BOXES_FILE, ",40,200", ",5,200", "line 2: an empty box"),
    (BOXES_FILE, "10,20,40,200", "1000,20,1040,200", "lies outside camera"),
    (BOXES_FILE, "10,20,40,200", "10,20,40", "line 2: 6 fields, the header has 7"),
]


@pytest.mark.parametrize("name,old,new,reason", BAD, ids=[b[3][:40] for b in BAD])
def test_a_broken_file_is_refused_in_one_line(tmp_path, name, old, new, reason):
    write_dataset(tmp_path, small_dataset())
    _edit(tmp_path / name, old, new)
    with pytest.raises(DatasetError) as err:
        load_dataset(tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and reason in msg, msg
    assert str(tmp_path / name) in msg or name in msg


def test_a_box_naming_an_unknown_camera_or_twice_the_same(tmp_path):
    d = small_dataset()
    write_dataset(tmp_path, d)
    cam = d.camera_ids[0]
    _edit(tmp_path / BOXES_FILE, f",{cam},10,20", ",nocam,10,20")
    with pytest.raises(DatasetError, match="line 2: camera 'nocam' is not in dataset.toml's cameras"):
        load_dataset(tmp_path)
    write_dataset(tmp_path, d)
    lines = (tmp_path / BOXES_FILE).read_text().splitlines()
    (tmp_path / BOXES_FILE).write_text("\n".join(lines + [lines[1]]) + "\n")
    with pytest.raises(DatasetError, match=f"a second box of person 3 in frame 0 for camera '{cam}'"):
        load_dataset(tmp_path)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path)
    write_dataset(tmp_path, small_dataset())
    (tmp_path / BOXES_FILE).unlink()
    with pytest.raises(DatasetError, match=f"{BOXES_FILE}: no such file"):
        load_dataset(tmp_path)
    (tmp_path / "scene.toml").unlink()
    with pytest.raises(DatasetError, match="scene: .*scene.toml is missing"):
        load_dataset(tmp_path)


def test_a_camera_of_the_dataset_must_be_in_the_scene(tmp_path):
    d = small_dataset()
    write_dataset(tmp_path, d)
    _edit(tmp_path / DATASET_FILE, f'id = "{d.camera_ids[1]}"', 'id = "elsewhere"')
    with pytest.raises(DatasetError, match="cameras\\[1\\].id: camera 'elsewhere' is not in the scene"):
        load_dataset(tmp_path)
    with pytest.raises(DatasetError, match="boxes.csv: line 3: camera 'cam06' is not in dataset.toml's cameras"):
        load_dataset(tmp_path, with_scene=False)  # without the scene, the boxes still name a camera it lacks


@st.composite
def datasets(draw) -> Dataset:
    """Any valid dataset without a scene: frames with or without people, boxes past the border,
    fractional pixels, cameras without a box of someone."""
    n_cams = draw(st.integers(1, 3))
    cams = tuple(DatasetCamera(f"c{i}", draw(st.integers(1, 4000)), draw(st.integers(1, 3000))) for i in range(n_cams))
    frames = np.array(sorted(draw(st.sets(st.integers(0, 10**7), min_size=1, max_size=5))), np.int64)
    rows = sorted(draw(st.sets(st.tuples(st.integers(0, len(frames) - 1), st.integers(0, 2**31 - 1)), max_size=8)))
    n = len(rows)
    coord = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
    positions = np.array([[draw(coord), draw(coord)] for _ in range(n)]).reshape(n, 2)
    boxes = np.full((n, n_cams, 4), np.nan)
    for r in range(n):
        for c, cam in enumerate(cams):
            if draw(st.booleans()):
                x0 = draw(st.floats(-cam.width, cam.width - 0.5))
                y0 = draw(st.floats(-cam.height, cam.height - 0.5))
                x1 = draw(st.floats(max(x0, 0.0) + 0.25, 3.0 * cam.width))
                y1 = draw(st.floats(max(y0, 0.0) + 0.25, 3.0 * cam.height))
                boxes[r, c] = (x0, y0, x1, y1)
    return Dataset("m", cams, frames, np.array([f for f, _ in rows], np.int64), np.array([p for _, p in rows], np.int64),
                   positions, boxes, fps=draw(st.none() | st.floats(0.01, 1000)),
                   meta=draw(st.dictionaries(st.sampled_from(["source", "recipe", "note"]), st.text(max_size=20))))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(datasets())
def test_any_dataset_reads_back_exactly_what_was_written(tmp_path, d):
    folder = tmp_path / "any"
    write_dataset(folder, d)
    assert_same(d, load_dataset(folder))


def test_the_check_command_describes_or_prints_one_line(tmp_path):
    write_dataset(tmp_path / "ds", small_dataset())
    ok = run_py("-m", "recordings.dataset", str(tmp_path / "ds"))
    assert ok.returncode == 0 and "3 frames, 4 person-frames, 2 people, 2 cameras, 7 boxes" in ok.stdout
    _edit(tmp_path / "ds" / BOXES_FILE, ",40,200", ",5,200")
    bad = run_py("-m", "recordings.dataset", str(tmp_path / "ds"))
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'ds' / BOXES_FILE}: line 2: an empty box (xmin < xmax and ymin < ymax are needed), "
        "got [10.0, 20.0, 5.0, 200.0]"]
