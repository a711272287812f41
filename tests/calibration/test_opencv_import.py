"""`calibrate import` of OpenCV FileStorage files (XML and YAML, written by OpenCV itself here):
the pose comes back with its roll, a split intr_/extr_ pair is one camera, export keeps the roll,
and a file that is not a calibration is one line naming the file and the node (exit 2)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.cli import main
from camnet.camera import rotation
from camnet.scene import load_scene

from .conftest import bytes_of
from .test_interop import _scene_text

# the golden camera: 35 deg down, rolled 3 deg, with lens distortion, in a 3 m room (world in mm)
POSE = {"position": (0.4, -0.6), "height": 2.2, "theta_deg": 30.0, "tilt_deg": 35.0, "roll_deg": 3.0}
K = np.array([[1400.0, 0.0, 950.0], [0.0, 1395.0, 530.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.21, 0.08, 0.001, -0.0005, -0.01])


def _rt(world_scale: float = 1000.0) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's rvec, tvec (world = the floor frame, z up, millimetres) of the golden camera."""
    r = rotation(math.radians(POSE["theta_deg"]), math.radians(POSE["tilt_deg"]), math.radians(POSE["roll_deg"]))
    centre = np.array([*POSE["position"], POSE["height"]]) * world_scale
    return cv2.Rodrigues(r)[0], -r @ centre


def _write(path: Path, nodes: dict) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, value in nodes.items():
        fs.write(name, value)
    fs.release()
    return path


def _scene(tmp_path: Path) -> Path:
    scene = tmp_path / "scene.toml"
    scene.write_text(_scene_text("m", 3.0))
    return scene


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _assert_golden(cam) -> None:
    assert np.allclose(cam.position, POSE["position"], atol=1e-6)
    assert cam.height == pytest.approx(POSE["height"], abs=1e-6)
    for name in ("theta", "tilt", "roll"):
        assert math.degrees(getattr(cam, name)) == pytest.approx(POSE[f"{name}_deg"], abs=1e-6), name
    i = cam.intrinsics
    assert (i.fx, i.fy, i.cx, i.cy) == (1400.0, 1395.0, 950.0, 530.0)
    assert np.allclose(i.distortion, DIST)


def test_one_yaml_file_gives_the_pose_with_its_roll(tmp_path, capsys):
    """OpenCV's calibration sample's nodes (image size, matrix, distortion) and a pose, as YAML."""
    rvec, tvec = _rt()
    src = _write(tmp_path / "cam_1.yml", {"image_width": 1920, "image_height": 1080, "camera_matrix": K,
                                          "distortion_coefficients": DIST.reshape(5, 1), "rvec": rvec, "tvec": tvec})
    assert src.read_text().startswith("%YAML")
    scene = _scene(tmp_path)
    assert main(["import", str(src), "--scene", str(scene), "--floor", "xy", "--world-units", "mm", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["format"] == "opencv" and res["written"]
    assert res["cameras"][0]["roll_deg"] == pytest.approx(3.0, abs=1e-9)
    cam = load_scene(scene).cameras[1]
    _assert_golden(cam)
    assert (cam.intrinsics.width, cam.intrinsics.height) == (1920, 1080)
    assert "roll_deg = 3.0" in scene.read_text() and "the lab's label on camera 1" in scene.read_text()


def test_a_split_xml_pair_is_one_camera_and_export_keeps_the_roll(tmp_path, capsys):
    """WILDTRACK's layout: intr_NAME.xml (matrix, distortion) + extr_NAME.xml (rvec, tvec), no size."""
    rvec, tvec = _rt()
    intr = _write(tmp_path / "intr_cam_2.xml", {"camera_matrix": K, "distortion_coefficients": DIST.reshape(5, 1)})
    extr = _write(tmp_path / "extr_cam_2.xml", {"rvec": rvec, "tvec": tvec})
    scene = _scene(tmp_path)
    args = ["import", str(intr), str(extr), "--scene", str(scene), "--floor", "xy", "--world-units", "mm"]
    before = bytes_of(scene)
    assert main(args) == 2  # no image size anywhere
    assert _error(capsys) == (f"error: {intr}: image_width: no node image_width for camera cam_2: give the image "
                              "size (--image-size WxH)")
    assert bytes_of(scene) == before
    assert main([*args, "--image-size", "1920x1080"]) == 0
    capsys.readouterr()
    _assert_golden(load_scene(scene).cameras[2])
    # now the scene knows the size: a second import needs no flag; export and import back keep the roll
    assert main(args) == 0
    out = tmp_path / "calibration.toml"
    assert main(["export", "--scene", str(scene), "-o", str(out), "--cameras", "cam_2"]) == 0
    (tmp_path / "fresh").mkdir()
    fresh = _scene(tmp_path / "fresh")
    assert main(["import", str(out), "--scene", str(fresh), "--floor", "xy"]) == 0
    _assert_golden(load_scene(fresh).cameras[2])


@pytest.mark.parametrize("files, words", [
    ({"bad.xml": "<?xml version=\"1.0\"?>\n<opencv_storage>\n<rvec>1 2 3</rvec>\n<tvec>"},
     ["bad.xml: not an OpenCV FileStorage file (XML or YAML)"]),
    ({"cam_1.yml": "%YAML:1.0\n---\nrvec: [ 1, 2 ]\n: :\n"}, ["cam_1.yml: not an OpenCV FileStorage file"]),
    ({"extr_cam_1.xml": {"rvec": np.zeros(3), "tvec": np.ones(3)}},
     ["extr_cam_1.xml: camera_matrix: no node camera_matrix for camera cam_1"]),
    ({"cam_1.yml": {"image_width": 640, "image_height": 480, "camera_matrix": K,
                    "distortion_coefficients": np.zeros(5)}},  # OpenCV's sample writes no pose
     ["cam_1.yml: rvec: no node rvec for camera cam_1"]),
    ({"cam_1.yml": {"image_width": 640, "image_height": 480, "camera_matrix": K, "distortion_coefficients": DIST,
                    "rvec": np.zeros(2), "tvec": np.ones(3)}}, ["cam_1.yml: rvec: must be 3 finite numbers"]),
    ({"cam_1.yml": {"image_width": 640, "image_height": 480, "camera_matrix": K[:2],
                    "distortion_coefficients": DIST, "rvec": np.zeros(3), "tvec": np.ones(3)}},
     ["camera_matrix: must be a 3x3 camera matrix"]),
    ({"cam_1.yml": {"board_width": 9}}, ["cam_1.yml: holds none of the nodes of an OpenCV calibration"]),
    ({}, ["missing.xml: no such file"]),
])
def test_a_file_that_is_not_a_calibration_is_one_line(tmp_path, capsys, files, words):
    paths = []
    for name, content in files.items():
        path = tmp_path / name
        _write(path, content) if isinstance(content, dict) else path.write_text(content)
        paths.append(str(path))
    paths = paths or [str(tmp_path / "missing.xml")]
    scene = _scene(tmp_path)
    before = bytes_of(scene)
    assert main(["import", *paths, "--scene", str(scene), "--floor", "xy", "--image-size", "640x480"]) == 2
    err = _error(capsys)
    assert all(w in err for w in words), err
    assert bytes_of(scene) == before


def test_the_console_script_prints_one_line_for_a_broken_xml(tmp_path):
    """The real process: OpenCV's parser error is neither a traceback nor a log line of its own."""
    bad = tmp_path / "intr_cam_1.xml"
    bad.write_text("<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">\n")
    scene = _scene(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "calibration.cli", "import", str(bad), "--scene", str(scene),
                           "--floor", "xy"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: not an OpenCV FileStorage file"), proc.stderr


def test_several_toml_files_are_refused(tmp_path, capsys):
    scene = _scene(tmp_path)
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text("")
    b.write_text("")
    assert main(["import", str(a), str(b), "--scene", str(scene)]) == 2
    assert "a caliscope or aniposelib calibration is one TOML file" in _error(capsys)
