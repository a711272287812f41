"""Camera intrinsics from views of a chessboard or ChArUco board (OpenCV).

Each view is detected (chessboard: `findChessboardCorners` + `cornerSubPix`, falling back on
`findChessboardCornersSB`; ChArUco: `cv2.aruco.CharucoDetector`), judged (blurred, partial,
duplicate) and the kept views go to `cv2.calibrateCameraExtended`; views whose reprojection
error is far above the others are dropped and the calibration is run once more.
Arrays in, dataclasses out: no file I/O here (`calibration.views` reads the images and videos);
errors about the board spec name the input "board".
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration.errors import BadInput
from camnet.errors import UserError
from camnet.scene import Intrinsics

MIN_VIEWS = 4
"""Views with the board found that a calibration needs (OpenCV runs with fewer, but the
principal point and distortion are then not determined)."""
DUPLICATE_MOTION = 0.005
"""Fraction of the image diagonal: a view whose corners lie within this of an earlier kept view is
the same pose (the same image twice, a still board in a video); videos use a larger `min_motion`."""
MIN_TILT_SPREAD_DEG = 5.0
"""The board's normal must differ by at least this much between two of the used views: views that
only slide a board facing the camera the same way leave the focal length undetermined (it trades
against the distance), and OpenCV still returns one, confidently wrong."""
MAX_BLUR_FRACTION = 0.18
MAX_BLUR_PX = 3.0
"""A chessboard view is blurred when its black-to-white edge (cv2.estimateChessboardSharpness)
is wider than MAX_BLUR_PX (OpenCV's guidance) and than MAX_BLUR_FRACTION of a square: a board
filling a tall image has wide edges in pixels yet sharp corners."""
MIN_CHARUCO_FRACTION = 0.5
"""A ChArUco view is partial when fewer than this fraction of the board's corners are found."""
MIN_RELATIVE_SHARPNESS = 0.35
"""A ChArUco view is blurred when its Laplacian variance is below this fraction of the views' median."""
OUTLIER_FACTOR = 3.0
OUTLIER_MIN_PX = 2.0
"""A view is an outlier when its reprojection error exceeds OUTLIER_FACTOR times the median and
OUTLIER_MIN_PX: a wrongly ordered or misdetected board is off by many pixels, while a good view
near the image edge may be 1 px off (OpenCV's own left02.jpg is 1.18 px) and must stay."""


@dataclass(frozen=True)
class Board:
    kind: str  # "chessboard" or "charuco"
    cols: int  # chessboard: inner corners across; charuco: squares across
    rows: int
    square: float  # side of a square (any length unit; reported views' distances use it)
    marker: float = 0.0  # charuco marker side
    dictionary: str = ""  # charuco: e.g. DICT_4X4_1000
    inverted: bool = False  # charuco printed white-on-black
    legacy: bool = False  # charuco made by OpenCV < 4.6 (even row counts differ)

    @property
    def n_corners(self) -> int:
        if self.kind == "chessboard":
            return self.cols * self.rows
        return (self.cols - 1) * (self.rows - 1)

    def object_points(self) -> np.ndarray:
        """Board-frame corner coordinates (chessboard, row-major as OpenCV returns them)."""
        grid = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2)
        return np.column_stack([grid * self.square, np.zeros(len(grid))]).astype(np.float32)

    def describe(self) -> str:
        if self.kind == "chessboard":
            return f"chessboard {self.cols}x{self.rows} inner corners, square {self.square:g}"
        return (f"ChArUco {self.cols}x{self.rows} squares, square {self.square:g}, marker {self.marker:g}, "
                f"{self.dictionary}" + (", inverted" if self.inverted else ""))


BOARD_HELP = ("chessboard:COLSxROWS:SQUARE (inner corners) or "
              "charuco:COLSxROWS:SQUARE:MARKER:DICT[:inverted][:legacy] (squares)")


def _bad_board(message: str) -> BadInput:
    return BadInput(message, parameter="board")


def _number(text: str, fail: BadInput) -> float:
    """A number from the spec; `fail` when it is not one."""
    try:
        return float(text)
    except ValueError:
        raise fail from None


def _chessboard(parts: list[str], cols: int, rows: int, square: float, fail: BadInput) -> Board:
    if len(parts) != 3:
        raise fail
    if cols < 2 or rows < 2:
        raise _bad_board(f"a chessboard needs at least 2x2 inner corners, got {cols}x{rows}")
    return Board("chessboard", cols, rows, square)


def _aruco_dictionary(name: str) -> str:
    """OpenCV's name of an ArUco dictionary (DICT_ added when missing), checked."""
    dictionary = name.upper()
    if not dictionary.startswith("DICT_"):
        dictionary = "DICT_" + dictionary
    if not hasattr(cv2.aruco, dictionary):
        known = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
        raise _bad_board(f"unknown ArUco dictionary {name!r} (e.g. {', '.join(known[:6])}, ...)")
    return dictionary


def _charuco(parts: list[str], cols: int, rows: int, square: float, fail: BadInput) -> Board:
    if len(parts) < 5:
        raise fail
    marker = _number(parts[3], fail)
    if not 0 < marker < square:
        raise _bad_board(f"marker side must be in (0, square = {square:g}), got {parts[3]}")
    dictionary = _aruco_dictionary(parts[4])
    options = {p.lower() for p in parts[5:]}
    unknown = options - {"inverted", "legacy"}
    if unknown:
        raise _bad_board(f"unknown ChArUco option(s) {', '.join(sorted(unknown))} (inverted, legacy)")
    if cols < 3 or rows < 3:
        raise _bad_board(f"a ChArUco board needs at least 3x3 squares, got {cols}x{rows}")
    return Board("charuco", cols, rows, square, marker, dictionary, "inverted" in options, "legacy" in options)


_BOARD_KINDS = {"chessboard": _chessboard, "charuco": _charuco}


def parse_board(spec: str) -> Board:
    """A board spec (`BOARD_HELP`) as a Board; errors name the input "board"."""
    parts = spec.strip().split(":")
    fail = _bad_board(f"cannot read {spec!r}; expected {BOARD_HELP}")
    if len(parts) < 3:
        raise fail
    m = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
    if not m:
        raise fail
    square = _number(parts[2], fail)
    if square <= 0 or not math.isfinite(square):
        raise _bad_board(f"square size must be > 0, got {parts[2]}")
    kind = _BOARD_KINDS.get(parts[0].lower())
    if kind is None:
        raise fail
    return kind(parts, int(m[1]), int(m[2]), square, fail)


# ---------------------------------------------------------------------------- detection


@dataclass(frozen=True)
class ViewDetection:
    name: str  # image file name or "frame N"
    image_points: np.ndarray | None  # (K, 1, 2) float32
    object_points: np.ndarray | None  # (K, 3) float32
    reason: str = ""  # why the view is not used ("" = kept)
    sharpness: float = float("nan")  # chessboard: edge width / square; charuco: Laplacian variance

    @property
    def found(self) -> bool:
        return self.image_points is not None


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def _charuco_detector(board: Board):
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    cb = cv2.aruco.CharucoBoard((board.cols, board.rows), board.square, board.marker, dictionary)
    if board.legacy:
        cb.setLegacyPattern(True)
    params = cv2.aruco.DetectorParameters()
    params.detectInvertedMarker = board.inverted
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cb, cv2.aruco.CharucoDetector(cb, cv2.aruco.CharucoParameters(), params)


class BoardDetector:
    """Finds the board in one view and says why a view cannot be used."""

    def __init__(self, board: Board):
        self.board = board
        if board.kind == "charuco":
            self._cb, self._detector = _charuco_detector(board)

    def detect(self, image: np.ndarray, name: str) -> ViewDetection:
        gray = _gray(np.asarray(image))
        if self.board.kind == "chessboard":
            return self._chessboard(gray, name)
        return self._charuco(gray, name)

    def _chessboard(self, gray: np.ndarray, name: str) -> ViewDetection:
        b = self.board
        size = (b.cols, b.rows)
        ok, corners = cv2.findChessboardCorners(
            gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
        if ok:
            square_px = _mean_square_px(corners.reshape(-1, 2), size)
            win = int(np.clip(0.4 * square_px, 3, 11))  # OpenCV samples use 11; stay inside a square
            corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1),
                                       (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        else:
            ok, corners = cv2.findChessboardCornersSB(
                gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
        if not ok:
            return ViewDetection(name, None, None, "board not found (or not wholly in view)")
        corners = corners.astype(np.float32).reshape(-1, 1, 2)
        square_px = _mean_square_px(corners.reshape(-1, 2), size)
        edge = float(cv2.estimateChessboardSharpness(gray, size, corners)[0][0])
        blur = edge / max(square_px, 1e-9)
        det = ViewDetection(name, corners, b.object_points(), "", blur)
        if blur > MAX_BLUR_FRACTION and edge > MAX_BLUR_PX:
            return _reject(det, f"blurred (edge {edge:.1f} px = {blur:.0%} of a square, limit {MAX_BLUR_FRACTION:.0%})")
        return det

    def _charuco(self, gray: np.ndarray, name: str) -> ViewDetection:
        corners, ids, _, marker_ids = self._detector.detectBoard(gray)
        n = 0 if ids is None else len(ids)
        if n == 0:
            markers = 0 if marker_ids is None else len(marker_ids)
            hint = f" ({markers} markers, check the dictionary and 'inverted')" if markers else ""
            return ViewDetection(name, None, None, "board not found" + hint)
        obj = self._cb.getChessboardCorners()[ids.ravel()].astype(np.float32)
        corners = corners.astype(np.float32).reshape(-1, 1, 2)
        hull = cv2.convexHull(corners)
        mask = np.zeros(gray.shape, np.uint8)
        cv2.fillConvexPoly(mask, hull.astype(np.int32), 255)
        lap = cv2.Laplacian(gray, cv2.CV_64F)
        sharp = float(lap[mask > 0].var()) if mask.any() else 0.0
        det = ViewDetection(name, corners, obj, "", sharp)
        need = max(6, int(math.ceil(MIN_CHARUCO_FRACTION * self.board.n_corners)))
        if n < need:
            return _reject(det, f"partial view ({n} of {self.board.n_corners} corners, need {need})")
        if _collinear(obj):
            return _reject(det, "partial view (corners on one line)")
        return det


def _reject(det: ViewDetection, reason: str) -> ViewDetection:
    return ViewDetection(det.name, det.image_points, det.object_points, reason, det.sharpness)


def _collinear(obj: np.ndarray) -> bool:
    xy = obj[:, :2] - obj[:, :2].mean(axis=0)
    s = np.linalg.svd(xy, compute_uv=False)
    return len(s) < 2 or s[1] < 1e-6 * max(s[0], 1e-12)


def _mean_square_px(corners: np.ndarray, size: tuple[int, int]) -> float:
    grid = corners.reshape(size[1], size[0], 2)
    dx = np.linalg.norm(np.diff(grid, axis=1), axis=-1).mean()
    dy = np.linalg.norm(np.diff(grid, axis=0), axis=-1).mean()
    return float((dx + dy) / 2)


def judge_views(views: list[ViewDetection], board: Board, image_size: tuple[int, int],
                min_motion: float = DUPLICATE_MOTION) -> list[ViewDetection]:
    """Cross-view checks: ChArUco blur relative to the other views, and near-duplicate views.

    `min_motion` (fraction of the image diagonal): a view whose corners lie within this of any
    kept view is a duplicate (the same image twice; a video holds many copies of one pose, and a
    board moved away and back is the same pose again). 0 keeps every view.
    """
    out = list(views)
    if board.kind == "charuco":
        kept = [v.sharpness for v in out if v.found and not v.reason]
        if kept:
            med = float(np.median(kept))
            for i, v in enumerate(out):
                if v.found and not v.reason and v.sharpness < MIN_RELATIVE_SHARPNESS * med:
                    out[i] = _reject(v, f"blurred (sharpness {v.sharpness:.0f} < {MIN_RELATIVE_SHARPNESS:.0%} "
                                        f"of the median {med:.0f})")
    return mark_duplicates(out, image_size, min_motion)


def mark_duplicates(views: list[ViewDetection], image_size: tuple[int, int],
                    min_motion: float = DUPLICATE_MOTION) -> list[ViewDetection]:
    """The views, each kept view whose corners lie within `min_motion` of the image diagonal of an
    earlier kept one rejected as its duplicate."""
    out = list(views)
    if min_motion <= 0:
        return out
    diag = math.hypot(*image_size)
    kept: list[ViewDetection] = []
    for i, v in enumerate(out):
        if not v.found or v.reason:
            continue
        twin = next(((k, m) for k in kept for m in [_motion(k, v)] if m is not None and m < min_motion * diag), None)
        if twin is not None:
            out[i] = _reject(v, f"duplicate of {twin[0].name} (board moved {twin[1]:.1f} px)")
            continue
        kept.append(v)
    return out


def _motion(a: ViewDetection, b: ViewDetection) -> float | None:
    """Mean displacement (pixels) of the corners two views share, None when they share under 4."""
    ma, mb = _corner_map(a), _corner_map(b)
    common = sorted(set(ma) & set(mb))
    if len(common) < 4:
        return None
    return float(np.mean([np.linalg.norm(ma[k] - mb[k]) for k in common]))


def _corner_map(v: ViewDetection) -> dict[tuple, np.ndarray]:
    return {tuple(np.round(o, 6)): p for o, p in zip(v.object_points, v.image_points.reshape(-1, 2))}


# ---------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class IntrinsicsFit:
    intrinsics: Intrinsics
    rms: float  # px, over the used views
    views: tuple[ViewDetection, ...]  # every view, with its reason when not used
    view_errors: dict[str, float]  # px RMS per used view
    std: dict[str, float] = field(default_factory=dict)  # 1-sigma of fx, fy, cx, cy (px)

    @property
    def used(self) -> list[ViewDetection]:
        return [v for v in self.views if v.found and not v.reason]


def calibration_flags(fix_aspect: bool = False, zero_tangent: bool = False, fix_k3: bool = False,
                      rational: bool = False) -> int:
    flags = 0
    if fix_aspect:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if zero_tangent:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    if fix_k3:
        flags |= cv2.CALIB_FIX_K3
    if rational:
        flags |= cv2.CALIB_RATIONAL_MODEL
    return flags


def calibrate(views: list[ViewDetection], image_size: tuple[int, int], flags: int = 0,
              camera_id: str = "camera", source: str | None = None, drop_outliers: bool = True) -> IntrinsicsFit:
    """Calibrate from the kept views; `image_size` is (width, height). At least MIN_VIEWS distinct
    views (duplicates of a pose are dropped here too) with the board tilted MIN_TILT_SPREAD_DEG apart."""
    views = mark_duplicates(list(views), image_size)
    used = [i for i, v in enumerate(views) if v.found and not v.reason]
    if len(used) < MIN_VIEWS:
        found = sum(v.found for v in views)
        raise UserError(f"camera {camera_id!r}: {len(used)} usable distinct views of the board ({found} found in "
                        f"{len(views)} images); calibration needs at least {MIN_VIEWS} distinct views"
                        + _reasons_hint(views), source=source)
    _check_orientations([views[i] for i in used], camera_id, source)
    result = _run(views, used, image_size, flags)
    errors = result[4]
    if drop_outliers and len(used) > MIN_VIEWS:
        med = float(np.median(errors))
        bad = [i for i, e in zip(used, errors) if e > max(OUTLIER_FACTOR * med, OUTLIER_MIN_PX)]
        if bad and len(used) - len(bad) >= MIN_VIEWS:
            for i in bad:
                e = errors[used.index(i)]
                views[i] = _reject(views[i], f"outlier (reprojection {e:.2f} px, median {med:.2f})")
            used = [i for i in used if i not in bad]
            result = _run(views, used, image_size, flags)
    rms, k, dist, std_intr, errors = result
    w, h = image_size
    intr = Intrinsics(int(w), int(h), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                      tuple(float(x) for x in dist.ravel()))
    std = {n: float(s) for n, s in zip(("fx", "fy", "cx", "cy"), std_intr.ravel()[:4])}
    if flags & cv2.CALIB_FIX_ASPECT_RATIO and not std["fx"]:
        std["fx"] = std["fy"]  # OpenCV reports fx as fixed; fx = fy here
    return IntrinsicsFit(intr, float(rms), tuple(views), {views[i].name: float(e) for i, e in zip(used, errors)}, std)


def _run(views, used, image_size, flags):
    obj = [views[i].object_points for i in used]
    img = [views[i].image_points for i in used]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-9)
    k0 = np.eye(3)  # with CALIB_FIX_ASPECT_RATIO, fx/fy = 1 comes from this initial matrix
    try:
        rms, k, dist, _, _, std_intr, _, errors = cv2.calibrateCameraExtended(
            obj, img, tuple(int(x) for x in image_size), k0, None, flags=flags, criteria=criteria)
    except cv2.error as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "no solution"
        raise UserError(f"OpenCV could not calibrate from {len(used)} views ({reason}); take views with the board "
                        "tilted at more angles") from None
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise UserError(f"the calibration from {len(used)} views diverged (fx = {k[0, 0]:.4g}); take views with the "
                        "board tilted at more angles and covering the image corners")
    return rms, k, dist, std_intr, np.asarray(errors).ravel()


def orientation_spread_deg(views: list[ViewDetection]) -> float:
    """How differently the board is oriented across views (degrees, about the largest angle between
    two views' board planes), from their homographies alone, so a degenerate fit cannot fake it.

    With H = K [r1 r2 t] the board-to-image homography of a view, two views whose boards lie in
    parallel planes (the same rotation, or one turned about the board's normal, which constrains the
    focal length no better) give H_a^-1 H_b = [[R2 s, u], [0 0, w]]: a 2-D rotation and scale R2 s
    and no perspective row. Tilting the plane by phi puts about sin(phi) off that form (the
    perspective row scaled by the board's extent); the largest departure over the pairs is returned
    as an angle.
    """
    hs, extent = [], 1.0
    for v in views:
        obj = v.object_points[:, :2].astype(np.float64)
        h, _ = cv2.findHomography(obj, v.image_points.reshape(-1, 2).astype(np.float64))
        if h is not None:
            hs.append(h)
        extent = max(extent, float(np.ptp(obj, axis=0).max()))
    worst = 0.0
    for i, a in enumerate(hs):
        inv = np.linalg.inv(a)
        for b in hs[i + 1:]:
            m = inv @ b
            scale = math.sqrt(abs(np.linalg.det(m[:2, :2]))) or 1.0
            skew = max(abs(m[0, 0] - m[1, 1]), abs(m[0, 1] + m[1, 0])) / (2 * scale)
            worst = max(worst, skew, float(extent * np.abs(m[2, :2]).max() / scale))
    return float(np.degrees(np.arcsin(min(worst, 1.0))))


def _check_orientations(views: list[ViewDetection], camera_id: str, source: str | None) -> None:
    spread = orientation_spread_deg(views)
    if spread < MIN_TILT_SPREAD_DEG:
        raise UserError(f"camera {camera_id!r}: the board faces the camera the same way in all {len(views)} views "
                        f"(orientations within {spread:.1f} deg, need {MIN_TILT_SPREAD_DEG:g}): the focal length is "
                        "not determined; tilt the board 10-45 deg in several directions", source=source)


def _reasons_hint(views: list[ViewDetection]) -> str:
    reasons: dict[str, int] = {}
    for v in views:
        if v.reason:
            key = v.reason.split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
    if not reasons:
        return ""
    return " (" + ", ".join(f"{n} {r}" for r, n in sorted(reasons.items(), key=lambda x: -x[1])) + ")"
