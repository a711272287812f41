"""The scene file: loading, validation errors (file, key, reason), round trip, in-place update."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from camnet.presets import paper_fig6_scene, paper_fig9_scene
from camnet.scene import SceneError, load_scene, parse_scene, save_scene, scene_to_toml, update_cameras

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"

GOOD = """
units = "inch"
[room]
boundary = [[0,0],[264,0],[264,228],[0,228]]
[[cameras]]
id = "cam01"
position = [0.0, 114.0]
theta_deg = 0.0
fov_deg = 47.0
sigma_o = 1.0
zeta = 0.0012
[[cameras]]
id = "cam02"
position = [132.0, 0.0]
theta_deg = 90.0
fov_deg = 47.0
sigma_o = 1.0
zeta = 0.0012
[[static_occluders]]
polygon = [[100,100],[120,100],[120,110],[100,110]]
[target]
mean = [163.8, 111.4]
cov = [[35.5,-43.5],[-43.5,126.5]]
[moving_occluders]
diameter = 12.0
[[moving_occluders.priors]]
mean = [80.0, 60.0]
cov = [[100.0, 0.0],[0.0, 40.0]]
"""


def test_issue_example_loads_with_units_and_radians():
    s = parse_scene(GOOD, "room.toml")
    assert s.units == "inch"
    assert s.camera_ids == ("cam01", "cam02")
    assert s.cameras[1].theta == pytest.approx(np.pi / 2)
    assert s.cameras[0].fov == pytest.approx(np.radians(47.0))
    assert s.moving_occluders.diameter == 12.0
    np.testing.assert_allclose(s.target.mean, [163.8, 111.4])


def test_circle_room():
    text = GOOD.replace("boundary = [[0,0],[264,0],[264,228],[0,228]]", "boundary = {center=[132,114], radius=140}")
    s = parse_scene(text, "c.toml")
    assert s.room.circle is not None and s.room.circle[1] == 140


@pytest.mark.parametrize(
    "old,new,key,reason",
    [
        ("cov = [[35.5,-43.5],[-43.5,126.5]]", "cov = [[35.5,-80],[-80,126.5]]", "target.cov", "not positive definite"),
        ("fov_deg = 47.0\nsigma_o = 1.0\nzeta = 0.0012\n[[cameras]]", "fov_deg = 180.0\nsigma_o = 1.0\nzeta = 0.0012\n[[cameras]]",
         "cameras[0].fov_deg", "(0, 180)"),
        ('id = "cam02"', 'id = "cam01"', "cameras[1].id", "duplicate camera id"),
        ("position = [0.0, 114.0]", "position = [-5.0, 114.0]", "cameras[0].position", "outside the room"),
        ('units = "inch"', 'units = "furlong"', "units", "unknown unit"),
        ("theta_deg = 0.0", "theta_deg = 0.0\ncolour = 'red'", "cameras[0].colour", "unknown key"),
        ("[moving_occluders]", "[selection]\nk = 3\n[moving_occluders]", "selection.k", "larger than the number of cameras"),
        ("diameter = 12.0", "diameter = -1.0", "moving_occluders.diameter", ">= 0"),
        ("polygon = [[100,100],[120,100],[120,110],[100,110]]", "polygon = [[100,100],[120,100]]",
         "static_occluders[0].polygon", "at least 3 vertices"),
        ("mean = [163.8, 111.4]", "mean = [163.8]", "target.mean", "shape [2]"),
        ('units = "inch"', 'units = "inch"\nunits2 = 3', "units2", "unknown key"),
    ],
)
def test_bad_scene_names_file_key_and_reason(old, new, key, reason):
    assert old in GOOD
    with pytest.raises(SceneError) as info:
        parse_scene(GOOD.replace(old, new, 1), "room.toml")
    msg = str(info.value)
    assert msg.startswith(f"room.toml: {key}: "), msg
    assert reason in msg
    assert "\n" not in msg


def test_camera_standing_on_the_boundary_is_fine():
    s = parse_scene(GOOD.replace("position = [0.0, 114.0]", "position = [0.0, 0.0]"), "r.toml")
    assert s.cameras[0].position.tolist() == [0.0, 0.0]


def test_invalid_toml_is_one_line():
    with pytest.raises(SceneError) as info:
        parse_scene("units = \n", "bad.toml")
    assert str(info.value).startswith("bad.toml: invalid TOML")


@pytest.mark.parametrize("make", [paper_fig6_scene, paper_fig9_scene])
def test_round_trip(make, tmp_path):
    scene = make(np.random.default_rng(4))
    path = tmp_path / "s.toml"
    save_scene(scene, path)
    back = load_scene(path)
    assert back.camera_ids == scene.camera_ids
    for a, b in zip(back.cameras, scene.cameras):
        np.testing.assert_allclose(a.position, b.position, atol=1e-9)
        assert a.theta == pytest.approx(b.theta, abs=1e-9)
    np.testing.assert_allclose(back.target.cov, scene.target.cov, atol=1e-9)
    assert len(back.moving_occluders.priors) == len(scene.moving_occluders.priors)
    assert scene_to_toml(back) == scene_to_toml(load_scene(path))


def test_target_positions_round_trips_and_a_bad_value_is_one_line():
    """`[target] positions` (room design's targets): "prior" by default and not written then;
    "uniform" kept through a save; anything else refused naming the field and the choices."""
    assert parse_scene(GOOD, "r.toml").target_positions == "prior"
    assert "positions" not in scene_to_toml(parse_scene(GOOD, "r.toml"))
    uniform = GOOD.replace("[target]\n", '[target]\npositions = "uniform"\n', 1)
    scene = parse_scene(uniform, "r.toml")
    assert scene.target_positions == "uniform"
    assert parse_scene(scene_to_toml(scene), "back.toml").target_positions == "uniform"
    with pytest.raises(SceneError) as info:
        parse_scene(GOOD.replace("[target]\n", '[target]\npositions = "everywhere"\n', 1), "r.toml")
    assert str(info.value) == "r.toml: target.positions: must be one of prior, uniform, got 'everywhere'"


def test_update_cameras_keeps_comments_and_is_atomic(tmp_path):
    path = tmp_path / "room.toml"
    path.write_text("# my lab, do not lose this comment\n" + GOOD)
    update_cameras(path, {"cam01": {"theta_deg": 3.5, "intrinsics": {"width": 640, "height": 480, "fx": 500.0,
                                                                        "fy": 500.0, "cx": 320.0, "cy": 240.0}}})
    text = path.read_text()
    assert "do not lose this comment" in text
    s = load_scene(path)
    assert s.cameras[0].theta == pytest.approx(np.radians(3.5))
    assert s.cameras[0].intrinsics.fx == 500.0
    before = path.read_bytes()
    with pytest.raises(SceneError):
        update_cameras(path, {"cam01": {"fov_deg": 200.0}})
    with pytest.raises(SceneError):
        update_cameras(path, {"nope": {"fov_deg": 20.0}})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["room.toml"]  # no temporary left behind


def test_cli_bad_scene_exits_2_with_one_line(tmp_path):
    path = tmp_path / "room.toml"
    path.write_text(GOOD.replace("fov_deg = 47.0", "fov_deg = 0.0", 1))
    r = subprocess.run([sys.executable, "-m", "clusterhead.cli", "select", str(path), "-k", "1"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert "cameras[0].fov_deg" in r.stderr and "Traceback" not in r.stderr


def test_example_scene_is_valid():
    s = load_scene(EXAMPLE)
    assert len(s.cameras) == 16 and s.units == "inch"


@pytest.mark.parametrize("old,new,key", [
    ('id = "cam02"', 'id = "cam/02"', "cameras[1].id"),
    ('id = "cam02"', 'id = "cam*"', "cameras[1].id"),
    ("[room]", '[room]\nname = "my lab"', "room.name"),
    ('id = "cam02"', 'id = "cam02"\nroom = "A/B"', "cameras[1].room"),
    ('id = "cam02"', 'id = "cam02"\nroom = ""', "cameras[1].room"),
    ('id = "cam02"', 'id = "cam02"\nroom = 3', "cameras[1].room"),
    ('id = "cam02"', 'id = "cam02"\nroom = ["A"]', "cameras[1].room"),
])
def test_names_that_cannot_be_zenoh_keys_are_refused(old, new, key):
    with pytest.raises(SceneError) as info:
        parse_scene(GOOD.replace(old, new, 1), "room.toml")
    assert str(info.value).startswith(f"room.toml: {key}: ")


def test_a_shared_camera_keeps_its_home_room_through_save_load_and_update(tmp_path):
    """`room = "A"` on a camera: another room's node serves it (docs/scene-file.md); the file keeps it."""
    text = GOOD.replace("[room]", '[room]\nname = "B"').replace('id = "cam02"', 'id = "cam02"\nroom = "A"')
    scene = parse_scene(text, "b.toml")
    assert [c.home_room for c in scene.cameras] == [None, "A"]
    assert scene.shared_cameras == {"cam02": "A"}
    path = tmp_path / "b.toml"
    save_scene(scene, path)
    assert load_scene(path).shared_cameras == {"cam02": "A"}
    update_cameras(path, {"cam02": {"theta_deg": 91.0}})
    back = load_scene(path)
    assert back.cameras[1].home_room == "A" and back.cameras[1].theta == pytest.approx(np.radians(91.0))
    update_cameras(path, {"cam02": {"room": "B"}})  # its own room: not shared, and the key is kept as written
    assert load_scene(path).shared_cameras == {} and 'room = "B"' in path.read_text()
    assert parse_scene(GOOD, "r.toml").shared_cameras == {}


def test_roll_and_target_height_are_read_in_degrees_kept_by_save_and_update(tmp_path):
    text = GOOD.replace("zeta = 0.0012\n[[cameras]]", "zeta = 0.0012\nheight = 100.0\ntilt_deg = 20.0\n"
                        "roll_deg = -3.0\n[[cameras]]", 1).replace("cov = [[35.5,-43.5],[-43.5,126.5]]",
                                                                   "cov = [[35.5,-43.5],[-43.5,126.5]]\nheight = 40.0")
    s = parse_scene(text, "r.toml")
    assert s.cameras[0].roll == pytest.approx(np.radians(-3.0)) and s.cameras[1].roll == 0.0
    assert s.target_height == 40.0 and s.target_centre_height == 40.0
    path = tmp_path / "s.toml"
    save_scene(s, path)
    back = load_scene(path)
    assert back.cameras[0].roll == pytest.approx(s.cameras[0].roll, abs=1e-12) and back.target_height == 40.0
    assert "roll_deg" not in scene_to_toml(back).split("[[cameras]]")[2]  # a level camera's file is as before
    update_cameras(path, {"cam02": {"roll_deg": 2.5}})
    assert load_scene(path).cameras[1].roll == pytest.approx(np.radians(2.5))
    with pytest.raises(SceneError, match=r"s.toml: cameras\[1\].roll_deg: must be <= 180"):
        update_cameras(path, {"cam02": {"roll_deg": 200.0}})
    with pytest.raises(SceneError, match=r"r.toml: target.height: must be > 0"):
        parse_scene(text.replace("height = 40.0", "height = -1.0"), "r.toml")


def test_the_target_height_defaults_to_the_cameras_mean_height():
    s = parse_scene(GOOD, "r.toml")
    assert s.target_height is None and s.target_centre_height is None  # no camera height: unknown
    two = parse_scene(GOOD.replace("zeta = 0.0012\n[[cameras]]", "zeta = 0.0012\nheight = 1.2192\n[[cameras]]", 1)
                      .replace("zeta = 0.0012\n[[static", "zeta = 0.0012\nheight = 1.2192\n[[static"), "r.toml")
    assert two.target_centre_height == 1.2192  # exactly their common height
    mixed = parse_scene(GOOD.replace("zeta = 0.0012\n[[cameras]]", "zeta = 0.0012\nheight = 100.0\n[[cameras]]", 1)
                        .replace("zeta = 0.0012\n[[static", "zeta = 0.0012\nheight = 50.0\n[[static"), "r.toml")
    assert mixed.target_centre_height == 75.0
