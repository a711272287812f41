"""`calibrate reference` and `calibrate repose`: a camera bumped after the room's calibration gets its
new theta and tilt from a short recording (a synthetic camera turned by a known angle), the scene
rewritten in place atomically, the reference renewed; bad input is one line, exit code 2, and
leaves the files as they were."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibration.cli import main
from camnet.scene import load_scene
from camnet.view_reference import load_view_reference, reference_path

from .conftest import REPO, bytes_of

pytestmark = pytest.mark.slow  # every test reads a rendered session (5 s to render, once)

DEMO_SCENE = REPO / "recordings" / "demo" / "scene.toml"
TURN_DEG, TILT_DEG = -1.7, 0.6


@pytest.fixture(scope="module")
def bumped(tmp_path_factory):
    """A 2-s recording of the demo room's cam03 turned 1.7 degrees right and 0.6 down; its background
    image is the view before the turn (as a calibration session keeps it)."""
    from recordings.synth import render_turning_camera

    root = tmp_path_factory.mktemp("bumped")
    render_turning_camera(root / "session", load_scene(DEMO_SCENE), "cam03", turn_deg=TURN_DEG, tilt_deg=TILT_DEG,
                          before_s=0.0, after_s=2.0, seed=11)
    return root / "session"


@pytest.fixture
def lab(tmp_path, bumped, capsys):
    """The lab's scene (with a comment to keep) and cam03's reference taken at calibration."""
    scene = tmp_path / "lab" / "scene.toml"
    scene.parent.mkdir()
    scene.write_text("# our lab: keep this comment\n" + DEMO_SCENE.read_text())
    assert main(["reference", str(bumped), "--scene", str(scene), "--cameras", "cam03"]) == 0
    capsys.readouterr()
    return scene


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_repose_recovers_the_turn_and_rewrites_scene_and_reference(lab, bumped, capsys):
    before = load_scene(lab)
    cam = next(c for c in before.cameras if c.id == "cam03")
    assert main(["repose", "cam03", str(bumped), "--scene", str(lab), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["written"] and report["pan_change_deg"] == pytest.approx(TURN_DEG, abs=0.3)
    after = load_scene(lab)
    new = next(c for c in after.cameras if c.id == "cam03")
    assert math.degrees(new.theta - cam.theta) == pytest.approx(TURN_DEG, abs=0.3)
    assert math.degrees(new.tilt - cam.tilt) == pytest.approx(TILT_DEG, abs=0.3)
    assert lab.read_text().startswith("# our lab: keep this comment\n")  # edited in place
    others = [(c.id, c.theta, c.tilt) for c in after.cameras if c.id != "cam03"]
    assert others == [(c.id, c.theta, c.tilt) for c in before.cameras if c.id != "cam03"]
    assert not [p for p in lab.parent.rglob("*.tmp")]  # no temporary file left behind
    ref = load_view_reference(reference_path(lab, "cam03"))
    assert ref.theta == pytest.approx(new.theta, abs=1e-8) and ref.tilt == pytest.approx(new.tilt, abs=1e-8)
    # The renewed reference is the view now: a second repose finds no turn.
    assert main(["repose", "cam03", str(bumped), "--scene", str(lab), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert abs(again["pan_change_deg"]) < 0.05 and abs(again["tilt_change_deg"]) < 0.05


def test_a_dry_run_writes_nothing(lab, bumped, capsys):
    scene_bytes, ref_bytes = bytes_of(lab), bytes_of(reference_path(lab, "cam03"))
    assert main(["repose", "cam03", str(bumped), "--scene", str(lab), "--dry-run"]) == 0
    assert "dry run, not written" in capsys.readouterr().out
    assert bytes_of(lab) == scene_bytes and bytes_of(reference_path(lab, "cam03")) == ref_bytes


def test_a_failing_write_leaves_the_scene_whole(lab, bumped, capsys, monkeypatch):
    """The scene is replaced by rename: a disk that fails at that moment leaves the old file, whole."""
    import camnet.files

    scene_bytes = bytes_of(lab)

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(camnet.files.os, "replace", full)
    assert main(["repose", "cam03", str(bumped), "--scene", str(lab)]) == 2
    line = one_line(capsys)
    assert "No space left on device" in line and str(lab) in line
    assert bytes_of(lab) == scene_bytes and not list(lab.parent.rglob("*.tmp"))


def _break_reference_fx(lab: Path) -> str:
    path = reference_path(lab, "cam03")
    path.write_text(path.read_text().replace("fx = 367.9748", "fx = -1"))
    return "fx: must be > 0"


def _scene_changed(lab: Path) -> str:
    text = lab.read_text()
    lab.write_text(text.replace("theta_deg = 100.8016182357", "theta_deg = 101.5", 1))
    return "the scene changed after the reference"


def _no_reference(lab: Path) -> str:
    reference_path(lab, "cam03").unlink()
    return "no view reference of camera 'cam03'"


def _another_view(lab: Path) -> str:
    import cv2

    image = reference_path(lab, "cam03").with_suffix(".png")
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8))
    return "shares too little with its reference"


@pytest.mark.parametrize("spoil", [_break_reference_fx, _scene_changed, _no_reference, _another_view])
def test_bad_input_is_one_line_exit_2_and_nothing_written(lab, bumped, capsys, spoil):
    said = spoil(lab)
    scene_bytes = bytes_of(lab)
    assert main(["repose", "cam03", str(bumped), "--scene", str(lab)]) == 2
    assert said in one_line(capsys)
    assert bytes_of(lab) == scene_bytes


@pytest.mark.parametrize("args, said", [
    (["repose", "cam99", "SESSION", "--scene", "SCENE"], "has no camera 'cam99'"),
    (["repose", "cam03", "SESSION", "--scene", "SCENE", "--reference", "OTHER"], "is camera 'cam05''s reference"),
    (["repose", "cam03", "NOWHERE", "--scene", "SCENE"], "nowhere: no such session folder"),
    (["reference", "SESSION", "--scene", "SCENE", "--cameras", "cam05"], "the session has no camera cam05"),
])
def test_bad_arguments_are_one_line_exit_2(lab, bumped, capsys, tmp_path, args, said):
    other = reference_path(lab, "cam05")
    shutil.copy(reference_path(lab, "cam03").with_suffix(".png"), other.with_suffix(".png"))
    other.write_text(reference_path(lab, "cam03").read_text().replace('"cam03"', '"cam05"')
                     .replace("cam03.png", "cam05.png"))
    where = {"SESSION": str(bumped), "SCENE": str(lab), "OTHER": str(other), "NOWHERE": str(tmp_path / "nowhere")}
    scene_bytes = bytes_of(lab)
    assert main([where.get(a, a) for a in args]) == 2
    assert said in one_line(capsys)
    assert bytes_of(lab) == scene_bytes
