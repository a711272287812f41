"""Views of a calibration board from the user's files: a folder of images or a video.

Each image (or every N-th video frame) goes through `calibration.intrinsics.BoardDetector`, then
the cross-view checks (`judge_views`: relative blur, duplicates). Files that cannot be read are
refused in one line naming the file (a bad `every`, naming that input), and so is an image or video
whose declared size is over the decoding budget (`camnet.images.MAX_IMAGE_PIXELS`), before it is
decoded. Progress goes to stderr.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
from tqdm import tqdm

from calibration.errors import BadInput
from calibration.intrinsics import Board, BoardDetector, ViewDetection, judge_views
from camnet.errors import UserError
from camnet.images import check_image, check_video_frame

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
DEFAULT_MAX_VIDEO_VIEWS = 60
"""Frames a video gives by default (every N-th frame, N from its length)."""


def _image_files(folder: Path, pattern: str) -> list[Path]:
    """The folder's image files matching `pattern`, sorted; none is the user's error."""
    if not folder.is_dir():
        raise UserError("no such folder", source=str(folder))
    files = sorted(p for p in folder.glob(pattern) if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise UserError(f"no images ({', '.join('*' + s for s in IMAGE_SUFFIXES[:3])}, ...) in the folder; "
                        f"calibration needs at least 4 views", source=str(folder))
    return files


def folder_views(folder: str | Path, pattern: str, board: Board) -> tuple[list[ViewDetection], tuple[int, int]]:
    """(judged views, image size (width, height) in pixels) of the images in a folder; all of one size."""
    detector = BoardDetector(board)
    views, size = [], None
    for f in tqdm(_image_files(Path(folder), pattern), desc="detect", unit="img", file=sys.stderr, disable=None,
                  leave=False):
        check_image(f)  # refuse a decompression bomb before OpenCV allocates it
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError("not a readable image", source=str(f))
        s = (img.shape[1], img.shape[0])
        if size is None:
            size = s
        elif s != size:
            raise UserError(f"is {s[0]}x{s[1]}, the other images {size[0]}x{size[1]} (one camera, one size)",
                            source=str(f))
        views.append(detector.detect(img, f.name))
    return judge_views(views, board, size), size


def _video_frames(cap, every: int, n: int, detector: BoardDetector) -> tuple[list[ViewDetection], tuple | None]:
    """Detections on every `every`-th frame of an open capture of `n` frames (0: unknown)."""
    views, size, i = [], None, 0
    with tqdm(total=n or None, desc="detect", unit="frame", file=sys.stderr, disable=None, leave=False) as bar:
        while cap.grab():
            if i % every == 0:
                ok, img = cap.retrieve()
                if ok:
                    size = size or (img.shape[1], img.shape[0])
                    views.append(detector.detect(img, f"frame {i}"))
            i += 1
            bar.update(1)
    return views, size


def video_views(video: str | Path, board: Board, every: int = 0,
                min_motion: float = 0.02) -> tuple[list[ViewDetection], tuple[int, int]]:
    """(judged views, frame size (width, height) in pixels) of every `every`-th frame of a video
    (0: about `DEFAULT_MAX_VIDEO_VIEWS` frames); `min_motion`: see `judge_views`."""
    cap = cv2.VideoCapture(str(video))
    if not Path(video).is_file() or not cap.isOpened():
        raise UserError("no such video or OpenCV cannot open it", source=str(video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 0
    try:
        check_video_frame(video, cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    except UserError:
        cap.release()
        raise
    if every < 0:
        cap.release()
        raise BadInput(f"must be >= 1, got {every}", parameter="every")
    every = every or (max(1, math.ceil(n / DEFAULT_MAX_VIDEO_VIEWS)) if n else 1)
    try:
        views, size = _video_frames(cap, every, n, BoardDetector(board))
    finally:
        cap.release()
    if not views:
        raise UserError("holds no readable frames; calibration needs at least 4 views", source=str(video))
    return judge_views(views, board, size, min_motion), size
