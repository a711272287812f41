"""Intrinsics on real board images with reference results, and the views a lab must be told about."""

from __future__ import annotations

import tomllib

import cv2
import numpy as np
import pytest

from calibration.cli import main
from calibration.intrinsics import BoardDetector, calibrate, calibration_flags, judge_views, parse_board
from camnet.errors import UserError
from camnet.scene import load_scene

from .conftest import bytes_of, data_dir


def test_board_spec_parsing():
    b = parse_board("chessboard:9x6:25")
    assert (b.kind, b.cols, b.rows, b.square, b.n_corners) == ("chessboard", 9, 6, 25.0, 54)
    c = parse_board("charuco:4x5:5.4:4.05:4X4_1000:inverted")
    assert (c.kind, c.dictionary, c.inverted, c.n_corners) == ("charuco", "DICT_4X4_1000", True, 12)
    for bad in ("chessboard:9x6", "chessboard:9by6:25", "charuco:4x5:5.4:6:DICT_4X4_1000",
                "charuco:4x5:5.4:4:DICT_NOPE", "circles:4x11:20", "chessboard:9x6:-1"):
        with pytest.raises(UserError):
            parse_board(bad)


def test_opencv_left_images_match_the_reference(scene_copy, capsys):
    """OpenCV's 13 left images, CALIB_FIX_ASPECT_RATIO: the reference is fx = fy = 535.9157,
    cx = 342.2832, cy = 235.5708 (samples/data/left_intrinsics.yml); tolerance 1 px."""
    folder = data_dir("opencv-chessboard-left-right")
    rc = main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam03", "--images", str(folder),
               "--glob", "left*.jpg", "--board", "chessboard:9x6:25", "--fix-aspect"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "13 of 13 views used" in out
    cam = {c.id: c for c in load_scene(scene_copy).cameras}["cam03"]
    i = cam.intrinsics
    assert (i.width, i.height) == (640, 480)
    assert abs(i.fx - 535.9157) < 1.0 and abs(i.fy - 535.9157) < 1.0
    assert abs(i.cx - 342.2832) < 1.0 and abs(i.cy - 235.5708) < 1.0
    assert i.distortion[0] == pytest.approx(-0.26637, abs=0.01)
    # the scene's FOV follows the lens (with its distortion), the comments and other cameras stay
    assert np.degrees(cam.fov) == pytest.approx(67.2, abs=0.5)
    text = scene_copy.read_text()
    assert text.startswith("# my lab's notes: keep me")
    assert tomllib.loads(text)["cameras"][0].get("intrinsics") is None


def test_json_lists_every_view_with_its_error(scene_copy, capsys):
    import json

    folder = data_dir("opencv-chessboard-left-right")
    rc = main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(folder),
               "--glob", "left0*.jpg", "--board", "chessboard:9x6:25", "--json", "--dry-run"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert not res["written"]
    assert len(res["views"]) == 9 and all(v["used"] and v["error_px"] < 1.5 for v in res["views"])
    assert res["rms_px"] < 0.6


def test_blurred_view_is_rejected_with_its_reason():
    folder = data_dir("opencv-chessboard-left-right")
    img = cv2.imread(str(folder / "left01.jpg"))
    det = BoardDetector(parse_board("chessboard:9x6:25"))
    assert det.detect(img, "sharp").reason == ""
    blurred = det.detect(cv2.GaussianBlur(img, (0, 0), 2.5), "blurred")
    assert blurred.reason.startswith("blurred")


def test_caliscope_chessboard_frames():
    """caliscope's upstream expectations: 54 corners in frame 100, none in frame 000, and the
    same corner order in the four cameras' views of one board pose (frame 1070)."""
    folder = data_dir("caliscope-4cam-charuco") / "chessboard_intrinsic"
    det = BoardDetector(parse_board("chessboard:9x6:1"))
    assert det.detect(cv2.imread(str(folder / "cam_0_frame_100.jpg")), "100").image_points.shape[0] == 54
    none = det.detect(cv2.imread(str(folder / "cam_0_frame_000.jpg")), "000")
    assert not none.found and "not found" in none.reason
    rows, cols = [], []
    for cam in range(4):
        p = det.detect(cv2.imread(str(folder / f"cam_{cam}_frame_1070.jpg")), str(cam)).image_points.reshape(-1, 2)
        rows.append((p[8] - p[0]) / np.linalg.norm(p[8] - p[0]))
        cols.append((p[45] - p[0]) / np.linalg.norm(p[45] - p[0]))
    for a in rows:
        assert all(a @ b > 0.5 for b in rows)
    for a in cols:
        assert all(a @ b > 0.5 for b in cols)


def _charuco_views(video, board):
    det = BoardDetector(board)
    cap = cv2.VideoCapture(str(video))
    views, i = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        views.append(det.detect(frame, f"frame {i}"))
        i += 1
    return judge_views(views, board, (1280, 720), 0.01)


@pytest.mark.parametrize("cam", [0, 1])
def test_charuco_video_against_caliscope(cam):
    """The inverted 4x5 ChArUco board of the caliscope session: detected only as inverted, and a
    calibration from its 57 frames agrees with caliscope's focal length within 3 %."""
    root = data_dir("caliscope-4cam-charuco") / "post_optimization"
    video = root / "calibration" / "extrinsic" / f"cam_{cam}.mp4"
    ref = tomllib.loads((root / "camera_array.toml").read_text())["cameras"][str(cam)]
    views = _charuco_views(video, parse_board("charuco:4x5:5.4:4.05:DICT_4X4_1000:inverted"))
    fit = calibrate(views, (1280, 720), calibration_flags(zero_tangent=True, fix_k3=True))
    assert len(fit.used) >= 15
    assert any(v.reason.startswith("duplicate") for v in fit.views)
    assert fit.rms < 0.5
    k = np.array(ref["matrix"])
    assert fit.intrinsics.fx == pytest.approx(k[0, 0], rel=0.03)
    assert fit.intrinsics.fy == pytest.approx(k[1, 1], rel=0.03)
    if cam == 0:
        plain = _charuco_views(video, parse_board("charuco:4x5:5.4:4.05:DICT_4X4_1000"))
        assert sum(v.found for v in plain) == 0


def test_pose2sim_portrait_checkerboards():
    """pose2sim's 7 photos of a 4x7 board (1088x1920, portrait): all found, sub-pixel fit,
    principal point near the image centre."""
    folder = data_dir("pose2sim-4cam-person") / "calibration" / "intrinsics" / "int_cam01_img"
    det = BoardDetector(parse_board("chessboard:4x7:60"))
    views = [det.detect(cv2.imread(str(f)), f.name) for f in sorted(folder.glob("*.jpg"))]
    assert sum(v.found for v in views) == 7
    fit = calibrate(views, (1088, 1920))
    assert fit.rms < 0.5
    assert abs(fit.intrinsics.cx - 544) < 0.05 * 1088 and abs(fit.intrinsics.cy - 960) < 0.05 * 1920
    assert fit.intrinsics.fx == pytest.approx(fit.intrinsics.fy, rel=0.01)


def test_board_never_found_is_one_line_and_leaves_the_scene(scene_copy, capsys):
    folder = data_dir("opencv-chessboard-left-right")
    before = bytes_of(scene_copy)
    rc = main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(folder),
               "--glob", "left0[1-5].jpg", "--board", "chessboard:10x7:25"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "0 usable distinct views" in err[0] and "at least 4" in err[0] and "not found" in err[0]
    assert bytes_of(scene_copy) == before


def test_too_few_views_and_unknown_camera(scene_copy, tmp_path, capsys):
    folder = data_dir("opencv-chessboard-left-right")
    few = tmp_path / "few"
    few.mkdir()
    for name in ("left01.jpg", "left02.jpg"):
        (few / name).write_bytes((folder / name).read_bytes())
    before = bytes_of(scene_copy)
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(few),
                 "--board", "chessboard:9x6:25"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 usable distinct views" in err[0] and "at least 4" in err[0]
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "nope", "--images", str(few),
                 "--board", "chessboard:9x6:25"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no camera 'nope'" in err[0]
    assert bytes_of(scene_copy) == before


def test_charuco_video_through_the_cli(tmp_path, capsys):
    """`--video`: every 2nd frame, duplicates of a still board dropped, the scene updated."""
    root = data_dir("caliscope-4cam-charuco") / "post_optimization"
    scene = tmp_path / "s.toml"
    from .conftest import EXAMPLE_SCENE

    scene.write_text(EXAMPLE_SCENE.read_text())
    rc = main(["intrinsics", "--scene", str(scene), "--camera", "cam02", "--video",
               str(root / "calibration" / "extrinsic" / "cam_1.mp4"), "--every", "2",
               "--board", "charuco:4x5:5.4:4.05:DICT_4X4_1000:inverted", "--zero-tangent", "--fix-k3", "--json"])
    assert rc == 0
    import json

    res = json.loads(capsys.readouterr().out)
    names = [v["name"] for v in res["views"]]
    assert names[:3] == ["frame 0", "frame 2", "frame 4"] and len(names) == 29
    assert any(v["reason"].startswith("duplicate") for v in res["views"])
    cam = {c.id: c for c in load_scene(scene).cameras}["cam02"]
    assert cam.intrinsics.width == 1280 and cam.intrinsics.fx == pytest.approx(760.33, rel=0.05)
