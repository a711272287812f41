"""The synthetic generator: deterministic bytes, pixels that agree with the ground truth, CLI."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from camnet.scene import SelectionConfig, StaticOccluder, load_scene, save_scene
from recordings.build import compare_folders
from recordings.session import iter_frames, load_session
from recordings.synth import (RenderOptions, complete_scene, pinhole, placement_plan, render_session, sigma_v,
                              target_views)

from .conftest import run_py, small_scene

TINY = RenderOptions(size=(160, 120), supersample=2)


def green_columns(img: np.ndarray) -> tuple[int, float]:
    """Pixels in the team's target colour range and their mean column."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (45, 100, 60), (75, 255, 255))
    ys, xs = np.nonzero(mask)
    return len(xs), float(xs.mean()) if len(xs) else math.nan


def tiny_plan():
    return placement_plan(np.array([[150.0, 100.0], [170.0, 125.0]]), 2, 2)


@pytest.mark.slow  # renders sessions
def test_a_seed_gives_the_same_bytes_and_another_seed_does_not(tmp_path):
    scene = small_scene(2)
    a = render_session(tmp_path / "a", scene, tiny_plan(), seed=11, people=1, opts=TINY, progress=False)
    b = render_session(tmp_path / "b", scene, tiny_plan(), seed=11, people=1, opts=TINY, progress=False)
    c = render_session(tmp_path / "c", scene, tiny_plan(), seed=12, people=1, opts=TINY, progress=False)
    assert compare_folders(a.path, b.path) == []
    assert "cam01.avi" in compare_folders(a.path, c.path)


@pytest.mark.slow  # renders sessions
def test_rendering_one_camera_gives_that_camera_of_the_full_session(tmp_path):
    scene = small_scene(3)
    opts = replace(TINY, noise_sigma_o=1.0, noise_zeta=0.001)
    full = render_session(tmp_path / "full", scene, tiny_plan(), seed=3, opts=opts, progress=False)
    one = render_session(tmp_path / "one", scene, tiny_plan(), seed=3, opts=opts, progress=False,
                         only_cameras=["cam06"])
    assert one.camera_ids == ("cam06",)
    for name in ("cam06.avi", "cam06.timestamps.txt", "cam06.background.jpg"):
        assert (full.path / name).read_bytes() == (one.path / name).read_bytes()
    np.testing.assert_array_equal(one.ground_truth.offsets[:, 0], full.ground_truth.offsets[:, 1])


@pytest.mark.slow  # renders a session
def test_the_pixels_agree_with_target_views(rendered):
    """Where target_views says visible, the green marker is drawn there; where it is out of view, not."""
    tv = target_views(rendered)
    present = rendered.ground_truth.placement >= 0
    checked = 0
    for j, cam in enumerate(rendered.cameras):
        for i, _, img in iter_frames(rendered, cam.camera_id):
            n, col = green_columns(img)
            if tv.visible[i, j]:
                assert n >= 6, (cam.camera_id, i)
                assert abs(col - tv.column[i, j]) < 0.75, (cam.camera_id, i, col, tv.column[i, j])
                checked += 1
            elif not present[i]:
                assert n == 0
            elif not tv.in_view[i, j] and not (-3 * tv.radius_px[i, j] < tv.column[i, j]
                                               < cam.width + 3 * tv.radius_px[i, j]):
                assert n == 0
    assert checked >= 10


@pytest.mark.slow  # renders a session
def test_a_real_box_hides_the_target_and_target_views_knows(tmp_path):
    scene = small_scene(4)  # cam01 (bottom wall), cam06 (right wall), cam11 (top wall), cam14 (left wall)
    tall = StaticOccluder(np.array([[95.0, 150.0], [125.0, 150.0], [125.0, 165.0], [95.0, 165.0]]), 70.0)
    scene = replace(scene, static_occluders=(tall,))
    plan = placement_plan(np.array([[110.0, 110.0]]), 2, 1)
    s = render_session(tmp_path / "box", scene, plan, seed=1, opts=TINY, progress=False)
    assert s.ground_truth.real_static_occluders == (0,)
    tv = target_views(s)
    j11 = s.camera_ids.index("cam11")
    assert tv.in_view[1:, j11].all() and not tv.unoccluded[1:, j11].any()
    for i, _, img in iter_frames(s, "cam11"):
        assert green_columns(img)[0] == 0
    others = [j for j in range(4) if j != j11 and tv.visible[1, j]]
    assert others
    for j in others:
        img = next(im for i, _, im in iter_frames(s, s.camera_ids[j]) if i == 1)
        assert green_columns(img)[0] > 0

    virtual = render_session(tmp_path / "virtual", scene, plan, seed=1, opts=replace(TINY, render_static_occluders=False),
                             progress=False)
    assert virtual.ground_truth.real_static_occluders == ()
    assert target_views(virtual).visible[1:, j11].all()


@pytest.mark.slow  # renders a session
def test_injected_noise_follows_the_paper_model(tmp_path):
    scene = small_scene(3)
    pts = np.array([[60.0 + 30 * (k % 6), 50.0 + 25 * (k // 6)] for k in range(24)])
    plan = placement_plan(pts, 25, 0)
    opts = replace(TINY, noise_sigma_o=1.0, noise_zeta=0.0012)
    # Only the ground truth is needed: render one camera at a tiny size.
    s = render_session(tmp_path / "n", scene, plan, seed=4, opts=replace(opts, size=(32, 24), supersample=1),
                       progress=False, only_cameras=["cam01"])
    gt = s.ground_truth
    d = np.linalg.norm(gt.positions - scene.cameras[0].position, axis=1)
    z = gt.offsets[:, 0] / sigma_v(1.0, 0.0012, d)
    assert len(z) == 600 and abs(z.mean()) < 0.15 and abs(z.std() - 1.0) < 0.08
    tv = target_views(s)
    cam = pinhole(complete_scene(s.scene, RenderOptions()).cameras[0])
    # The noiseless column is the projection of the true position.
    p = np.column_stack([gt.positions[:3], np.full(3, gt.marker_height)])
    np.testing.assert_allclose(tv.column_noiseless[:3, 0], cam.project(p)[0][:, 0], atol=1e-9)


def test_synth_cli_writes_a_session(tmp_path):
    scene = small_scene(2)
    save_scene(scene, tmp_path / "scene.toml")
    traj = tmp_path / "walk.csv"
    traj.write_text("t,x,y\n0,100,80\n0.5,140,100\n")
    out = tmp_path / "walk"
    r = run_py("-m", "recordings.synth", str(tmp_path / "scene.toml"), "--trajectory", str(traj), "--out", str(out),
               "--size", "96x72", "--background-frames", "2", "--seed", "7")
    assert r.returncode == 0, r.stderr
    s = load_session(out)
    assert s.kind == "tracking" and s.n_frames == 2 + 8
    assert np.isnan(s.ground_truth.positions[:2]).all()
    np.testing.assert_allclose(s.ground_truth.positions[2], [100, 80])
    np.testing.assert_allclose(s.ground_truth.positions[-1], [100 + 40 * 7 / 7.5, 80 + 20 * 7 / 7.5])
    assert s.cameras[0].width == 96 and s.scene.cameras[0].intrinsics.width == 96
    assert "--out" not in s.meta["recipe"]

    nominal = replace(scene, cameras=tuple(replace(c, theta=c.theta + 0.01) for c in scene.cameras))
    save_scene(nominal, tmp_path / "nominal.toml")
    r = run_py("-m", "recordings.synth", str(tmp_path / "scene.toml"), "--grid", "2x2", "--repeat", "2",
               "--frames-per-placement", "1", "--background-frames", "0", "--out", str(tmp_path / "cal"),
               "--size", "96x72", "--record-scene", str(tmp_path / "nominal.toml"))
    assert r.returncode == 0, r.stderr
    cal = load_session(tmp_path / "cal")
    assert cal.kind == "calibration" and len(cal.ground_truth.placements) == 8
    np.testing.assert_allclose(cal.ground_truth.placements[:4], cal.ground_truth.placements[4:][::-1])
    truth = load_scene(tmp_path / "cal" / "truth.toml")
    assert truth.cameras[0].theta == pytest.approx(scene.cameras[0].theta, abs=1e-9)
    assert cal.scene.cameras[0].theta == pytest.approx(scene.cameras[0].theta + 0.01, abs=1e-9)


@pytest.mark.parametrize("args,flag", [
    (["--placements", "2", "--size", "12x"], "--size"),
    (["--grid", "0x3"], "--grid"),
    (["--placements", "0"], "--placements"),
    (["--placements", "2", "--noise", "1"], "--noise"),
    (["--placements", "2", "--quality", "101"], "--quality"),
])
def test_synth_cli_bad_flags_give_one_line(tmp_path, args, flag):
    save_scene(replace(small_scene(2), selection=SelectionConfig(k=1)), tmp_path / "scene.toml")
    r = run_py("-m", "recordings.synth", str(tmp_path / "scene.toml"), *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert r.stderr.startswith(f"error: {flag}: ") and r.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_synth_cli_bad_scene_names_the_file(tmp_path):
    r = run_py("-m", "recordings.synth", str(tmp_path / "nope.toml"), "--placements", "1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr == f"error: {tmp_path / 'nope.toml'}: no such file\n"


def test_a_tilted_rolled_camera_draws_the_target_where_the_one_camera_model_projects_it(tmp_path):
    """The renderer's rays are camnet.camera's, with the scene's tilt and roll: the green marker's
    centroid lands where PinholeCamera (built here from the scene's pose) projects it, column and row."""
    from camnet.camera import PinholeCamera

    base = small_scene(2)
    scene = replace(base, cameras=tuple(replace(c, tilt=math.radians(6.0), roll=math.radians(r))
                                        for c, r in zip(base.cameras, (5.0, -4.0))))
    s = render_session(tmp_path / "rolled", scene, tiny_plan(), seed=3, people=0, opts=TINY, progress=False)
    tv = target_views(s)
    gt = s.ground_truth
    checked = 0
    for j, cam in enumerate(complete_scene(scene, TINY).cameras):
        model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
        for i, _, img in iter_frames(s, cam.id):
            if not tv.visible[i, j]:
                continue
            (u, v), = model.project(np.r_[gt.positions[i], gt.marker_height][None])[0]
            mask = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), (45, 100, 60), (75, 255, 255))
            ys, xs = np.nonzero(mask)
            assert len(xs) >= 6, (cam.id, i)
            assert abs(xs.mean() - u) < 0.75 and abs(ys.mean() - v) < 0.75, (cam.id, i, xs.mean(), u, ys.mean(), v)
            checked += 1
    assert checked >= 2
