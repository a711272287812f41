"""Scan-line extraction (paper section 2, Fig. 2): background subtraction, vertical sums,
threshold, runs; the target told apart from occluders by its colour.

Pure numpy/OpenCV over arrays, no I/O. Everything works on a row-subsampled view of the
frame (every ``row_step``-th row of the region of interest): the scan-line only needs
column counts, and keeping 1 row in 4 cuts the cost four-fold while keeping full column
resolution, so the centre stays sub-pixel.

Columns are full-resolution image columns with pixel centres at integers (column 0 spans
[-0.5, 0.5)); runs are ``(start, end)`` with ``end`` exclusive, in the same units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from camnet.fields import number_problem, shown


@dataclass(frozen=True)
class ScanlineConfig:
    """Scan-line parameters; defaults suit a 640x480 webcam and the green tripod marker.

    Colour bounds are OpenCV HSV (H 0-180, S and V 0-255). If ``target_hsv_low[0] >
    target_hsv_high[0]`` the hue range wraps through 180 (e.g. red: low H 170, high H 10).
    """

    # Region and sampling
    row_step: int = 4  # use every row_step-th row (1 = all rows)
    roi_rows: tuple[int, int] | None = None  # (top, bottom) rows to scan, bottom exclusive; None = all
    # Background subtraction
    diff_threshold: int = 30  # a pixel is foreground when any channel differs from background by > this (0-255)
    learn_frames: int = 10  # frames averaged into the initial background
    update_rate: float = 0.04  # background blend factor per update, outside the foreground (0 = frozen)
    update_every: int = 8  # frames between background updates (time constant 8/0.04 = 200 frames, ~7 s at 30 fps)
    # Occluder runs (foreground)
    occluder_min_fraction: float = 0.10  # a column is occupied when >= this fraction of scanned rows is foreground
    # Target (appearance)
    target_hsv_low: tuple[int, int, int] = (45, 100, 60)
    target_hsv_high: tuple[int, int, int] = (75, 255, 255)
    target_min_rows: int = 1  # a column belongs to the target when >= this many scanned rows match the colour
    target_min_pixels: int = 4  # fewer matching scanned pixels in the best run = not seen
    subpixel: bool = True  # refine the centre from the anti-aliased marker edges (else mask centroid)
    # Runs
    merge_gap_px: int = 2  # runs separated by <= this many empty columns are merged
    min_run_px: int = 2  # shorter runs are noise and dropped

    def __post_init__(self):
        for name, bounds in _RANGES.items():
            v = getattr(self, name)
            reason = number_problem(v, **bounds)
            if reason:
                raise ValueError(f"{name} {reason}, got {shown(v)}")
        if self.roi_rows is not None:
            top, bottom = self.roi_rows
            if not 0 <= top < bottom:
                raise ValueError("roi_rows must be (top, bottom) with 0 <= top < bottom")
            object.__setattr__(self, "roi_rows", (int(top), int(bottom)))
        for name in ("target_hsv_low", "target_hsv_high"):
            v = tuple(int(x) for x in getattr(self, name))
            if len(v) != 3 or not (0 <= v[0] <= 180 and 0 <= v[1] <= 255 and 0 <= v[2] <= 255):
                raise ValueError(f"{name} must be (H 0-180, S 0-255, V 0-255)")
            object.__setattr__(self, name, v)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ScanlineConfig":
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown scan-line parameter(s): {', '.join(sorted(unknown))}")
        kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kwargs)


_INT_RANGES = {  # the documented ranges of the integer parameters (docs/labnode.md)
    "row_step": (1, 1024), "diff_threshold": (0, 255), "learn_frames": (1, 10_000), "update_every": (1, 100_000),
    "target_min_rows": (1, 10_000), "target_min_pixels": (1, 10_000_000), "merge_gap_px": (0, 100_000),
    "min_run_px": (1, 100_000),
}
_RANGES: dict[str, dict] = {  # camnet.fields.number_problem's bounds of every numeric parameter
    **{name: {"integer": True, "minimum": low, "maximum": high} for name, (low, high) in _INT_RANGES.items()},
    "update_rate": {"minimum": 0.0, "maximum": 1.0},  # 0 = a frozen background
    "occluder_min_fraction": {"above": 0.0, "maximum": 1.0},
}

Run = tuple[float, float]
FootRun = tuple[float, float, "float | None"]  # (start, end, bottom_row px or None: unknown)


@dataclass(frozen=True)
class ScanResult:
    """One frame's scan-line outcome; ``center_col`` is None exactly when ``seen`` is False."""

    frame_index: int
    timestamp: float  # s, capture time
    seen: bool
    center_col: float | None  # px, sub-pixel, full-resolution columns
    width_px: float  # px, target run width (0 when not seen)
    occluder_runs: tuple[Run, ...]
    image_width: int
    background_ready: bool  # False while the initial background is being learned (no occluders yet)
    target_pixels: int = 0  # matching scanned pixels in the target run (a confidence hint)
    center_row: float | None = None  # px, full-resolution image row of the target run's centre (None: not seen)
    runs: tuple[FootRun, ...] | None = None  # every foreground run (the target's too), bottom row; None: learning


# --------------------------------------------------------------------------- pure stages


def sample_rows(image: np.ndarray, config: ScanlineConfig) -> np.ndarray:
    """The scanned rows as a (strided) view: ROI, every ``row_step``-th row."""
    top, bottom = config.roi_rows if config.roi_rows is not None else (0, image.shape[0])
    return image[top:min(bottom, image.shape[0]):config.row_step]


def foreground_mask(rows_bgr: np.ndarray, background_bgr: np.ndarray, diff_threshold: int) -> np.ndarray:
    """uint8 mask (255 = foreground) where any channel differs from the background by > threshold.

    Per-channel threshold to 0/255, then BGR->gray: with 0/255 inputs the gray value is
    non-zero exactly when some channel is (weights 29, 150, 76 after rounding), a fast OR."""
    diff = cv2.absdiff(rows_bgr, background_bgr)
    h, w = diff.shape[:2]
    per_channel = cv2.threshold(diff.reshape(h, w * 3), diff_threshold, 255, cv2.THRESH_BINARY)[1]
    any_channel = cv2.cvtColor(per_channel.reshape(h, w, 3), cv2.COLOR_BGR2GRAY)
    return cv2.threshold(any_channel, 0, 255, cv2.THRESH_BINARY)[1]


def target_mask(rows_bgr: np.ndarray, config: ScanlineConfig) -> np.ndarray:
    """uint8 mask (255 = target colour) from the HSV range, hue wrapping when low H > high H."""
    hsv = cv2.cvtColor(rows_bgr, cv2.COLOR_BGR2HSV)
    lo, hi = config.target_hsv_low, config.target_hsv_high
    if lo[0] <= hi[0]:
        return cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8))  # arrays: faster than tuples
    upper = cv2.inRange(hsv, np.array(lo, np.uint8), np.array((180, hi[1], hi[2]), np.uint8))
    return cv2.bitwise_or(upper, cv2.inRange(hsv, np.array((0, lo[1], lo[2]), np.uint8), np.array(hi, np.uint8)))


def column_sums(mask: np.ndarray) -> np.ndarray:
    """Vertical count of set pixels of a 0/255 mask: the scan-line before thresholding, int32 (W,)."""
    return cv2.reduce(mask, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() // 255


def _run_bounds(on: np.ndarray, merge_gap: int, min_width: int) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) arrays of the runs of True (vectorised; see :func:`find_runs`)."""
    padded = np.zeros(on.size + 2, np.int8)
    padded[1:-1] = on
    edges = np.flatnonzero(np.diff(padded))  # alternating run starts and ends
    starts, ends = edges[0::2], edges[1::2]
    if merge_gap > 0 and starts.size > 1:
        split = (starts[1:] - ends[:-1]) > merge_gap  # gaps wider than merge_gap separate runs
        starts = starts[np.concatenate(([True], split))]
        ends = ends[np.concatenate((split, [True]))]
    if min_width > 1:
        wide = (ends - starts) >= min_width
        starts, ends = starts[wide], ends[wide]
    return starts, ends


def find_runs(on: np.ndarray, merge_gap: int = 0, min_width: int = 1) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1-D boolean array as (start, end) index pairs, end exclusive;
    runs separated by <= ``merge_gap`` False entries are merged, runs shorter than ``min_width`` dropped."""
    starts, ends = _run_bounds(np.asarray(on, dtype=bool), merge_gap, min_width)
    return list(zip(starts.tolist(), ends.tolist()))


def locate_target(target_cols: np.ndarray, config: ScanlineConfig) -> tuple[int, int, int] | None:
    """(start, end, pixels) of the strongest target-colour run (most matching scanned pixels),
    or None when it has fewer than ``target_min_pixels``."""
    starts, ends = _run_bounds(target_cols >= config.target_min_rows, config.merge_gap_px, 1)
    if starts.size == 0:
        return None
    csum = np.concatenate(([0], np.cumsum(target_cols, dtype=np.int64)))
    sums = csum[ends] - csum[starts]  # matching pixels per run
    k = int(np.argmax(sums))
    pixels = int(sums[k])
    if pixels < config.target_min_pixels:
        return None
    return int(starts[k]), int(ends[k]), pixels


def binary_centroid(target_cols: np.ndarray, start: int, end: int) -> float:
    """Count-weighted centroid of the run's columns (sub-pixel, but steps with the mask edges)."""
    weights = target_cols[start:end].astype(np.float64)
    return float(np.dot(np.arange(start, end, dtype=np.float64), weights) / weights.sum())


def target_row(tmask: np.ndarray, start: int, end: int, config: ScanlineConfig) -> float:
    """Full-resolution image row of the target's centre: the count-weighted mean of the scanned rows
    matching the colour within the run's columns (scanned row i is image row top + i·row_step, so
    the row is exact to about half a ``row_step``). A tilted camera's column means a different
    floor bearing at each row: the head needs it (docs/protocol.md, ``center_row``)."""
    counts = cv2.reduce(tmask[:, start:end], 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().astype(np.float64)
    top = config.roi_rows[0] if config.roi_rows is not None else 0
    i = float(np.dot(np.arange(counts.size, dtype=np.float64), counts) / counts.sum())
    return float(top + config.row_step * i)


def refine_center(rows_bgr: np.ndarray, tmask: np.ndarray, start: int, end: int, pad: int = 2,
                  background_rows: np.ndarray | None = None) -> float | None:
    """Sub-pixel centre from the colour itself: each pixel near the run gets its fractional
    target coverage alpha = ((p - b) . (t - b)) / |t - b|^2 (clipped to [0, 1]), where t is the
    mean target colour and b the background: the background model's pixel when given and
    distinct from the target there (the target was not learned into it), else the pixels just
    left and right of the run, interpolated per row. Anti-aliased edges then move the centre smoothly instead of in
    whole-pixel steps. None when there is no usable contrast (falls back to the binary centroid)."""
    h, w = tmask.shape
    a, b = max(0, start - pad), min(w, end + pad)
    left, right = a - 1, b  # background reference columns
    if left < 0 or right >= w:
        return None
    hit_rows = np.flatnonzero(cv2.reduce(tmask[:, start:end], 1, cv2.REDUCE_MAX).ravel())
    if hit_rows.size == 0:
        return None
    rows = slice(int(hit_rows[0]), int(hit_rows[-1]) + 1)  # the marker's rows (compact: a slice, no gather)
    patch = rows_bgr[rows, a:b].astype(np.float32)  # (r, n, 3)
    target = patch[tmask[rows, a:b] > 0].mean(axis=0)  # (3,)
    denom = None
    if background_rows is not None:
        back = background_rows[rows, a:b].astype(np.float32)
        contrast = target[None, None, :] - back
        denom = (contrast * contrast).sum(axis=2)
        if float(denom.min()) < 400.0:  # the target is part of the learned background
            denom = None
    if denom is None:
        bl = rows_bgr[rows, left].astype(np.float32)[:, None, :]
        br = rows_bgr[rows, right].astype(np.float32)[:, None, :]
        f = ((np.arange(a, b, dtype=np.float32) - left) / (right - left))[None, :, None]
        back = bl + (br - bl) * f  # (r, n, 3)
        contrast = target[None, None, :] - back
        denom = (contrast * contrast).sum(axis=2)
        if float(denom.min()) < 400.0:  # background too close to the target colour somewhere
            return None
    alpha = np.clip(((patch - back) * contrast).sum(axis=2) / denom, 0.0, 1.0)
    weights = alpha.sum(axis=0)
    total = float(weights.sum())
    if total <= 0:
        return None
    return float(np.dot(np.arange(a, b, dtype=np.float64), weights) / total)


def foreground_runs(fg_cols: np.ndarray, scanned_rows: int, config: ScanlineConfig) -> list[tuple[int, int]]:
    """Every foreground run: columns with enough foreground rows, grouped (the target's too)."""
    min_count = max(1, int(np.ceil(config.occluder_min_fraction * scanned_rows)))
    starts, ends = _run_bounds(fg_cols >= min_count, config.merge_gap_px, config.min_run_px)
    return list(zip(starts.tolist(), ends.tolist()))


def occluder_runs(fg_cols: np.ndarray, scanned_rows: int, config: ScanlineConfig,
                  target_run: tuple[float, float] | None = None,
                  runs: list[tuple[int, int]] | None = None) -> tuple[Run, ...]:
    """Foreground runs that are not the target (``runs``: :func:`foreground_runs`, when known).

    A run lying within the target's own run (the tripod and marker themselves when they
    were not in the background) is not an occluder."""
    if runs is None:
        runs = foreground_runs(fg_cols, scanned_rows, config)
    out = []
    for s, e in runs:
        if (target_run is not None and s >= target_run[0] - config.merge_gap_px
                and e <= target_run[1] + config.merge_gap_px):
            continue
        out.append((float(s), float(e)))
    return tuple(out)


def reaches_bottom(config: ScanlineConfig, image_height: int) -> bool:
    """Do the scanned rows reach the image's bottom (within one ``row_step``)? Only then is a run's
    lowest foreground row where the person's feet are, not where the scan stops."""
    bottom = image_height if config.roi_rows is None else min(config.roi_rows[1], image_height)
    top = 0 if config.roi_rows is None else config.roi_rows[0]
    last = top + ((bottom - 1 - top) // config.row_step) * config.row_step  # the last scanned image row
    return bottom >= image_height and last >= image_height - config.row_step


def bottom_rows(fg_mask: np.ndarray, runs: list[tuple[int, int]], config: ScanlineConfig) -> list[float]:
    """Per run, the full-resolution image row of the lowest scanned row in which the run is foreground
    (at least ``occluder_min_fraction`` of its columns, and one): where that person's feet are. It reads
    the foreground mask the scan already made (scanned rows only), not the image."""
    top = config.roi_rows[0] if config.roi_rows is not None else 0
    out = []
    for s, e in runs:
        counts = cv2.reduce(fg_mask[:, s:e], 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() // 255
        need = max(1, int(np.ceil(config.occluder_min_fraction * (e - s))))
        hit = np.flatnonzero(counts >= need)
        last = int(hit[-1]) if hit.size else counts.size - 1
        out.append(float(top + config.row_step * last))
    return out


# --------------------------------------------------------------------------- background


class BackgroundModel:
    """Running-average background of the scanned rows (float32 inside, uint8 for differencing).

    Learned from the first ``learn_frames`` frames (or given as an image), then blended
    slowly (``update_rate``) only where the frame is NOT foreground, so a person standing
    still is not absorbed at once while lighting drift is followed.
    """

    def __init__(self, config: ScanlineConfig, background_bgr: np.ndarray | None = None):
        self.config = config
        self._acc: np.ndarray | None = None
        self._u8: np.ndarray | None = None
        self._learned = 0
        self._since_update = 0
        if background_bgr is not None:
            rows = np.ascontiguousarray(sample_rows(_as_bgr(background_bgr), config))
            self._acc = rows.astype(np.float32)
            self._u8 = rows.copy()
            self._learned = config.learn_frames

    @property
    def ready(self) -> bool:
        return self._learned >= self.config.learn_frames

    @property
    def image(self) -> np.ndarray | None:
        """Current background of the scanned rows (uint8), None before the first frame."""
        return self._u8

    def matches(self, rows: np.ndarray) -> bool:
        return self._u8 is not None and self._u8.shape == rows.shape

    def learn(self, rows: np.ndarray) -> None:
        """Fold one frame into the initial average."""
        if not self.matches(rows):
            self._acc = rows.astype(np.float32)
            self._learned = 1
        else:
            self._learned += 1
            cv2.accumulateWeighted(rows, self._acc, 1.0 / self._learned)
        self._u8 = cv2.convertScaleAbs(self._acc)

    def update(self, rows: np.ndarray, fg_mask: np.ndarray) -> None:
        """Blend the frame into the background outside the foreground, every ``update_every`` frames."""
        cfg = self.config
        self._since_update += 1
        if cfg.update_rate <= 0 or self._since_update < cfg.update_every:
            return
        self._since_update = 0
        outside = cv2.compare(fg_mask, 0, cv2.CMP_EQ)
        cv2.accumulateWeighted(rows, self._acc, cfg.update_rate, mask=outside)
        self._u8 = cv2.convertScaleAbs(self._acc)


def _as_bgr(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"frames must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) BGR, got shape {image.shape}")
    return image


# --------------------------------------------------------------------------- per camera


class CameraProcessor:
    """Stateful scan-line for one camera: owns its background model, one call per frame."""

    def __init__(self, config: ScanlineConfig | None = None, background_bgr: np.ndarray | None = None):
        self.config = config or ScanlineConfig()
        self.background = BackgroundModel(self.config, background_bgr)

    def process(self, image_bgr: np.ndarray, frame_index: int, timestamp: float) -> ScanResult:
        cfg = self.config
        image = _as_bgr(image_bgr)
        rows = sample_rows(image, cfg)
        if rows.shape[0] == 0:
            raise ValueError(f"roi_rows {cfg.roi_rows} select no rows of a {image.shape[0]}-row frame")
        width = image.shape[1]
        bg = self.background
        bg_ok = bg.ready and bg.matches(rows)  # else this frame is (re)learned into the background

        tmask = target_mask(rows, cfg)
        tgt_cols = column_sums(tmask)
        located = locate_target(tgt_cols, cfg)
        target_run = None
        if located is not None:
            start, end, pixels = located
            center = None
            if cfg.subpixel:
                center = refine_center(rows, tmask, start, end, background_rows=bg.image if bg_ok else None)
            if center is None:
                center = binary_centroid(tgt_cols, start, end)
            run_width = float(end - start)
            target_run = (float(start), float(end))

        occluders: tuple[Run, ...] = ()
        runs: tuple[FootRun, ...] | None = None
        if not bg_ok:
            bg.learn(rows)
        else:
            fg = foreground_mask(rows, bg.image, cfg.diff_threshold)
            fg_cols = column_sums(fg)
            found = foreground_runs(fg_cols, rows.shape[0], cfg)
            occluders = occluder_runs(fg_cols, rows.shape[0], cfg, target_run, found)
            if reaches_bottom(cfg, image.shape[0]):
                runs = tuple((float(s), float(e), b) for (s, e), b in zip(found, bottom_rows(fg, found, cfg)))
            else:
                runs = tuple((float(s), float(e), None) for s, e in found)
            bg.update(rows, fg)

        if located is None:
            return ScanResult(frame_index, float(timestamp), False, None, 0.0, occluders, width, bg.ready, 0,
                              runs=runs)
        return ScanResult(frame_index, float(timestamp), True, center, run_width, occluders, width, bg.ready, pixels,
                          target_row(tmask, start, end, cfg), runs)
