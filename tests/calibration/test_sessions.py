"""`calibrate pose` and `calibrate noise` end to end on recorded sessions (real videos, the lab
node's scan-line), the scene file updated in place, and the bad inputs a lab will produce."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibration.cli import main
from calibration.synthetic import TrueNoise, grid_points, lab_intrinsics
from camnet.scene import load_scene, update_cameras

from .conftest import REPO, bytes_of, write_session

NOISE = TrueNoise(sigma_o=1.0, zeta=1e-4)
IDS = ("cam01", "cam05", "cam09")
THETA_ERROR_DEG = {"cam01": 2.0, "cam05": -1.5, "cam09": 1.0}  # how wrong the scene's theta is


def _lab(tmp_path: Path, scene_src: Path):
    """The scene as the lab wrote it (lens known, theta off by a degree or two) and the truth."""
    intr = lab_intrinsics(320, 240, 47.0)
    k = {n: getattr(intr, n) for n in ("width", "height", "fx", "fy", "cx", "cy")} | {"distortion": list(intr.distortion)}
    scene = update_cameras(scene_src, {cid: {"intrinsics": k, "tilt_deg": 2.0} for cid in IDS})
    truth = []
    for c in scene.cameras:
        if c.id in IDS:
            truth.append(replace(c, theta=c.theta + math.radians(THETA_ERROR_DEG[c.id])))
    wrong = {c.id: {"theta_deg": math.degrees(c.theta)} for c in scene.cameras if c.id in IDS}
    update_cameras(scene_src, wrong)
    return tuple(truth)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("calib")
    from .conftest import EXAMPLE_SCENE

    scene = tmp / "lab.toml"
    scene.write_text("# my lab's notes: keep me\n" + EXAMPLE_SCENE.read_text())
    truth = _lab(tmp, scene)
    placements = grid_points(12, 252, 12, 216, 150)
    session = write_session(tmp / "session", scene, truth, placements, 2, NOISE, seed=3, marker_height=40.0)
    return scene, session, truth


@pytest.fixture
def lab(recorded, tmp_path):
    scene, session, truth = recorded
    mine = tmp_path / "lab.toml"
    shutil.copy(scene, mine)
    return mine, session, truth


@pytest.mark.slow  # scans every frame of the videos
def test_pose_recovers_theta_from_the_videos(lab, capsys):
    scene, session, truth = lab
    rc = main(["pose", str(session), "--scene", str(scene), "--json", "--plot", str(scene.parent / "pose.png")])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["written"] and [c["camera"] for c in res["cameras"]] == list(IDS)
    got = {c.id: c for c in load_scene(scene).cameras}
    for t in truth:
        assert abs(math.degrees(got[t.id].theta - t.theta)) < 0.3, t.id
        assert np.array_equal(got[t.id].position, t.position)  # not refined
    assert got["cam02"].theta == pytest.approx(math.radians(70.7771431719))  # other cameras untouched
    assert scene.read_text().startswith("# my lab's notes: keep me")
    assert (scene.parent / "pose.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rep = res["cameras"][0]
    assert rep["points"] > 30 and rep["rms_deg"] < 2.0 and rep["missed"] <= 2


@pytest.mark.slow  # scans every frame of the videos
def test_pose_flags_points_the_camera_should_have_seen(lab, tmp_path, capsys):
    """Frames where the marker was hidden (as if someone stood in front of it) are reported."""
    from recordings.session import SessionWriter, iter_frames, load_session

    scene, session, truth = lab
    # black out cam01's frames of placements 40-42: re-record them without the marker
    s = load_session(session)
    hidden = {f for f in range(s.camera("cam01").n_frames) if s.ground_truth.placement[f] in (40, 41, 42)}

    redo = tmp_path / "redo"
    with SessionWriter(redo, fps=10.0, kind="calibration", scene=scene) as w:
        for cam in s.cameras:
            w.add_camera(cam.camera_id, cam.width, cam.height)
        for cam in s.cameras:
            for f, t, img in iter_frames(s, cam.camera_id):
                if cam.camera_id == "cam01" and f in hidden:
                    img = np.full_like(img, 120)
                w.write(cam.camera_id, img, t)
        w.set_ground_truth(s.ground_truth)
    assert main(["pose", str(redo), "--scene", str(scene), "--json", "--dry-run"]) == 0
    rep = json.loads(capsys.readouterr().out)["cameras"][0]
    expected_missed = {40, 41, 42} & set(rep["missed_groups"])
    from calibration.pose import in_view

    gt = s.ground_truth
    visible = in_view(gt.placements[[40, 41, 42]], truth[0].position, truth[0].theta, truth[0].intrinsics, truth[0].tilt, 5)
    assert expected_missed == {40 + i for i in range(3) if visible[i]}
    assert len(expected_missed) >= 1


@pytest.mark.slow  # scans every frame of the videos
def test_noise_fits_sigma_o_and_zeta_from_the_videos(lab, capsys):
    scene, session, truth = lab
    assert main(["pose", str(session), "--scene", str(scene)]) == 0
    capsys.readouterr()
    png = scene.parent / "noise.png"
    rc = main(["noise", str(session), "--scene", str(scene), "--json", "--plot", str(png), "--bootstrap", "100"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    got = {c.id: c for c in load_scene(scene).cameras}
    for fit in res["cameras"]:
        cam = got[fit["camera"]]
        assert cam.sigma_o == pytest.approx(fit["sigma_o"], rel=1e-5) and cam.zeta == pytest.approx(fit["zeta"], rel=1e-5)
        lo, hi = fit["zeta_ci95"]
        assert lo <= fit["zeta"] <= hi
    pooled = res["pooled"]
    # ~75 placements seen per camera: the pooled fit is within a factor of 1.5 of the truth
    assert NOISE.zeta / 1.5 < pooled["zeta"] < NOISE.zeta * 1.5
    assert NOISE.sigma_o / 2 < pooled["sigma_o"] < NOISE.sigma_o * 2
    assert png.read_bytes()[:4] == b"\x89PNG"
    # --pooled writes the pooled pair everywhere; a rerun with the same seed gives the same numbers
    assert main(["noise", str(session), "--scene", str(scene), "--pooled", "--json", "--bootstrap", "100"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["pooled"] == pooled
    assert {c.sigma_o for c in load_scene(scene).cameras if c.id in IDS} == {float(f"{pooled['sigma_o']:.6g}")}


def test_refine_position_and_focal_from_the_videos(lab, capsys):
    scene, session, truth = lab
    update_cameras(scene, {"cam05": {"position": [264.0, 20.0]}})
    assert main(["pose", str(session), "--scene", str(scene), "--cameras", "cam05", "--refine", "position,focal",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["cameras"][0]
    cam = {c.id: c for c in load_scene(scene).cameras}["cam05"]
    t = next(c for c in truth if c.id == "cam05")
    assert np.linalg.norm(cam.position - t.position) < 4.0
    assert cam.intrinsics.fx == pytest.approx(t.intrinsics.fx, rel=0.03)
    assert math.degrees(cam.fov) == pytest.approx(47.0 * t.intrinsics.fx / cam.intrinsics.fx, rel=0.05)
    assert rep["position_std"] is not None


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    for w in words:
        assert w in err[0], err[0]
    return err[0]


def test_session_cameras_must_match_the_scene(lab, tmp_path, capsys):
    scene, session, _ = lab
    other = tmp_path / "other.toml"
    text = scene.read_text().replace('id = "cam05"', 'id = "east"')
    other.write_text(text)
    before = bytes_of(other)
    assert main(["pose", str(session), "--scene", str(other)]) == 2
    _one_line_error(capsys, "cam05", "not in the scene", "1 of 3")
    assert bytes_of(other) == before
    assert main(["noise", str(session), "--scene", str(scene), "--cameras", "cam01,nope"]) == 2
    _one_line_error(capsys, "nope", "not in the session")


def test_inconsistent_units(lab, tmp_path, capsys):
    scene, session, _ = lab
    metric = tmp_path / "metric.toml"
    metric.write_text(scene.read_text().replace('units = "inch"', 'units = "cm"'))
    before = bytes_of(metric)
    assert main(["pose", str(session), "--scene", str(metric)]) == 2
    _one_line_error(capsys, "inconsistent units", "inch", "cm")
    assert bytes_of(metric) == before


@pytest.mark.slow  # renders and scans a session
def test_camera_that_never_sees_the_target(recorded, tmp_path, capsys):
    scene_src, _, truth = recorded
    scene = tmp_path / "lab.toml"
    shutil.copy(scene_src, scene)
    away = tuple(replace(c, theta=c.theta + math.pi) if c.id == "cam09" else c for c in truth)
    session = write_session(tmp_path / "away", scene, away, grid_points(12, 252, 12, 216, 20), 1, NOISE)
    before = bytes_of(scene)
    assert main(["pose", str(session), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "cam09", "never saw the target", "at least 3")
    assert main(["noise", str(session), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "cam09", "never saw the target", "at least 8")
    assert bytes_of(scene) == before


def test_too_few_points(recorded, tmp_path, capsys):
    scene_src, _, truth = recorded
    scene = tmp_path / "lab.toml"
    shutil.copy(scene_src, scene)
    pts = np.array([[130.0, 110.0], [140.0, 100.0]])  # two placements, seen by all
    session = write_session(tmp_path / "two", scene, truth, pts, 3, NOISE)
    before = bytes_of(scene)
    assert main(["pose", str(session), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "2 distinct floor points", "at least 3")
    assert main(["noise", str(session), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "2 distinct floor points", "at least 8")
    assert main(["pose", str(session), "--scene", str(scene), "--refine", "position,sideways"]) == 2
    _one_line_error(capsys, "cannot refine sideways")
    assert bytes_of(scene) == before


def test_console_script_and_round_trip_into_selection(lab, capsys):
    """Calibrate with the installed `calibrate`; the scene loads with the new values, and
    `clusterhead select` picks by them: the three calibrated cameras now have a tenth of the
    paper's zeta, so the best pair takes one of them (before: none) and its MSE drops."""
    scene, session, truth = lab
    exe = REPO / ".venv" / "bin" / "calibrate"
    if not exe.exists():
        exe = Path(sys.executable).parent / "calibrate"
    ch = exe.parent / "clusterhead"

    def select():
        r = subprocess.run([str(ch), "select", str(scene), "-k", "2", "--json"], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    before = select()
    assert not set(before["cameras"]) & set(IDS)
    r = subprocess.run([str(exe), "pose", str(session), "--scene", str(scene)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "cam05" in r.stdout and "wrote" in r.stdout
    r = subprocess.run([str(exe), "noise", str(session), "--scene", str(scene), "--bootstrap", "20", "--pooled"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = {c.id: c for c in load_scene(scene).cameras}
    for t in truth:
        assert abs(math.degrees(got[t.id].theta - t.theta)) < 0.3
        assert got[t.id].zeta < 0.0012 / 4  # the paper's value was replaced by the fitted one
    after = select()
    assert set(after["cameras"]) & set(IDS), (before, after)
    assert after["mse"] < before["mse"]


def test_session_without_ground_truth_and_wrong_resolution(recorded, tmp_path, capsys):
    from recordings.session import SessionWriter

    scene_src, session, truth = recorded
    scene = tmp_path / "lab.toml"
    shutil.copy(scene_src, scene)
    before = bytes_of(scene)
    bare = tmp_path / "bare"
    with SessionWriter(bare, fps=10.0, kind="calibration", scene=scene) as w:
        w.add_camera("cam01", 320, 240)
        w.write("cam01", np.full((240, 320, 3), 120, np.uint8), 0.1)
    assert main(["pose", str(bare), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "no ground truth", "known points")
    # the lens in the scene was calibrated at 640x480, the session is 320x240
    k = {"width": 640, "height": 480, "fx": 700.0, "fy": 700.0, "cx": 320.0, "cy": 240.0}
    update_cameras(scene, {"cam05": {"intrinsics": k}})
    before = bytes_of(scene)
    assert main(["noise", str(session), "--scene", str(scene)]) == 2
    _one_line_error(capsys, "cam05", "320x240", "640x480")
    assert bytes_of(scene) == before


@pytest.mark.slow  # scans every frame of the videos
def test_node_config_scanline_settings_are_used(lab, tmp_path, capsys):
    """With the lab node's own node.toml, calibration runs the scan-line the node runs: here
    cam05's node looks for a blue marker, so it never sees the green one."""
    scene, session, _ = lab
    node = tmp_path / "node.toml"
    node.write_text('[[camera]]\nid = "cam05"\nsource = "v4l2:/dev/video0"\n'
                    'scanline = { target_hsv_low = [100, 100, 60], target_hsv_high = [130, 255, 255] }\n')
    before = bytes_of(scene)
    assert main(["pose", str(session), "--scene", str(scene), "--node-config", str(node)]) == 2
    _one_line_error(capsys, "cam05", "never saw the target")
    assert bytes_of(scene) == before


@pytest.mark.slow  # records and calibrates a session
def test_live_recording_with_a_placements_csv(recorded, tmp_path, capsys):
    """A live recording: cameras at their own frame rates (frames do not line up), no
    [ground_truth]; the lab writes down where the target stood and when (x,y,t_start,t_end)."""
    from calibration.pose import project_image
    from recordings.session import SessionWriter

    from .conftest import noisy_backgrounds, render_frame

    scene_src, _, truth = recorded
    scene = tmp_path / "lab.toml"
    shutil.copy(scene_src, scene)
    placements = grid_points(20, 244, 20, 208, 40)
    dwell, move = 1.0, 0.5  # seconds still at a point, seconds carrying it to the next
    starts = np.arange(len(placements)) * (dwell + move)
    rng = np.random.default_rng(5)
    folder = tmp_path / "live"
    with SessionWriter(folder, fps=8.0, kind="calibration", scene=scene) as w:
        for cam in truth:
            w.add_camera(cam.id, cam.intrinsics.width, cam.intrinsics.height)
        for cam, fps, t0 in zip(truth, (8.0, 6.0, 7.0), (0.03, 0.11, 0.0)):
            k = cam.intrinsics
            d = np.linalg.norm(placements - cam.position, axis=1)
            v = rng.normal(size=len(placements)) * np.sqrt(NOISE.sigma_o ** 2 + NOISE.zeta * d ** 2)
            cols, rows = project_image(placements + v[:, None] * cam.a, cam.position, cam.theta, k, cam.tilt)
            bgs = noisy_backgrounds(rng, k.width, k.height)
            for f, t in enumerate(np.arange(t0, starts[-1] + dwell, 1.0 / fps)):
                j = int(np.searchsorted(starts, t, side="right") - 1)
                still = t - starts[j] <= dwell
                col = cols[j] if still and np.isfinite(cols[j]) else None
                w.write(cam.id, render_frame(bgs[f % len(bgs)], col, rows[j] if col is not None else 0), t)
    csv = tmp_path / "placements.csv"
    csv.write_text("x,y,t_start,t_end  # inches, seconds\n" + "".join(
        f"{p[0]},{p[1]},{s + 0.05:.3f},{s + dwell - 0.05:.3f}\n" for p, s in zip(placements, starts)))
    before = bytes_of(scene)
    assert main(["pose", str(folder), "--scene", str(scene)]) == 2  # no ground truth, no CSV
    _one_line_error(capsys, "no ground truth", "--placements")
    assert bytes_of(scene) == before
    assert main(["pose", str(folder), "--scene", str(scene), "--placements", str(csv), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    got = {c.id: c for c in load_scene(scene).cameras}
    for t in truth:
        assert abs(math.degrees(got[t.id].theta - t.theta)) < 0.4, t.id
    assert {c["camera"]: c["measurements"] > 3 * c["points"] for c in res["cameras"]} == {c.id: True for c in truth}
    # a CSV with a bad line is one line naming the line
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,t_start,t_end\n10,20,0,1\n30,40,0.5,2\n")
    assert main(["noise", str(folder), "--scene", str(scene), "--placements", str(bad)]) == 2
    _one_line_error(capsys, "line 3", "overlaps line 2")
