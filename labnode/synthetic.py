"""Synthetic camera frames with a known target column, for tests, benchmarks and dry runs.

The scene: a textured, unsaturated background (no greens), the green target marker
(nominal BGR (40, 220, 40)) drawn anti-aliased at a sub-pixel centre on a grey tripod
stick, and optional person-sized occluders (unsaturated blocks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from camnet.conventions import TARGET_BGR  # noqa: F401  (re-exported: tests draw with it)
_SHIFT = 4  # fractional bits for sub-pixel drawing


def background(width: int = 640, height: int = 480, seed: int = 0) -> np.ndarray:
    """A static, unsaturated, lightly textured room: wall, floor, a few grey panels."""
    rng = np.random.default_rng(seed)
    img = np.empty((height, width, 3), np.uint8)
    horizon = int(height * 0.6)
    img[:horizon] = (150, 145, 140)  # wall
    img[horizon:] = (95, 100, 105)  # floor
    for _ in range(6):
        x = int(rng.integers(0, width - 40))
        w = int(rng.integers(20, 80))
        y = int(rng.integers(0, horizon - 60))
        g = int(rng.integers(90, 200))
        cv2.rectangle(img, (x, y), (x + w, y + int(rng.integers(30, 120))), (g, g, g + 5), -1)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Occluder:
    """A person-like block: columns [left, left + width), from ``top`` (row) to the floor."""

    left: float
    width: float
    top: int = 80
    bgr: tuple[int, int, int] = (70, 60, 150)  # reddish-brown clothes: far from green


def render(base: np.ndarray, target_col: float | None, target_row: float = 200.0, radius: float = 7.0,
           occluders: tuple[Occluder, ...] = (), occluders_in_front: bool = True,
           noise_sigma: float = 2.0, seed: int | None = None) -> np.ndarray:
    """One frame: ``base`` + tripod and green marker centred at column ``target_col`` (sub-pixel;
    None = no target) + occluders (drawn in front of the target when ``occluders_in_front``)."""
    img = base.copy()
    h = img.shape[0]

    def draw_occluders():
        for o in occluders:
            x0 = int(round(o.left * (1 << _SHIFT)))
            x1 = int(round((o.left + o.width) * (1 << _SHIFT))) - 1
            pts = np.array([[x0, o.top << _SHIFT], [x1, o.top << _SHIFT], [x1, (h - 1) << _SHIFT],
                            [x0, (h - 1) << _SHIFT]])
            cv2.fillConvexPoly(img, pts, o.bgr, cv2.LINE_AA, _SHIFT)

    if not occluders_in_front:
        draw_occluders()
    if target_col is not None:
        c = int(round(target_col * (1 << _SHIFT)))
        r = int(round(target_row * (1 << _SHIFT)))
        stick = np.array([[c - (2 << _SHIFT), r], [c + (2 << _SHIFT), r], [c + (2 << _SHIFT), (h - 1) << _SHIFT],
                          [c - (2 << _SHIFT), (h - 1) << _SHIFT]])
        cv2.fillConvexPoly(img, stick, (60, 60, 60), cv2.LINE_AA, _SHIFT)
        cv2.circle(img, (c, r), int(round(radius * (1 << _SHIFT))), TARGET_BGR, -1, cv2.LINE_AA, _SHIFT)
    if occluders_in_front:
        draw_occluders()
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        img = np.clip(img + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    return img


def target_path(n_frames: int, width: int = 640, margin: float = 60.0) -> np.ndarray:
    """Target columns of a slow sweep across the image (sub-pixel values)."""
    t = np.arange(n_frames) / max(1, n_frames - 1)
    return margin + (width - 2 * margin) * (0.5 - 0.5 * np.cos(2 * np.pi * t))


def write_video(path: str | Path, n_frames: int = 60, width: int = 640, height: int = 480, fps: float = 30.0,
                empty_frames: int = 10, seed: int = 0, fourcc: str = "MJPG") -> np.ndarray:
    """Write a synthetic recording (empty scene for ``empty_frames``, then the target sweeping and a
    person walking the other way); returns the true target column per frame (NaN = absent)."""
    base = background(width, height, seed)
    path = Path(path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc), fps, (width, height))
    if not writer.isOpened():
        raise RuntimeError(f"cannot write {path} with fourcc {fourcc}")
    cols = np.full(n_frames, np.nan)
    sweep = target_path(max(1, n_frames - empty_frames), width)
    try:
        for i in range(n_frames):
            if i < empty_frames:
                frame = render(base, None, seed=seed + i)
            else:
                k = i - empty_frames
                cols[i] = sweep[k]
                person = Occluder(left=width - 120 - k * (width - 200) / max(1, len(sweep)), width=60)
                frame = render(base, sweep[k], occluders=(person,), occluders_in_front=True, seed=seed + i)
            writer.write(frame)
    finally:
        writer.release()
    return cols
