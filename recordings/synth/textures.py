"""Procedural textures of the room (carpet tiles, painted walls with skirting, doors and posters, a
ceiling), float BGR; no saturated greens, teals or yellows, so only the target has the target's hue."""

from __future__ import annotations

import math

import cv2
import numpy as np


def _noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Smooth value noise in [-1, 1] of `shape`, with about `cells` random values across it."""
    g = rng.uniform(-1, 1, (max(2, cells[0]), max(2, cells[1]))).astype(np.float32)
    return cv2.resize(g, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def floor_texture(rng, span, texel, m) -> np.ndarray:
    h, w = int(math.ceil(span[1] / texel)) + 2, int(math.ceil(span[0] / texel)) + 2
    tile = 0.6 * m / texel  # 60 cm carpet tiles
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    ti = (xx // tile).astype(int), (yy // tile).astype(int)
    tone = rng.uniform(-1, 1, (int(h // tile) + 2, int(w // tile) + 2)).astype(np.float32)[ti[1], ti[0]]
    grain = _noise(rng, (h, w), (h // 24, w // 24)) * 0.4 + _noise(rng, (h, w), (h // 80 + 2, w // 80 + 2))
    seam = ((xx % tile) < 1.0) | ((yy % tile) < 1.0)
    base = np.array([118, 112, 104], np.float32)  # grey-blue carpet (BGR)
    img = base[None, None] * (1 + 0.04 * tone[..., None] + 0.06 * grain[..., None])
    img[seam] *= 0.9
    return np.clip(img, 0, 255).astype(np.float32)


def wall_texture(rng, perimeter, ceiling, texel, m) -> np.ndarray:
    h, w = int(math.ceil(ceiling / texel)) + 2, int(math.ceil(perimeter / texel)) + 2
    yy = np.arange(h, dtype=np.float32)[:, None] * texel  # distance below the ceiling
    z = ceiling - yy
    paint = np.array([178, 192, 203], np.float32)  # warm off-white (BGR)
    img = np.empty((h, w, 3), np.float32)
    img[:] = paint * (1 + 0.02 * _noise(rng, (h, w), (h // 30, w // 30))[..., None]
                      + 0.03 * _noise(rng, (h, w), (h // 80 + 2, w // 80 + 2))[..., None])
    board = (z < 0.10 * m)[:, 0]
    img[board] = np.array([60, 72, 92], np.float32)  # brown skirting
    rail = ((z > 0.90 * m) & (z < 0.93 * m))[:, 0]
    img[rail] *= 0.85
    # red, blue, orange, purple, white, grey, tan, pink: no greens, no teal or yellow, and nothing
    # dark, whose JPEG colour ringing could fall into the target's range (H 45-75, S >= 100, V >= 60)
    palette = [(70, 70, 180), (160, 100, 70), (60, 130, 220), (140, 90, 140), (200, 200, 200), (110, 110, 110),
               (100, 135, 170), (160, 120, 210)]
    x = 0.0
    while True:
        x += rng.uniform(0.6, 1.8) * m
        kind = rng.integers(0, 3)
        width = (0.9 if kind == 0 else rng.uniform(0.4, 1.2)) * m
        if x + width > perimeter - 0.3 * m:
            break
        c0, c1 = int(x / texel), int((x + width) / texel)
        if kind == 0:  # a door
            r0, r1 = int((ceiling - 2.05 * m) / texel), int((ceiling - 0.0) / texel)
            img[r0:r1, c0:c1] = np.array([70, 100, 140], np.float32) * (
                1 + 0.04 * _noise(rng, (r1 - r0, c1 - c0), (3, 20))[..., None])
            img[r0:r1, c0:c0 + 3] *= 0.6
            img[r0:r1, c1 - 3:c1] *= 0.6
        else:  # a poster or board with blocks of colour
            top = rng.uniform(0.4, 0.9) * m
            ph = rng.uniform(0.5, 1.0) * m
            r0, r1 = int(top / texel), int((top + ph) / texel)
            img[r0:r1, c0:c1] = palette[rng.integers(0, len(palette))]
            for _ in range(int(rng.integers(2, 6))):
                a0 = int(rng.integers(r0, max(r0 + 1, r1 - 8)))
                b0 = int(rng.integers(c0, max(c0 + 1, c1 - 8)))
                img[a0:a0 + int(rng.integers(6, 30)), b0:b0 + int(rng.integers(6, 30))] = palette[
                    rng.integers(0, len(palette))]
            img[r0:r0 + 2, c0:c1] = img[r1 - 2:r1, c0:c1] = 85
            img[r0:r1, c0:c0 + 2] = img[r0:r1, c1 - 2:c1] = 85
        x += width
    return np.clip(img, 0, 255).astype(np.float32)


def ceiling_texture(rng, span, texel, m) -> np.ndarray:
    h, w = int(math.ceil(span[1] / texel)) + 2, int(math.ceil(span[0] / texel)) + 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    tile = 0.6 * m / texel
    img = np.empty((h, w, 3), np.float32)
    img[:] = np.array([205, 208, 210], np.float32) * (1 + 0.03 * _noise(rng, (h, w), (h // 40, w // 40)))[..., None]
    img[((xx % (2 * tile)) < 1.5) | ((yy % (2 * tile)) < 1.5)] *= 0.9
    return np.clip(img, 0, 255)
