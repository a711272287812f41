"""Import of caliscope / aniposelib calibrations onto the floor, and export in aniposelib's layout."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from calibration.cli import main
from calibration.interop import aniposelib_toml, floor_from_spec, floor_pose, parse_calibration
from calibration.synthetic import fig9_cameras
from camnet.scene import load_scene

from .conftest import bytes_of, data_dir

# camera centres -R^T t from the data README (metres, caliscope's world frame: a board pose)
CALISCOPE_CENTERS = np.array([[0.944, 0.756, -0.164], [0.750, -0.237, 0.379], [0.911, 0.702, 0.365],
                              [0.793, 1.131, -0.061]])


def _scene_text(units: str, half: float, ids=("cam_0", "cam_1", "cam_2", "cam_3")) -> str:
    cams = "\n".join(f'''
[[cameras]]
id = "{cid}"  # the lab's label on camera {i}
position = [{-half / 2 + i * half / 4}, {-half / 2}]
theta_deg = 90.0
fov_deg = 60.0
sigma_o = 0.01
zeta = 0.001
''' for i, cid in enumerate(ids))
    return f'''# caliscope room
units = "{units}"

[room]
name = "caliscope"
boundary = [[{-half}, {-half}], [{half}, {-half}], [{half}, {half}], [{-half}, {half}]]
{cams}
[target]
mean = [0.0, 0.0]
cov = [[{half / 10}, 0.0], [0.0, {half / 10}]]

[moving_occluders]
diameter = {half / 10}
'''


def _caliscope_file():
    return data_dir("caliscope-4cam-charuco") / "post_optimization" / "camera_array.toml"


def test_caliscope_intrinsics_and_centres():
    path = _caliscope_file()
    fmt, cams = parse_calibration(path.read_text(), str(path))
    ref = tomllib.loads(path.read_text())["cameras"]
    assert fmt == "caliscope" and [c.name for c in cams] == ["cam_0", "cam_1", "cam_2", "cam_3"]
    for c, key in zip(cams, ("0", "1", "2", "3")):
        k = np.array(ref[key]["matrix"])
        i = c.intrinsics
        assert (i.width, i.height) == (1280, 720)
        assert (i.fx, i.fy, i.cx, i.cy) == (k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        assert i.distortion == tuple(ref[key]["distortions"])
    assert np.allclose([c.center for c in cams], CALISCOPE_CENTERS, atol=6e-4)


def test_floor_pose_of_a_known_camera():
    """A camera 1.5 m up, yaw 30 deg, 10 deg down, in a world where the floor is y = 2 (y up)."""
    cam = replace(fig9_cameras()[0], position=np.array([0.4, -0.3]), theta=math.radians(30.0),
                  tilt=math.radians(10.0), height=1.5)
    # export with the floor as world, then move that world: x' = x, y' = z + 2, z' = -y
    fmt, (wc,) = parse_calibration(aniposelib_toml((cam,)))
    m = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    moved = replace(wc, rotation=wc.rotation @ m.T, translation=wc.translation - wc.rotation @ m.T @ [0, 2.0, 0])
    floor = floor_from_spec("point:0,2,0:normal:0,1,0", [moved], x_direction="1,0,0")
    # the floor's y axis is n x e1 = (0,1,0) x (1,0,0) = -z', i.e. the original +y: same frame
    p = floor_pose(moved, floor)
    assert np.allclose(p.position, cam.position, atol=1e-9)
    assert p.height == pytest.approx(1.5) and math.degrees(p.tilt) == pytest.approx(10.0)
    assert math.degrees(p.theta) == pytest.approx(30.0) and abs(p.roll) < 1e-9


def test_export_then_import_is_the_identity(tmp_path, capsys):
    scene_src = tmp_path / "s.toml"
    scene_src.write_text(_scene_text("m", 3.0))
    scene = load_scene(scene_src)
    cams = fig9_cameras()
    updates = {}
    for cid, c, h in zip(scene.camera_ids, cams, (1.2, 1.4, 1.6, 1.8)):
        updates[cid] = {"position": [c.position[0] / 100, c.position[1] / 100], "theta_deg": math.degrees(c.theta),
                        "tilt_deg": 4.0, "height": h, "intrinsics": {k: getattr(c.intrinsics, k) for k in
                                                                        ("width", "height", "fx", "fy", "cx", "cy")}
                        | {"distortion": list(c.intrinsics.distortion)}}
    from camnet.scene import update_cameras

    before = update_cameras(scene_src, updates)
    out = tmp_path / "calibration.toml"
    assert main(["export", "--scene", str(scene_src), "-o", str(out), "--world-units", "mm"]) == 0
    exported = tomllib.loads(out.read_text())
    assert exported["cam_0"]["name"] == "cam_0" and len(exported["cam_0"]["rotation"]) == 3
    # back in: a fresh copy of the scene, the world is the floor frame in mm
    fresh = tmp_path / "fresh.toml"
    fresh.write_text(_scene_text("m", 3.0))
    assert main(["import", str(out), "--scene", str(fresh), "--floor", "xy", "--world-units", "mm"]) == 0
    after = load_scene(fresh)
    for a, b in zip(before.cameras, after.cameras):
        assert np.allclose(a.position, b.position, atol=1e-6)
        assert a.theta == pytest.approx(b.theta, abs=1e-7) and a.tilt == pytest.approx(b.tilt, abs=1e-7)
        assert a.height == pytest.approx(b.height, abs=1e-6)
        assert a.intrinsics.fx == pytest.approx(b.intrinsics.fx)
    assert fresh.read_text().startswith("# caliscope room") and "the lab's label on camera 0" in fresh.read_text()


def test_import_caliscope_with_a_level_floor(tmp_path, capsys):
    """The caliscope world is a board pose: the floor comes from the cameras' up directions
    (they are mounted level, rolls < 3 deg) and their mean height (1 m here)."""
    scene = tmp_path / "s.toml"
    scene.write_text(_scene_text("cm", 300.0))
    rc = main(["import", str(_caliscope_file()), "--scene", str(scene), "--floor", "level:1.0", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["format"] == "caliscope" and res["written"]
    cams = {c.id: c for c in load_scene(scene).cameras}
    heights = [cams[f"cam_{i}"].height for i in range(4)]
    assert np.mean(heights) == pytest.approx(100.0, abs=1e-6)  # cm
    assert all(abs(r["roll_deg"]) < 3 for r in res["cameras"])
    assert all(abs(r["tilt_deg"]) < 10 for r in res["cameras"])
    # the floor positions keep the horizontal distances between the camera centres
    up = np.array(res["floor"]["normal"])
    for i in range(4):
        for j in range(i):
            d3 = (CALISCOPE_CENTERS[i] - CALISCOPE_CENTERS[j]) * 100
            horiz = np.linalg.norm(d3 - (d3 @ up) * up)
            d2 = np.linalg.norm(cams[f"cam_{i}"].position - cams[f"cam_{j}"].position)
            assert d2 == pytest.approx(horiz, abs=0.2)
    assert cams["cam_0"].intrinsics.fx == pytest.approx(903.550124089999)
    assert math.degrees(cams["cam_0"].fov) > 60  # from the lens, not the old 60 deg guess


@pytest.mark.parametrize("args, words", [
    (["--floor", "fit:1.0"], ["not at one height"]),
    (["--floor", "level:1.0", "--floor-origin", "30,30,0"], ["outside the room", "--world-units"]),
    (["--floor", "level:1.0", "--map", "cam_9=cam_0"], ["cam_9 not in"]),
    (["--floor", "plane"], ["cannot read 'plane'"]),
])
def test_bad_imports_are_one_line_and_leave_the_scene(tmp_path, capsys, args, words):
    scene = tmp_path / "s.toml"
    scene.write_text(_scene_text("m", 3.0))
    before = bytes_of(scene)
    assert main(["import", str(_caliscope_file()), "--scene", str(scene), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert bytes_of(scene) == before


def test_import_names_must_match_the_scene(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(_scene_text("m", 3.0, ids=("a", "b", "c", "d")))
    before = bytes_of(scene)
    assert main(["import", str(_caliscope_file()), "--scene", str(scene), "--floor", "level:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "4 of 4 cameras" in err and "--map" in err and "\n" not in err
    assert main(["import", str(_caliscope_file()), "--scene", str(scene), "--floor", "level:1",
                 "--map", "cam_0=a,cam_1=b"]) == 0
    cams = {c.id: c for c in load_scene(scene).cameras}
    assert cams["a"].intrinsics is not None and cams["c"].intrinsics is None
    assert bytes_of(scene) != before


def test_pose2sim_style_toml_with_float_size_and_extra_keys():
    """Pose2Sim writes the same layout with float sizes, 4 distortions and a `fisheye` key."""
    text = '''
[cam_01]
name = "cam01"
size = [ 1088.0, 1920.0]
matrix = [ [ 1680.0, 0.0, 544.0], [ 0.0, 1680.0, 960.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.05, 0.04, 0.0, 0.0]
rotation = [ 1.2, -1.1, 1.3]
translation = [ 0.5, 1.0, 4.0]
fisheye = false

[metadata]
adjusted = false
error = 0.0
'''
    fmt, (cam,) = parse_calibration(text)
    assert fmt == "aniposelib" and cam.name == "cam01"
    assert (cam.intrinsics.width, cam.intrinsics.height) == (1088, 1920) and len(cam.intrinsics.distortion) == 4
    assert np.allclose(cam.rotation @ cam.rotation.T, np.eye(3))
    assert np.allclose(cam.rotation @ cam.center + cam.translation, 0)


@pytest.mark.parametrize("key, value", [("rotation", '["x", 0.0, 0.0]'), ("translation", '"abc"')])
def test_a_pose_that_is_not_numbers_is_one_line(tmp_path, capsys, key, value):
    pose = {"rotation": "[0.1, 0.0, 0.0]", "translation": "[0.0, 0.0, 1.0]"} | {key: value}
    src = tmp_path / "calibration.toml"
    src.write_text('[cam_0]\nname = "cam_0"\nsize = [640, 480]\n'
                   'matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]\n'
                   + "".join(f"{k} = {v}\n" for k, v in pose.items()))
    scene = tmp_path / "s.toml"
    scene.write_text(_scene_text("m", 3.0))
    before = bytes_of(scene)
    assert main(["import", str(src), "--scene", str(scene)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"cam_0.{key}" in err[0] and "numbers" in err[0], err
    assert bytes_of(scene) == before
