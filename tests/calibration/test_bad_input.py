"""Bad input to calibration, as classes: views that are not distinct poses of the board, images over
the decoding budget, a placements CSV with a bad cell, numeric flags out of range. Each is refused
in one line naming what is wrong (exit code 2), and nothing is fitted or written."""

from __future__ import annotations

import math
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.cli import main
from calibration.intrinsics import BoardDetector, calibrate, judge_views, parse_board
from calibration.sessions import read_placements_csv
from camnet.errors import UserError
from camnet.scene import load_scene
from recordings.avi import MjpegAviWriter
from camnet.images import MAX_IMAGE_PIXELS, check_image

from .conftest import REPO, bytes_of, data_dir

BOARD = "chessboard:9x6:25"
F_TRUE, SIZE = 500.0, (640, 480)


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def board_texture(square_px: int = 20) -> np.ndarray:
    """A 10 x 7 squares chessboard (9 x 6 inner corners) with a white border, 8-bit grey."""
    cols, rows, border = 10, 7, square_px
    img = np.full((rows * square_px + 2 * border, cols * square_px + 2 * border), 255, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                y, x = border + r * square_px, border + c * square_px
                img[y:y + square_px, x:x + square_px] = 0
    return img


def board_view(tilt_x_deg: float, tilt_y_deg: float, shift: tuple[float, float]) -> np.ndarray:
    """The board (25 mm squares) seen by a pinhole with f = F_TRUE px, 600 mm away, tilted about the
    board's x and y axes and shifted (mm): a real projective view, rendered with a homography."""
    tex = board_texture()
    mm_per_px = 25.0 / 20
    k = np.array([[F_TRUE, 0, SIZE[0] / 2], [0, F_TRUE, SIZE[1] / 2], [0, 0, 1]])
    rx, _ = cv2.Rodrigues(np.array([math.radians(tilt_x_deg), 0, 0]))
    ry, _ = cv2.Rodrigues(np.array([0, math.radians(tilt_y_deg), 0]))
    r = ry @ rx
    centre = np.array([tex.shape[1] / 2, tex.shape[0] / 2]) * mm_per_px
    t = np.array([shift[0], shift[1], 600.0]) - r @ np.array([centre[0], centre[1], 0.0])
    h = k @ np.column_stack([r[:, 0], r[:, 1], t]) @ np.diag([mm_per_px, mm_per_px, 1.0])
    out = cv2.warpPerspective(tex, h, SIZE, flags=cv2.INTER_AREA, borderValue=128)
    return cv2.cvtColor(cv2.GaussianBlur(out, (3, 3), 0.6), cv2.COLOR_GRAY2BGR)


TILTED = [(-25, 0, (0, 0)), (25, 10, (20, -10)), (0, -30, (-30, 20)), (15, 25, (10, 30)), (-20, -20, (-20, -20)),
          (30, -15, (25, 5))]
SLID = [(0, 0, (x, y)) for x, y in ((-60, -40), (60, -40), (-60, 40), (60, 40), (0, 0), (0, 50))]


def write_views(folder: Path, poses) -> Path:
    folder.mkdir()
    for i, (ax, ay, shift) in enumerate(poses):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), board_view(ax, ay, shift))
    return folder


def detections(poses):
    det = BoardDetector(parse_board(BOARD))
    views = [det.detect(board_view(*p), f"view{i}") for i, p in enumerate(poses)]
    assert all(v.found and not v.reason for v in views)
    return views


def test_tilted_views_recover_the_focal_length():
    """The positive control: distinct, tilted views give f within 2 %."""
    fit = calibrate(judge_views(detections(TILTED), parse_board(BOARD), SIZE), SIZE)
    assert fit.intrinsics.fx == pytest.approx(F_TRUE, rel=0.02) and len(fit.used) == len(TILTED)


def test_views_that_only_slide_the_board_are_refused_not_fitted():
    """Six distinct positions, one orientation: OpenCV would return some focal length; we refuse."""
    with pytest.raises(UserError, match=r"faces the camera the same way in all 6 views .* not determined"):
        calibrate(detections(SLID), SIZE)


def test_views_turned_only_about_the_boards_normal_are_refused_too():
    """Turning the board in its own plane keeps its plane: no more information on the focal length."""
    det = BoardDetector(parse_board(BOARD))
    base = board_view(0, 0, (0, 0))
    views = []
    for i, (angle, dx) in enumerate([(0, 0), (15, 30), (-20, -40), (35, 10), (-40, 25), (60, -20)]):
        m = cv2.getRotationMatrix2D((320, 240), angle, 1.0)
        m[0, 2] += dx
        views.append(det.detect(cv2.warpAffine(base, m, SIZE, borderValue=(128, 128, 128)), f"turned{i}"))
    assert sum(v.found for v in views) == 6
    with pytest.raises(UserError, match="faces the camera the same way"):
        calibrate(views, SIZE)


def test_the_same_image_six_times_is_one_distinct_view(scene_copy, tmp_path, capsys):
    src = write_views(tmp_path / "one", TILTED[:1]) / "view00.png"
    same = tmp_path / "same"
    same.mkdir()
    for i in range(6):
        shutil.copy(src, same / f"copy{i}.png")
    before = bytes_of(scene_copy)
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(same),
                 "--board", BOARD]) == 2
    err = one_line(capsys)
    assert "1 usable distinct views" in err and "6 found in 6 images" in err and "5 duplicate" in err
    assert bytes_of(scene_copy) == before
    # called directly, calibrate() does not fit copies either
    det = BoardDetector(parse_board(BOARD))
    views = [det.detect(cv2.imread(str(p)), p.name) for p in sorted(same.iterdir())]
    with pytest.raises(UserError, match="1 usable distinct views"):
        calibrate(views, SIZE)


@pytest.mark.slow  # decodes a video
def test_a_video_of_a_still_board_is_refused_with_the_distinct_count(scene_copy, tmp_path, capsys):
    video = tmp_path / "still.avi"
    w = MjpegAviWriter(video, *SIZE, 15.0)
    still = board_view(*TILTED[1])
    rng = np.random.default_rng(1)
    for _ in range(40):  # sensor noise, the same pose
        w.write(np.clip(still + rng.normal(0, 2, still.shape), 0, 255).astype(np.uint8))
    w.close()
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--video", str(video),
                 "--board", BOARD, "--every", "2"]) == 2
    err = one_line(capsys)
    assert "1 usable distinct views" in err and "20 found in 20 images" in err and "19 duplicate" in err


def test_tilted_views_through_the_command_are_written(scene_copy, tmp_path, capsys):
    folder = write_views(tmp_path / "views", TILTED)
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(folder),
                 "--board", BOARD, "--zero-tangent", "--fix-k3"]) == 0
    cam = {c.id: c for c in load_scene(scene_copy).cameras}["cam01"]
    assert cam.intrinsics.fx == pytest.approx(F_TRUE, rel=0.02)


# ---------------------------------------------------------------------------- decoding budget


def png_bomb(path: Path, width: int, height: int) -> Path:
    """A valid-looking PNG of a few hundred bytes that declares `width` x `height` pixels."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))
    return path


def jpeg_bomb(path: Path, width: int, height: int) -> Path:
    """A real JPEG whose start-of-frame header is patched to declare `width` x `height`."""
    data = bytearray(cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5:i + 9] = struct.pack(">HH", height, width)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("make", [png_bomb, jpeg_bomb])
def test_an_image_over_the_budget_is_refused_before_decoding(tmp_path, scene_copy, capsys, make):
    folder = write_views(tmp_path / "views", TILTED[:4])
    bomb = make(folder / "view99" if make is png_bomb else folder / "view99", 60000, 60000)
    bomb = bomb.rename(bomb.with_suffix(".png" if make is png_bomb else ".jpg"))
    assert 60000 * 60000 > MAX_IMAGE_PIXELS
    with pytest.raises(UserError, match="declares 60000x60000 pixels"):
        check_image(bomb)
    assert main(["intrinsics", "--scene", str(scene_copy), "--camera", "cam01", "--images", str(folder),
                 "--board", BOARD]) == 2
    err = one_line(capsys)
    assert str(bomb) in err and "over the decoding budget" in err and "not decoded" in err


def test_a_session_background_over_the_budget_is_refused(tmp_path):
    from recordings.session import SessionError, SessionWriter, load_session

    folder = tmp_path / "s"
    with SessionWriter(folder, fps=10.0) as w:
        w.add_camera("cam01", 64, 48)
        w.write("cam01", np.zeros((48, 64, 3), np.uint8), 0.0)
        w.set_background("cam01", np.zeros((48, 64, 3), np.uint8))
    png_bomb(folder / "cam01.background.png", 40000, 40000)
    with pytest.raises(SessionError, match=r"cameras\[0\]\.background: .*declares 40000x40000"):
        load_session(folder)


# ---------------------------------------------------------------------------- placements CSV


@pytest.mark.parametrize("row,where,reason", [
    ("nan,20,0,1", "line 2, column x", "must be finite"),
    ("10,inf,0,1", "line 2, column y", "must be finite"),
    ("10,20,soon,1", "line 2, column t_start", "must be a number (session seconds), got 'soon'"),
    ("10,20,0,1e12", "line 2, column t_end", "must be <= 1e+07 (session seconds), got '1e12'"),
    ("10,20,-5,1", "line 2, column t_start", "must be >= 0 (session seconds), got '-5'"),
    ("10,20,0", "line 2", "expected 4 numbers"),
    ("1e6,20,0,1", "line 2, columns x,y", "is outside the room"),
])
def test_a_bad_placements_row_names_the_line_and_column(tmp_path, row, where, reason):
    scene = load_scene(REPO / "recordings" / "calib-demo" / "scene.toml")
    csv = tmp_path / "p.csv"
    csv.write_text(f"x,y,t_start,t_end\n{row}\n")
    with pytest.raises(UserError) as exc:
        read_placements_csv(csv, scene)
    assert f"{csv}: {where}: " in str(exc.value) and reason in str(exc.value)


def test_a_placements_row_outside_the_room_is_refused_by_the_command(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    shutil.copy(REPO / "recordings" / "calib-demo" / "scene.toml", scene)
    csv = tmp_path / "p.csv"
    csv.write_text("30,40,0,1\n30,4000,2,3\n")
    before = bytes_of(scene)
    assert main(["pose", str(REPO / "recordings" / "calib-demo"), "--scene", str(scene), "--placements",
                 str(csv)]) == 2
    err = one_line(capsys)
    assert "line 2, columns x,y" in err and "outside the room" in err
    assert bytes_of(scene) == before


# ---------------------------------------------------------------------------- numeric flags


@pytest.mark.parametrize("args,flag,reason", [
    (["intrinsics", "--camera", "cam01", "--images", "x", "--board", BOARD, "--every", "nan"], "--every",
     "must be an integer"),
    (["intrinsics", "--camera", "cam01", "--video", "x", "--board", BOARD, "--every", "-1"], "--every", ">= 0"),
    (["intrinsics", "--camera", "cam01", "--video", "x", "--board", BOARD, "--min-motion", "inf"], "--min-motion",
     "must be finite"),
    (["intrinsics", "--camera", "cam01", "--video", "x", "--board", BOARD, "--min-motion", "2"], "--min-motion",
     "<= 1"),
    (["noise", "s", "--bootstrap", "1e9"], "--bootstrap", "must be an integer"),
    (["noise", "s", "--bootstrap", "-3"], "--bootstrap", ">= 0"),
    (["noise", "s", "--clip", "nan"], "--clip", "must be finite"),
    (["noise", "s", "--seed", "-1"], "--seed", ">= 0"),
    (["pose", "s", "--marker-height", "0"], "--marker-height", "> 0"),
    (["pose", "s", "--marker-height=-inf"], "--marker-height", "must be finite"),
])
def test_numeric_flags_are_refused_in_one_line_naming_the_flag(scene_copy, capsys, args, flag, reason):
    before = bytes_of(scene_copy)
    assert main([*args, "--scene", str(scene_copy)]) == 2
    err = one_line(capsys)
    assert err.startswith(f"error: {flag}: ") and reason in err
    assert bytes_of(scene_copy) == before


def test_a_marker_height_no_room_has_is_refused_before_measuring(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    shutil.copy(REPO / "recordings" / "calib-demo" / "scene.toml", scene)
    assert main(["pose", str(REPO / "recordings" / "calib-demo"), "--scene", str(scene), "--marker-height",
                 "5000"]) == 2
    assert one_line(capsys).startswith("error: --marker-height: must be <= 393.701 (inch: 10 m)")


def test_opencv_left_images_are_still_distinct_views():
    """Real photos: 13 distinct poses, none taken for a duplicate, tilts well apart."""
    folder = data_dir("opencv-chessboard-left-right")
    det = BoardDetector(parse_board(BOARD))
    views = [det.detect(cv2.imread(str(p)), p.name) for p in sorted(folder.glob("left*.jpg"))]
    judged = judge_views(views, parse_board(BOARD), (640, 480))
    assert sum(v.found and not v.reason for v in judged) == 13
