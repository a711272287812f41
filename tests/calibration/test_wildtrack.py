"""`calibrate dataset wildtrack` on three real WILDTRACK frames (tests/data/wildtrack, with its
attribution): the scene's cameras put the ground-truth feet on the annotated boxes, the roll is
what makes the box centres line up, and a broken folder is one line (exit 2).

Measured on these 3 frames (99 person-frames, 432 boxes), the ground-truth feet projected through
each camera land this far from the box bottoms (median, px): CVLab1 6.3, CVLab2 5.4, CVLab3 7.1,
CVLab4 12.0, IDIAP1 11.7, IDIAP2 2.9, IDIAP3 11.9 (on all 200 shared frames: 6.9, 5.4, 8.8, 16.1,
9.6, 2.4, 11.9). The box centres' columns, against the ground truth at the boxes' centre height
(92.5 cm), are within 0.5-1.3 px median with the roll, 1.2-10 px without it.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.cli import main
from camnet.camera import PinholeCamera
from recordings.dataset import load_dataset

DATA = Path(__file__).resolve().parents[1] / "data" / "wildtrack"
CAMERAS = ("CVLab1", "CVLab2", "CVLab3", "CVLab4", "IDIAP1", "IDIAP2", "IDIAP3")
FEET_MEDIAN_PX = {"CVLab1": 6.3, "CVLab2": 5.4, "CVLab3": 7.1, "CVLab4": 12.0, "IDIAP1": 11.7, "IDIAP2": 2.9,
                  "IDIAP3": 11.9}


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("wildtrack") / "out"
    return out, _run_json(["dataset", "wildtrack", str(DATA), "-o", str(out), "--json"])


def _run_json(argv: list[str]) -> dict:
    proc = subprocess.run([sys.executable, "-m", "calibration.cli", *argv], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _pinhole(cam, roll=None) -> PinholeCamera:
    return PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics,
                                    cam.roll if roll is None else roll)


def test_the_scene_has_seven_tilted_rolled_cameras_in_cm(imported):
    out, report = imported
    d = load_dataset(out)
    scene = d.scene
    assert scene.units == "cm" and d.units == "cm" and scene.camera_ids == CAMERAS == d.camera_ids
    assert (d.n_frames, d.n_rows, int(d.seen.sum())) == (3, 99, 432) == (report["frames"], report["person_frames"],
                                                                           report["boxes"])
    assert d.frames.tolist() == [0, 1000, 1990]
    for cam in scene.cameras:
        assert 160 < cam.height < 350 and 8 < math.degrees(cam.tilt) < 21 and 0.4 < abs(math.degrees(cam.roll)) < 3
        assert cam.intrinsics.width == 1920 and cam.intrinsics.distortion == (0.0,) * 5
    # the room holds the annotated area (and the cameras, which stand outside it)
    assert scene.room.contains(np.array([[-300, -900], [900, 2700], [-300, 2700], [900, -900]])).all()
    assert 85 < scene.target_height < 100  # the box centres, cm above the floor
    text = (out / "scene.toml").read_text()
    assert "roll_deg = " in text and "[target]" in text and 'units = "cm"' in text
    # the ground truth is WILDTRACK's grid: X = -300 + 2.5 (id % 480), Y = -900 + 2.5 (id // 480)
    assert np.all((d.positions + [300, 900]) % 2.5 == 0)


def test_every_cameras_projection_of_the_feet_lands_on_its_boxes(imported):
    """Within a few pixels of the box bottoms (the medians in the module docstring); through any
    other camera the same feet land hundreds of pixels away, so the view order is right too."""
    out, report = imported
    d = load_dataset(out)
    got = {c["camera"]: c["feet_median_px"] for c in report["cameras"]}
    for cid, median in FEET_MEDIAN_PX.items():
        assert got[cid] == pytest.approx(median, abs=0.05), cid
        assert got[cid] < 15
    feet = np.column_stack([d.positions, np.zeros(d.n_rows)])
    bottoms = d.bottoms()
    for ci in range(len(CAMERAS)):
        for other, cam in enumerate(d.scene.cameras):
            if other == ci:
                continue
            uv, depth = _pinhole(cam).project(feet)
            s = d.seen[:, ci] & (depth > 0)
            assert np.median(np.linalg.norm(uv[s] - bottoms[s, ci], axis=1)) > 100


def test_the_roll_lines_the_box_centres_up(imported):
    """The box centre's column against the ground truth seen at the boxes' centre height: the
    measurement `calibrate noise` and `clusterhead score` use. Dropping the roll moves it by pixels."""
    out, _ = imported
    d = load_dataset(out)
    centres = d.centres()
    for ci, cam in enumerate(d.scene.cameras):
        s = d.seen[:, ci]
        pts = np.column_stack([d.positions[s], np.full(s.sum(), d.scene.target_height)])
        with_roll = np.median(np.abs(_pinhole(cam).project(pts)[0][:, 0] - centres[s, ci, 0]))
        without = np.median(np.abs(_pinhole(cam, roll=0.0).project(pts)[0][:, 0] - centres[s, ci, 0]))
        assert with_roll < 1.5 and with_roll < without, (cam.id, with_roll, without)
        if abs(math.degrees(cam.roll)) > 1:
            assert without > 3 * with_roll, (cam.id, with_roll, without)


def test_the_original_intrinsics_carry_the_lens(tmp_path, capsys):
    out = tmp_path / "orig"
    assert main(["dataset", "wildtrack", str(DATA), "-o", str(out), "--intrinsics", "original", "--frames", "1"]) == 0
    assert "next: calibrate noise" in capsys.readouterr().out
    d = load_dataset(out)
    assert d.n_frames == 1 and all(c.intrinsics.distortion[0] < -0.1 for c in d.scene.cameras)


def test_the_opencv_import_reads_wildtrack_s_own_files(imported, tmp_path, capsys):
    """`calibrate import` of the 14 XML files into a copy of the scene whose poses were lost gives
    them back (the floor is WILDTRACK's z = 0, in cm)."""
    out, _ = imported
    scene = tmp_path / "scene.toml"
    text = (out / "scene.toml").read_text()
    scene.write_text(text)
    from camnet.scene import load_scene, update_cameras

    truth = load_scene(scene)
    update_cameras(scene, {c: {"theta_deg": 0.0, "roll_deg": 0.0, "tilt_deg": 0.0} for c in CAMERAS})
    files = sorted(str(p) for p in (DATA / "calibrations").glob("intrinsic_zero/*.xml"))
    files += sorted(str(p) for p in (DATA / "calibrations").glob("extrinsic/*.xml"))
    assert main(["import", *files, "--scene", str(scene), "--floor", "xy", "--world-units", "cm"]) == 0
    capsys.readouterr()
    for a, b in zip(truth.cameras, load_scene(scene).cameras):
        assert np.allclose(a.position, b.position, atol=1e-5) and a.height == pytest.approx(b.height, abs=1e-5)
        for name in ("theta", "tilt", "roll"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), abs=1e-7)


def _copy(tmp_path: Path) -> Path:
    dst = tmp_path / "wt"
    shutil.copytree(DATA, dst)
    return dst


def _break_view(folder: Path) -> str:
    path = folder / "annotations_positions" / "00001000.json"
    people = json.loads(path.read_text())
    people[3]["views"] = [v for v in people[3]["views"] if v["viewNum"] != 4]
    path.write_text(json.dumps(people))
    return f"{path}: [3].views: has no view 4"


def _break_xml(folder: Path) -> str:
    path = folder / "calibrations" / "extrinsic" / "extr_CVLab3.xml"
    path.write_text(path.read_text()[:60])
    return f"{path}: not an OpenCV FileStorage file (XML or YAML)"


def _drop_node(folder: Path) -> str:
    path = folder / "calibrations" / "extrinsic" / "extr_IDIAP1.xml"
    path.write_text(path.read_text().replace("<tvec>", "<tvex>").replace("</tvec>", "</tvex>"))
    return f"{path}: tvec: no node tvec for camera IDIAP1"


def _drop_file(folder: Path) -> str:
    path = folder / "calibrations" / "intrinsic_zero" / "intr_IDIAP2.xml"
    path.unlink()
    return f"{path}: missing: camera IDIAP2 needs it"


def _drop_annotations(folder: Path) -> str:
    shutil.rmtree(folder / "annotations_positions")
    return f"{folder / 'annotations_positions'}: missing: not a WILDTRACK folder"


def _not_json(folder: Path) -> str:
    path = folder / "annotations_positions" / "00000000.json"
    path.write_text(path.read_text()[:500])
    return f"{path}: not JSON ("


def _bad_position(folder: Path) -> str:
    path = folder / "annotations_positions" / "00001990.json"
    people = json.loads(path.read_text())
    people[0]["positionID"] = 480 * 1440
    path.write_text(json.dumps(people))
    return f"{path}: [0].positionID: must be an integer in [0, 691200), got 691200"


@pytest.mark.parametrize("damage", [_break_view, _break_xml, _drop_node, _drop_file, _drop_annotations, _not_json,
                                    _bad_position])
def test_a_broken_folder_is_one_line_and_writes_nothing(tmp_path, capsys, damage):
    folder = _copy(tmp_path)
    expected = damage(folder)
    out = tmp_path / "out"
    assert main(["dataset", "wildtrack", str(folder), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {expected}"), err
    assert not out.exists()


def test_the_console_script_exits_2_with_one_line(tmp_path):
    folder = _copy(tmp_path)
    expected = _break_view(folder)
    proc = subprocess.run([sys.executable, "-m", "calibration.cli", "dataset", "wildtrack", str(folder), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == f"error: {expected} (WILDTRACK annotates every person " \
                                                           "in all 7 cameras; -1 boxes when out of view)"


def test_an_output_folder_that_is_not_a_dataset_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    assert main(["dataset", "wildtrack", str(DATA), "-o", str(out)]) == 2
    assert "not overwriting it" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
