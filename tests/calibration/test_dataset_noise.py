"""`calibrate noise DATASET`: sigma_o and zeta per camera from a dataset's box centre columns
against its ground truth, written into the dataset's scene; recovered on a synthetic dataset whose
boxes carry the paper's noise, sigma_v^2 = sigma_o^2 + zeta d^2, along each camera's a_i."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from calibration.cli import main
from camnet.camera import PinholeCamera
from camnet.scene import Camera, GaussianPrior, Intrinsics, MovingOccluders, Room, Scene, load_scene
from calibration.pose import horizontal_fov
from recordings.dataset import Dataset, DatasetCamera, write_dataset

SIGMA_O, ZETA = 3.0, 2e-5  # cm, dimensionless: 5.4 cm at 10 m
SIDE = 800.0  # cm
TARGET_HEIGHT = 90.0  # cm: the box centres


def synthetic_dataset(n_people: int = 1600, seed: int = 4) -> Dataset:
    """Four tilted, rolled cameras with lens distortion at the corners of an 8 m room; each person
    (one frame, own id) boxed 50 x 170 px around where the camera sees them, shifted along a_i."""
    rng = np.random.default_rng(seed)
    intr = Intrinsics(1920, 1080, 1400.0, 1398.0, 955.0, 545.0, (-0.12, 0.05, 0.0005, -0.0003, 0.0))
    cams = []
    for i, (x, y) in enumerate([(10.0, 10.0), (SIDE - 10, 10.0), (SIDE - 10, SIDE - 10), (10.0, SIDE - 10)]):
        theta = math.atan2(SIDE / 2 - y, SIDE / 2 - x)
        tilt, roll = math.radians(12.0 + i), math.radians((-1) ** i * 2.0)
        cams.append(Camera(f"cam{i + 1}", np.array([x, y]), theta, horizontal_fov(intr, tilt), 1.0, 0.001, 250.0,
                           tilt, intr, None, roll))
    people = rng.uniform(60, SIDE - 60, (n_people, 2))
    boxes = np.full((n_people, len(cams), 4), np.nan)
    for ci, cam in enumerate(cams):
        d = np.linalg.norm(people - cam.position, axis=1)
        shifted = people + rng.normal(0, np.sqrt(SIGMA_O ** 2 + ZETA * d ** 2))[:, None] * cam.a
        pc = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, intr, cam.roll)
        uv, depth = pc.project(np.column_stack([shifted, np.full(n_people, TARGET_HEIGHT)]))
        ok = (depth > 0) & (uv[:, 0] > 30) & (uv[:, 0] < 1890) & (uv[:, 1] > 0) & (uv[:, 1] < 1080)
        boxes[ok, ci] = np.column_stack([uv[ok, 0] - 25, uv[ok, 1] - 85, uv[ok, 0] + 25, uv[ok, 1] + 85])
    room = Room(np.array([[0.0, 0.0], [SIDE, 0.0], [SIDE, SIDE], [0.0, SIDE]]))
    scene = Scene("cm", room, tuple(cams), (), GaussianPrior(np.full(2, SIDE / 2), np.eye(2) * 1e4),
                  MovingOccluders(50.0), target_height=TARGET_HEIGHT)
    return Dataset("cm", tuple(DatasetCamera(c.id, 1920, 1080) for c in cams), np.array([0]),
                   np.zeros(n_people, np.int64), np.arange(n_people), people, boxes, scene, "scene.toml")


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("noise") / "ds"
    write_dataset(folder, synthetic_dataset(), scene_header="synthetic: keep this comment")
    proc = subprocess.run([sys.executable, "-m", "calibration.cli", "noise", str(folder), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return folder, json.loads(proc.stdout)


def test_the_fit_recovers_the_noise_of_every_camera(fitted):
    """About 1400 boxes per camera at 2-10 m: per camera sigma_o within 25 % and zeta within 40 %,
    pooled within 10 % and 20 % (over seeds 4-9 the worst were 15 %, 35 %, 6 % and 14 %); a camera's
    95 % interval may miss (1 in 6 did over those seeds), so 3 of 4 must hold the truth."""
    folder, res = fitted
    assert res["written"] and res["units"] == "cm" and res["scene"] == str(folder / "scene.toml")
    assert len(res["cameras"]) == 4
    covered = {"sigma_o": 0, "zeta": 0}
    for cam in res["cameras"]:
        assert cam["measurements"] > 1300 and cam["edge"] == 0
        assert cam["sigma_o"] == pytest.approx(SIGMA_O, rel=0.25) and cam["zeta"] == pytest.approx(ZETA, rel=0.4)
        covered["sigma_o"] += cam["sigma_o_ci95"][0] <= SIGMA_O <= cam["sigma_o_ci95"][1]
        covered["zeta"] += cam["zeta_ci95"][0] <= ZETA <= cam["zeta_ci95"][1]
        assert abs(cam["bias"]) < 0.5  # cm: the roll and the distortion are in the measurement model
    assert min(covered.values()) >= 3, covered
    pooled = res["pooled"]
    assert pooled["sigma_o"] == pytest.approx(SIGMA_O, rel=0.1) and pooled["zeta"] == pytest.approx(ZETA, rel=0.2)
    assert pooled["sigma_o_ci95"][0] <= SIGMA_O <= pooled["sigma_o_ci95"][1]
    assert pooled["zeta_ci95"][0] <= ZETA <= pooled["zeta_ci95"][1]


def test_the_fit_is_written_into_the_datasets_scene(fitted):
    folder, res = fitted
    scene = load_scene(folder / "scene.toml")
    for cam, fit in zip(scene.cameras, res["cameras"]):
        assert cam.sigma_o == pytest.approx(fit["sigma_o"], rel=1e-5) and cam.zeta == pytest.approx(fit["zeta"],
                                                                                                     rel=1e-5)
        assert cam.roll != 0.0  # the rest of the camera is kept
    assert (folder / "scene.toml").read_text().startswith("# synthetic: keep this comment")


def test_dry_run_and_the_session_only_flags(tmp_path, capsys):
    folder = tmp_path / "ds"
    write_dataset(folder, synthetic_dataset(300))
    before = (folder / "scene.toml").read_bytes()
    assert main(["noise", str(folder), "--dry-run", "--bootstrap", "20"]) == 0
    assert "dry run, not written" in capsys.readouterr().out
    assert (folder / "scene.toml").read_bytes() == before
    assert main(["noise", str(folder), "--marker-height", "90"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --marker-height: is for a recorded session; a dataset has its boxes and ground truth"
    assert main(["noise", str(tmp_path)]) == 2  # not a dataset: then it is a session, which needs --scene
    assert capsys.readouterr().err.strip() == "error: --scene: required with a session (the scene file to update)"
