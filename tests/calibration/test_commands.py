"""The layout of `calibrate`: one module per command, library errors that name inputs (the commands
name the flags), and one camera model shared with the head."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from calibration.cli import COMMANDS, build_parser, main
from calibration.errors import BadInput
from calibration.interop import floor_from_spec, parse_calibration
from calibration.intrinsics import parse_board
from calibration.pose import column_tangents, expected_rows, project_image
from calibration.synthetic import fig9_cameras
from camnet.scene import Intrinsics

from .conftest import bytes_of


def test_every_command_is_a_module_with_add_parser_and_run():
    names = {c.__name__.rsplit(".", 1)[1] for c in COMMANDS}
    assert names == {"intrinsics", "pose", "noise", "import_calibration", "export", "dataset", "reference", "repose"}
    for command in COMMANDS:
        assert callable(command.add_parser) and callable(command.run)
    parser = build_parser()
    for argv in (["intrinsics", "--scene", "s", "--camera", "c", "--images", "d", "--board", "b"],
                 ["pose", "sess", "--scene", "s"], ["noise", "sess", "--scene", "s"],
                 ["import", "f", "--scene", "s"], ["export", "--scene", "s", "-o", "o"],
                 ["dataset", "wildtrack", "d", "-o", "o"], ["reference", "sess", "--scene", "s"],
                 ["repose", "cam01", "sess"]):
        args = parser.parse_args(argv)
        assert args.func.__module__ == f"calibration.commands.{'import_calibration' if argv[0] == 'import' else argv[0]}"


def test_library_errors_name_the_input_not_the_flag():
    with pytest.raises(BadInput) as exc:
        parse_board("circles:4x11:20")
    assert exc.value.parameter == "board" and "--" not in str(exc.value)
    _, cams = parse_calibration('[cam_0]\nname = "cam_0"\nsize = [640, 480]\n'
                                'matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]\n'
                                'rotation = [0.1, 0.0, 0.0]\ntranslation = [0.0, 0.0, 1.0]\n')
    for kwargs, parameter in (({"spec": "plane"}, "floor"), ({"spec": "xy", "x_direction": "0,0,1"}, "floor_x"),
                              ({"spec": "xy", "origin": "1,2"}, "floor_origin")):
        with pytest.raises(BadInput) as exc:
            floor_from_spec(cams=cams, **kwargs)
        assert exc.value.parameter == parameter and "--" not in str(exc.value)


def test_the_commands_name_the_flags(scene_copy, tmp_path, capsys):
    before = bytes_of(scene_copy)
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(tmp_path),
                 "--board", "circles:4x11:20"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --board: cannot read 'circles:4x11:20'") and "\n" not in err
    src = tmp_path / "calibration.toml"
    src.write_text('[cam01]\nname = "cam01"\nsize = [640, 480]\n'
                   'matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]\n'
                   'rotation = [0.1, 0.0, 0.0]\ntranslation = [0.0, 0.0, 1.0]\n')
    assert main(["import", str(src), "--scene", str(scene_copy), "--floor-x", "0,0,1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --floor-x: the floor x direction is perpendicular to the floor"), err
    assert bytes_of(scene_copy) == before


def test_the_column_conversion_is_the_heads():
    """calibration's tan(bearing) is PinholeCamera.column_tangent, i.e. the head's z / depth: at the
    centre row it is clusterhead.core.localization.column_tangent to rounding."""
    from clusterhead.core.localization import column_tangent

    cam = replace(fig9_cameras()[1], height=48.0)
    cols = np.linspace(0.0, cam.intrinsics.width - 1.0, 41)
    ours = column_tangents(cols, cam.intrinsics, cam.tilt, np.full_like(cols, cam.intrinsics.cy))
    assert np.allclose(ours, column_tangent(cam, cols), rtol=0, atol=1e-12)


@pytest.mark.parametrize("marker_height", [None, 20.0, 70.0])
def test_projection_and_conversion_agree_on_the_ray(marker_height):
    """A column projected at the target's row and converted back at the expected row gives the
    true bearing: the forward model and the conversion take the same ray."""
    k = Intrinsics(640, 480, 520.0, 515.0, 331.0, 236.0, (-0.25, 0.08, 0.0005, -0.0003, 0.0))
    position, theta, tilt, height = np.array([10.0, 20.0]), 0.6, math.radians(3.0), 48.0
    rng = np.random.default_rng(2)
    pts = position + rng.uniform(60, 250, (200, 1)) * np.array([math.cos(theta), math.sin(theta)]) \
        + rng.uniform(-60, 60, (200, 1)) * np.array([-math.sin(theta), math.cos(theta)])
    cols, _ = project_image(pts, position, theta, k, tilt, height, marker_height)
    rows = expected_rows(pts, position, theta, k, tilt, height, marker_height)
    d = pts - position
    truth = np.tan(np.arctan2(d[:, 1], d[:, 0]) - theta)
    assert np.allclose(column_tangents(cols, k, tilt, rows), truth, rtol=0, atol=1e-9)
