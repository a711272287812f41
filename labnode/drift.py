"""Has the camera been bumped? Its background compared with the view reference taken at calibration.

A camera knocked by a cleaner or a ladder keeps delivering sharp frames and the scan-line keeps
finding the target, but every bearing is now off by the turn: the head would localize with a
wrong pose and never know. `DriftDetector` keeps a grey, downscaled frame every `sample_every`
seconds, and in its own thread (never in the frame loop) takes the per-pixel median of the last
`window` of them (people walking through drop out: the background) and estimates the turn that
maps the reference image onto it (`estimate_turn`): the camera's change of yaw and pitch in
degrees, which `NodeInfo` carries to the head (``pan_change_deg``, ``tilt_change_deg``).

`estimate_turn` is phase correlation (`cv2.phaseCorrelate`) refined through the one camera model:
the reference is warped by the homography of the turn estimated so far
(`camnet.camera.turn_homography`), the remaining shift is measured and turned into a correction
(`camnet.camera.turn_from_shift`), until the shift left is below a hundredth of a pixel. A turn
moves pixels far from the centre more than near it (and, for a tilted camera, rolls the image a
little), which a single shift would average into a few percent of error; the warp removes that.

The reference file (`camnet.view_reference`) is read again when it changes on disk, so a camera
re-posed with `calibrate repose` (which rewrites it) is compared with its new view without a
restart. Costs (benchmarks/bench_drift.py): ~15 ms of one core a second at 320x240 (the median and the
estimate), 0.15 ms per sample on the frame path.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from camnet.camera import turn_from_shift, turn_homography
from camnet.errors import UserError
from camnet.view_reference import ViewReference, is_moved, load_view_reference, turn_words
from labnode.images import ImageError, read_image

log = logging.getLogger(__name__)

COMPARE_WIDTH = 320
"""px: images wider than this are compared downscaled to it (the estimate's noise stays ~0.02°)."""
MIN_RESPONSE = 0.05
"""Phase correlation's peak below this: the two images share too little (a covered lens, the lights
off, a turn beyond the view's overlap): no estimate rather than a wrong one."""
MIN_MATCH = 0.5
"""The turned reference and the view must then correlate this well (normalized, -1..1), or the estimate
is refused: a view that changed (furniture moved, another room) is not a turn."""
ITERATIONS = 8
MAX_TURN_DEG = 30.0
"""A turn beyond this is not a bump the pose can be repaired from (the estimate is refused)."""


@dataclass(frozen=True)
class Turn:
    """A camera's view change since its reference, degrees: yaw as theta (positive turned left) and
    pitch as tilt (positive looks further down); `response` is phase correlation's peak (0..1)."""

    pan_deg: float
    tilt_deg: float
    response: float


def grey_scaled(image: np.ndarray, scale: float) -> np.ndarray:
    """A float32 grey image scaled by `scale` (area-averaged when shrinking)."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if scale != 1.0:
        size = (max(8, round(g.shape[1] * scale)), max(8, round(g.shape[0] * scale)))
        g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
    return g.astype(np.float32)


def compare_scale(width: int) -> float:
    return min(1.0, COMPARE_WIDTH / float(width))


def estimate_turn(reference: np.ndarray, current: np.ndarray, ref: ViewReference) -> Turn | None:
    """The turn that makes `reference`'s view into `current`'s (grey or BGR images of one size,
    the reference's size times any scale), or None when the images do not overlap enough."""
    scale = reference.shape[1] / float(ref.width)
    if current.shape[:2] != reference.shape[:2]:
        raise ValueError(f"images of {current.shape[1]}x{current.shape[0]} and {reference.shape[1]}x"
                         f"{reference.shape[0]} px cannot be compared")
    g0, g1 = grey_scaled(reference, 1.0), grey_scaled(current, 1.0)
    k = np.asarray(ref.matrix(scale))
    fx, fy = k[0, 0], k[1, 1]
    size = (g0.shape[1], g0.shape[0])
    window = cv2.createHanningWindow(size, cv2.CV_32F)
    d_theta = d_tilt = 0.0
    response = 0.0
    for _ in range(ITERATIONS):
        warped = cv2.warpPerspective(g0, turn_homography(k, ref.pose, d_theta, d_tilt), size,
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        (dx, dy), response = cv2.phaseCorrelate(warped, g1, window)
        if response < MIN_RESPONSE:
            return None
        step_theta, step_tilt = turn_from_shift(dx, dy, fx, fy, ref.tilt + d_tilt)
        d_theta, d_tilt = d_theta + step_theta, d_tilt + step_tilt
        if max(abs(d_theta), abs(d_tilt)) > math.radians(MAX_TURN_DEG):
            return None
        if abs(dx) < 0.01 and abs(dy) < 0.01:
            break
    if _match(warped, g1) < MIN_MATCH:
        return None  # phase correlation locked onto something, but the turned reference is not this view
    return Turn(math.degrees(d_theta), math.degrees(d_tilt), float(response))


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Normalized correlation of two grey images over their central part (the warp's borders left out)."""
    h, w = a.shape
    y, x = h // 8, w // 8
    a, b = a[y:h - y, x:w - x].ravel(), b[y:h - y, x:w - x].ravel()
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / den if den > 0 else 0.0


def median_background(frames) -> np.ndarray:
    """The per-pixel median of grey frames (people passing through drop out)."""
    stack = np.stack(list(frames))
    n = len(stack)
    if n == 1:
        return stack[0]
    k = n // 2
    upper = np.partition(stack, k, axis=0)[k]  # a partial sort: ~3x faster than np.median's
    if n % 2:
        return upper.astype(np.float32)
    return ((np.partition(stack, k - 1, axis=0)[k - 1] + upper) / 2).astype(np.float32)


class DriftDetector:
    """One camera's bump watch: `offer` every frame (cheap), `turn` the latest estimate."""

    def __init__(self, camera_id: str, reference_path: str | Path, *, sample_every: float = 0.4, window: int = 5,
                 estimate_every: float = 1.0):
        self.camera_id = camera_id
        self.path = Path(reference_path)
        self.sample_every, self.estimate_every = sample_every, estimate_every
        self._samples: deque[np.ndarray] = deque(maxlen=window)
        self._lock = threading.Lock()
        self._sampled_at = -math.inf
        self._turn: Turn | None = None
        self._moved = False
        self._stop = threading.Event()
        self._mtime = 0.0
        self._size_said = False
        self._failed = ""  # the last failure said
        self.ref, self._ref_image = self._load()
        self.estimates = 0
        self._thread = threading.Thread(target=self._run, name=f"drift-{camera_id}", daemon=True)

    def _load(self) -> tuple[ViewReference, np.ndarray]:
        """The reference and its image, grey at the comparison scale; UserError naming the file."""
        self._mtime = _mtime(self.path)
        ref = load_view_reference(self.path)
        try:
            image = read_image(str(ref.image))
        except ImageError as exc:
            raise UserError(str(exc), source=str(ref.image)) from None
        if image.shape[1] != ref.width or image.shape[0] != ref.height:
            raise UserError(f"the image is {image.shape[1]}x{image.shape[0]} px, the file says {ref.width}x"
                            f"{ref.height}", source=str(self.path), field="image")
        return ref, grey_scaled(image, compare_scale(ref.width))

    def start(self) -> "DriftDetector":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def offer(self, image: np.ndarray) -> None:
        """The frame loop's call: keeps a small grey copy every `sample_every` s, else returns at once."""
        now = time.monotonic()
        if now - self._sampled_at < self.sample_every:
            return
        self._sampled_at = now
        if image.shape[1] != self.ref.width or image.shape[0] != self.ref.height:
            if not self._size_said:  # another resolution than the reference's: nothing to compare
                self._size_said = True
                log.warning("camera %s: its frames are %dx%d px, its view reference %s is %dx%d: the bump watch is "
                            "off (take the reference at this resolution)", self.camera_id, image.shape[1],
                            image.shape[0], self.path, self.ref.width, self.ref.height)
            return
        small = grey_scaled(image, compare_scale(self.ref.width))
        with self._lock:
            self._samples.append(small)

    def turn(self) -> Turn | None:
        """The latest estimate (None until the first, or while the images do not overlap)."""
        return self._turn

    def _run(self) -> None:
        while not self._stop.wait(self.estimate_every):
            try:
                self._reload_if_changed()
                self.estimate()
            except Exception as exc:  # noqa: BLE001 - the watch must not stop the camera
                if str(exc) != self._failed:  # once per cause, not once a second
                    self._failed = str(exc)
                    log.warning("camera %s: view check failed: %s: %s", self.camera_id, type(exc).__name__, exc)

    def _reload_if_changed(self) -> None:
        if _mtime(self.path) == self._mtime:
            return
        try:
            self.ref, self._ref_image = self._load()
        except UserError as exc:
            log.warning("camera %s: the view reference changed but cannot be read: %s", self.camera_id, exc)
            return
        log.info("camera %s: view reference %s read again", self.camera_id, self.path)
        with self._lock:
            self._samples.clear()  # they may be of the old reference's size
        self._turn, self._moved = None, False

    def estimate(self) -> Turn | None:
        """Compare the median of the samples with the reference now (the thread does it every second)."""
        with self._lock:
            if len(self._samples) < self._samples.maxlen:  # type: ignore[operator]
                return self._turn
            frames = list(self._samples)
        background = median_background(frames)
        turn = estimate_turn(self._ref_image, background, self.ref)
        self.estimates += 1
        self._turn = turn
        if turn is not None:
            moved = is_moved(turn.pan_deg, turn.tilt_deg, self._moved)
            if moved != self._moved:
                self._moved = moved
                if moved:
                    log.warning("camera %s: %s since its view reference %s: the head will not use it until it is "
                                "re-posed (calibrate repose %s SESSION)", self.camera_id,
                                turn_words(turn.pan_deg, turn.tilt_deg), self.path, self.camera_id)
                else:
                    log.info("camera %s: back at its reference view", self.camera_id)
        return turn


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return -1.0
