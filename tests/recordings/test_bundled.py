"""The bundled sessions: what they hold, that a lab node sees the target in them, and that their
recipes regenerate them byte for byte."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet.presets import FIG9_TARGET
from camnet.scene import load_scene
from recordings.build import calib_recipe, demo_recipe, folder_bytes, render, walkers_recipe
from recordings.session import iter_frames, load_session
from recordings.synth import sigma_v, target_views

from .conftest import REPO

RECORDINGS = REPO / "recordings"
DEMO, CALIB = RECORDINGS / "demo", RECORDINGS / "calib-demo"
WALKERS = RECORDINGS / "walkers"


def test_recordings_fit_the_git_budget():
    total = sum(p.stat().st_size for p in RECORDINGS.rglob("*")
                if p.is_file() and "__pycache__" not in p.parts and not any(q.startswith(".") for q in p.parts[-2:]))
    # 20 MB until the six-walker session (5.5 MB) the several-people end-to-end test replays
    assert total <= 25e6, f"recordings/ holds {total / 1e6:.1f} MB"


def test_demo_is_the_papers_experiment():
    s = load_session(DEMO)
    scene = s.scene
    assert s.kind == "placements" and len(s.cameras) == 16 and scene.units == "inch"
    np.testing.assert_allclose(np.ptp(scene.room.boundary, axis=0), [264.0, 228.0])
    assert all(math.degrees(c.fov) == pytest.approx(47.0) for c in scene.cameras)
    assert all(c.intrinsics is not None and c.intrinsics.width == 320 for c in scene.cameras)
    gt = s.ground_truth
    assert len(gt.placements) == 100 and (np.bincount(gt.placement[gt.placement >= 0]) == 2).all()
    assert (gt.placement[:6] == -1).all()
    # The placements are draws from the Fig. 9 prior.
    mean, cov = FIG9_TARGET.mean, FIG9_TARGET.cov
    d = gt.placements - mean
    m2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)
    assert abs(m2.mean() - 2.0) < 0.6  # E[chi2_2] = 2, sd of the mean of 100 = 0.2
    assert np.linalg.norm(np.linalg.cholesky(np.linalg.inv(cov)) .T @ d.mean(0)) < 0.35
    # Occluders are virtual: in the scene, not in the pixels; the noise is the paper's.
    assert len(scene.static_occluders) == 2 and gt.real_static_occluders == () and gt.people == ()
    assert (gt.noise_sigma_o, gt.noise_zeta) == (1.0, 0.0012)
    assert all((c.sigma_o, c.zeta) == (1.0, 0.0012) for c in scene.cameras)


def test_calib_demo_has_a_nominal_scene_and_the_truth_beside_it():
    s = load_session(CALIB)
    truth = load_scene(CALIB / "truth.toml")
    assert s.kind == "calibration" and len(s.cameras) == 16
    nominal = {c.id: c for c in s.scene.cameras}
    d_theta = []
    for c in truth.cameras:
        n = nominal[c.id]
        np.testing.assert_array_equal(c.position, n.position)
        assert c.intrinsics == n.intrinsics and c.height == n.height and c.tilt == n.tilt
        assert (c.sigma_o, c.zeta) == (0.5, 1e-4)
        d_theta.append(math.degrees(c.theta - n.theta))
    d_theta = np.abs(d_theta)
    assert d_theta.max() <= 2.0 + 1e-9 and (d_theta > 0.2).sum() >= 8
    gt = s.ground_truth
    assert len(gt.placements) == 90 and len(np.unique(gt.placements, axis=0)) == 30
    assert (np.bincount(gt.placement[gt.placement >= 0]) == 1).all()
    # The injected noise follows sigma_v^2 = sigma_o^2 + zeta d^2 with the true values.
    on = gt.placement >= 0
    z = []
    for j, cam in enumerate(s.cameras):
        c = next(t for t in truth.cameras if t.id == cam.camera_id)
        dist = np.linalg.norm(gt.positions[on] - c.position, axis=1)
        z.append(gt.offsets[on, j] / sigma_v(0.5, 1e-4, dist))
    z = np.concatenate(z)
    assert abs(z.std() - 1.0) < 0.06 and abs(z.mean()) < 0.1


@pytest.mark.parametrize("folder", [DEMO, CALIB], ids=["demo", "calib-demo"])
@pytest.mark.slow  # scans every frame of a bundled session
def test_a_lab_nodes_scanline_finds_the_target(folder):
    """The lab node's default scan-line sees the target in >= 95% of the frames where it is in view
    and unoccluded, within 1 px (median) of where it was drawn."""
    scanline = pytest.importorskip("labnode.scanline")
    s = load_session(folder)
    views = target_views(s)
    seen, errors, visible, false, empty = 0, [], 0, 0, 0
    for j, cam in enumerate(s.cameras):
        proc = scanline.CameraProcessor()
        for i, t, img in iter_frames(s, cam.camera_id):
            r = proc.process(img, i, t)
            if s.ground_truth.placement[i] < 0:
                empty += 1
                false += r.seen
            if views.visible[i, j]:
                visible += 1
                if r.seen:
                    seen += 1
                    errors.append(r.center_col - views.column[i, j])
    assert visible > 500 and empty == 16 * 6
    assert false == 0, f"a target seen in {false} empty-room frames"
    assert seen >= 0.95 * visible, f"seen in {seen} of {visible} frames"
    errors = np.abs(errors)
    assert np.median(errors) <= 1.0
    assert np.percentile(errors, 90) <= 1.0


@pytest.mark.parametrize("recipe,folder,camera", [(demo_recipe, DEMO, "cam05"), (calib_recipe, CALIB, "cam13"),
                                                   (walkers_recipe, WALKERS, "cam09")],
                         ids=["demo", "calib-demo", "walkers"])
@pytest.mark.slow  # renders a whole bundled session
def test_the_recipe_regenerates_the_bundle_bit_for_bit(tmp_path, recipe, folder, camera):
    """One camera of each bundled session, regenerated from its recipe, is byte-identical (the random
    streams are per camera, so one camera stands for all: `python -m recordings.build all --check`
    compares everything)."""
    fresh = render(recipe(), tmp_path / "fresh", only_cameras=[camera], progress=False)
    names = [f"{camera}.avi", f"{camera}.timestamps.txt", f"{camera}.background.jpg", "scene.toml"]
    if (folder / "truth.toml").exists():
        names.append("truth.toml")
    for name in names:
        assert (fresh.path / name).read_bytes() == (folder / name).read_bytes(), name
    assert folder_bytes(fresh.path) > 0
