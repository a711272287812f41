"""The bump watch (labnode.drift): a camera turned since its view reference is told, with its turn.

Estimates on synthetic renders of a camera turned by known angles and on a real video shifted by a
few pixels; then synthetic sessions whose camera turns mid-run, replayed through a real `labnode`
process, its NodeInfo asked over zenoh: a turn of 2 degrees reported within 10 s and estimated
within 0.3 degrees, one of 0.2 degrees never reported."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.repose import png_bytes, reference_of
from camnet import protocol as P
from camnet.camera import turn_from_shift, turn_homography
from camnet.errors import UserError
from camnet.scene import Intrinsics, load_scene
from camnet.view_reference import MOVED_AT_DEG, ViewReference, is_moved, load_view_reference, write_view_reference
from labnode.drift import DriftDetector, compare_scale, estimate_turn, grey_scaled, median_background
from recordings.session import read_background
from tests.labnode.helpers import REPO, get_one
from tests.support.net import endpoint

DEMO_SCENE = REPO / "recordings" / "demo" / "scene.toml"


def _render(scene, cam, seed: int = 1) -> np.ndarray:
    from recordings.synth.cameras import complete_scene, pinhole
    from recordings.synth.options import RenderOptions
    from recordings.synth.render import CameraRenderer, _finish
    from recordings.synth.world import Room3D

    opts = RenderOptions(supersample=2)
    room = Room3D(complete_scene(scene, opts), opts, 0, ())
    r = CameraRenderer(room, pinhole(cam), (cam.intrinsics.width, cam.intrinsics.height), 2)
    return _finish(r.background * r.vignette[..., None], np.random.default_rng(seed), opts, 1.0)


@pytest.fixture(scope="module")
def demo_camera():
    scene = load_scene(DEMO_SCENE)
    cam = next(c for c in scene.cameras if c.id == "cam04")
    i = cam.intrinsics
    ref = ViewReference(cam.id, Path("unused.png"), Intrinsics(i.width, i.height, i.fx, i.fy, i.cx, i.cy), cam.theta,
                        cam.tilt)
    return scene, cam, ref, _render(scene, cam)


@pytest.mark.slow  # renders (about a second each)
@pytest.mark.parametrize("turn_deg, tilt_deg", [(0.0, 0.0), (0.2, 0.0), (1.0, 0.0), (-2.0, 0.0), (1.5, -0.7),
                                                (0.0, 1.2), (-4.0, 1.0)])
def test_a_rendered_turn_is_estimated_within_a_tenth_of_a_degree(demo_camera, turn_deg, tilt_deg):
    scene, cam, ref, reference = demo_camera
    turned = replace(cam, theta=cam.theta + math.radians(turn_deg), tilt=cam.tilt + math.radians(tilt_deg))
    turn = estimate_turn(reference, _render(scene, turned, seed=2), ref)
    assert turn is not None
    assert turn.pan_deg == pytest.approx(turn_deg, abs=0.1)
    assert turn.tilt_deg == pytest.approx(tilt_deg, abs=0.1)
    assert is_moved(turn.pan_deg, turn.tilt_deg) == (max(abs(turn_deg), abs(tilt_deg)) >= 1.0)


@pytest.mark.slow  # renders
def test_another_room_is_no_turn(demo_camera):
    """A view that is not the reference's turned (here: another camera's) gives no estimate, not a wrong one."""
    scene, cam, ref, reference = demo_camera
    other = next(c for c in scene.cameras if c.id == "cam12")
    assert estimate_turn(reference, _render(scene, other), ref) is None
    assert estimate_turn(reference, np.full_like(reference, 40), ref) is None  # the lights off


def _real_frame(shared_data: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(shared_data / "pose2sim-4cam-person" / "videos" / "cam01.mp4"))
    try:
        ok, frame = cap.read()
    finally:
        cap.release()
    assert ok
    return frame


def _as_the_node_compares(reference: np.ndarray, now: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both images grey and downscaled to the width the node compares at (320 px)."""
    scale = compare_scale(reference.shape[1])
    return grey_scaled(reference, scale), grey_scaled(now, scale)


def test_a_real_video_shifted_by_a_few_pixels(shared_data):
    """A real camera's frame (pose2sim, a lab with a person on a treadmill) shifted by cv2.warpAffine:
    the turn is the one that moves the centre by that shift, through the camera model."""
    frame = _real_frame(shared_data)
    h, w = frame.shape[:2]
    intr = Intrinsics.from_fov(w, h, math.radians(50.0))
    ref = ViewReference("cam01", Path("unused.png"), Intrinsics(w, h, intr.fx, intr.fy, intr.cx, intr.cy), 1.0, 0.0)
    for dx, dy in ((6.0, 0.0), (-4.0, 3.0), (0.0, -5.0), (1.0, 0.0), (24.0, -12.0)):
        shifted = cv2.warpAffine(frame, np.float32([[1, 0, dx], [0, 1, dy]]), (w, h), borderMode=cv2.BORDER_REPLICATE)
        turn = estimate_turn(*_as_the_node_compares(frame, shifted), ref)
        want_pan, want_tilt = (math.degrees(a) for a in turn_from_shift(dx, dy, intr.fx, intr.fy, 0.0))
        assert turn is not None
        assert turn.pan_deg == pytest.approx(want_pan, abs=0.03 + 0.05 * abs(want_pan)), (dx, dy)
        assert turn.tilt_deg == pytest.approx(want_tilt, abs=0.03 + 0.05 * abs(want_tilt)), (dx, dy)


def test_a_real_video_turned_through_the_camera_model(shared_data):
    """The same frame warped as a turned camera would see it (turn_homography): the turn comes back."""
    frame = _real_frame(shared_data)
    h, w = frame.shape[:2]
    intr = Intrinsics.from_fov(w, h, math.radians(50.0))
    ref = ViewReference("cam01", Path("unused.png"), Intrinsics(w, h, intr.fx, intr.fy, intr.cx, intr.cy), 1.0,
                        math.radians(12))
    for turn_deg, tilt_deg in ((1.0, 0.0), (-2.5, 0.8), (0.2, 0.0)):
        hom = turn_homography(intr.matrix, ref.pose, math.radians(turn_deg), math.radians(tilt_deg))
        turned = cv2.warpPerspective(frame, hom, (w, h), borderMode=cv2.BORDER_REPLICATE)
        turn = estimate_turn(*_as_the_node_compares(frame, turned), ref)
        assert turn is not None
        assert turn.pan_deg == pytest.approx(turn_deg, abs=0.1)
        assert turn.tilt_deg == pytest.approx(tilt_deg, abs=0.1)


def _reference_for(session, scene_path: Path, camera_id: str, folder: Path) -> Path:
    """The camera's reference as `calibrate reference` writes it: the session's clean plate (before the turn)."""
    cam = next(c for c in load_scene(scene_path).cameras if c.id == camera_id)
    path = folder / f"{camera_id}.toml"
    write_view_reference(path, reference_of(cam, cam.intrinsics, folder / f"{camera_id}.png"),
                         png_bytes(read_background(session, camera_id)))
    return path


@pytest.mark.slow  # renders
def test_the_detector_rereads_a_changed_reference(tmp_path, demo_camera):
    scene, cam, ref, reference = demo_camera
    path = tmp_path / "cam04.toml"
    write_view_reference(path, replace(ref, image=tmp_path / "cam04.png"), png_bytes(reference))
    turned = _render(scene, replace(cam, theta=cam.theta + math.radians(2.0)), seed=3)
    d = DriftDetector("cam04", path, sample_every=0.0, window=3)
    for _ in range(3):
        d.offer(turned)
    assert d.estimate().pan_deg == pytest.approx(2.0, abs=0.1)
    time.sleep(0.01)  # a new mtime
    write_view_reference(path, replace(ref, image=tmp_path / "cam04.png", theta=cam.theta + math.radians(2.0)),
                         png_bytes(turned))
    d._reload_if_changed()
    assert load_view_reference(path).theta == pytest.approx(cam.theta + math.radians(2.0))
    assert d.turn() is None and d.estimate() is None  # the old samples are gone with the old reference
    for _ in range(3):
        d.offer(turned)
    assert d.estimate().pan_deg == pytest.approx(0.0, abs=0.05)


@pytest.fixture(scope="module")
def turning_sessions(tmp_path_factory):
    """Two cameras of the demo room, each turned 4 s into a 16-s session: cam03 by 2 degrees left and
    0.5 down, cam05 by 0.2 degrees right."""
    from recordings.synth import render_turning_camera

    root = tmp_path_factory.mktemp("turning")
    scene = load_scene(DEMO_SCENE)
    sessions = {cid: render_turning_camera(root / cid, scene, cid, turn_deg=turn, tilt_deg=tilt, before_s=4.0,
                                           after_s=12.0, seed=7)
                for cid, turn, tilt in (("cam03", 2.0, 0.5), ("cam05", -0.2, 0.0))}
    return root, sessions


def test_a_node_reports_a_camera_turned_mid_run(tmp_path, turning_sessions, start_node, client_session, port):
    root, sessions = turning_sessions
    refs = {cid: _reference_for(s, s.path / "scene.toml", cid, tmp_path / "references") for cid, s in sessions.items()}
    node_toml = tmp_path / "node.toml"
    node_toml.write_text("room = \"lab\"\n" + "".join(
        f"[[camera]]\nid = \"{cid}\"\nsource = \"file:{s.camera(cid).video}\"\nreference = \"{refs[cid]}\"\n"
        for cid, s in sessions.items()))
    node = start_node("run", "--config", str(node_toml), "--listen", endpoint(port))
    session = client_session([endpoint(port)])
    n_before = round(4.0 * sessions["cam03"].fps)
    turned_at = reported_at = None
    seen: dict[str, list[tuple[float, float]]] = {"cam03": [], "cam05": []}
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and node.alive():
        now = time.monotonic()
        ok, _ = get_one(session, P.query_key("lab", "cam03"), timeout=1.0)
        if ok is not None and turned_at is None and P.Measurement.from_bytes(ok).frame_index >= n_before:
            turned_at = now
        for cid in seen:
            ok, _ = get_one(session, P.info_key("lab", cid), timeout=1.0)
            info = None if ok is None else P.NodeInfo.from_bytes(ok)
            if info is not None and info.pan_change_deg is not None:
                seen[cid].append((info.pan_change_deg, info.tilt_change_deg))
                if cid == "cam03" and reported_at is None and is_moved(info.pan_change_deg, info.tilt_change_deg):
                    reported_at = time.monotonic()
        if reported_at is not None and len(seen["cam03"]) > 40:
            break
        time.sleep(0.1)
    log = node.log()
    assert turned_at is not None, log
    assert reported_at is not None, (seen, log)
    assert reported_at - turned_at <= 10.0
    pan, tilt = seen["cam03"][-1]
    assert pan == pytest.approx(2.0, abs=0.3) and tilt == pytest.approx(0.5, abs=0.3), seen["cam03"][-5:]
    assert all(abs(p) < 0.2 for p, _ in seen["cam03"][:3]), "reported as turned before its turn"
    assert seen["cam05"] and not any(is_moved(p, t) for p, t in seen["cam05"]), seen["cam05"]
    assert seen["cam05"][-1][0] == pytest.approx(-0.2, abs=0.1)
    assert log.count("camera cam03: turned") == 1 and "left and tilted" in log
    assert "cam05: turned" not in log
    print(f"turn reported {reported_at - turned_at:.1f} s after the frame of the turn was served "
          f"(moved at {MOVED_AT_DEG}°)")


@pytest.mark.slow  # renders
def test_node_toml_reference_is_checked_when_read(tmp_path, demo_camera):
    from labnode.config import load_node_config

    _, _, ref, reference = demo_camera
    write_view_reference(tmp_path / "refs" / "cam04.toml", replace(ref, image=tmp_path / "refs" / "cam04.png"),
                         png_bytes(reference))
    video = tmp_path / "v.avi"
    video.write_bytes(b"")
    toml = tmp_path / "node.toml"

    def node_toml(cid: str, reference_key: str) -> None:
        toml.write_text(f'[[camera]]\nid = "{cid}"\nsource = "file:v.avi"\nreference = "{reference_key}"\n')

    node_toml("cam04", "refs/cam04.toml")
    assert load_node_config(toml).cameras[0].reference == str(tmp_path / "refs" / "cam04.toml")
    for cid, key, said in (("cam04", "refs/nope.toml", "camera[0].reference: no such file"),
                           ("cam05", "refs/cam04.toml", "is camera 'cam04''s reference, not 'cam05''s")):
        node_toml(cid, key)
        with pytest.raises(UserError) as e:
            load_node_config(toml)
        assert said in str(e.value) and "\n" not in str(e.value)


def test_a_reference_the_node_cannot_use_is_one_line_exit_2(tmp_path):
    """An image that is no image, or not of the size its file says: refused at the start, exit 2."""
    from tests.support.processes import run_module

    ref = ViewReference("cam03", tmp_path / "cam03.png", Intrinsics(320, 240, 368.0, 368.0, 160.0, 120.0), 1.0, 0.0)
    write_view_reference(tmp_path / "cam03.toml", ref, b"not a png")
    (tmp_path / "node.toml").write_text('[[camera]]\nid = "cam03"\nsource = "file:%s"\nreference = "cam03.toml"\n'
                                        % (REPO / "recordings" / "demo" / "cam03.avi"))
    for png, said in ((b"not a png", "cam03.png: is not a PNG"),
                      (png_bytes(np.zeros((240, 300, 3), np.uint8)), "the image is 300x240 px, the file says 320x240")):
        (tmp_path / "cam03.png").write_bytes(png)
        proc = run_module("labnode", "run", "--config", tmp_path / "node.toml", "--listen", endpoint(), "--duration",
                          "5", timeout=60)
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(err) == 1 and said in err[0], proc.stderr


@given(n=st.integers(1, 7), seed=st.integers(0, 2**16))
@settings(max_examples=30, deadline=None)
def test_the_background_is_the_per_pixel_median(n, seed):
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, (12, 16)).astype(np.float32) for _ in range(n)]
    np.testing.assert_allclose(median_background(frames), np.median(np.stack(frames), axis=0))
