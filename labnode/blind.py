"""Knowing when a camera cannot see: frames that stay flat or dark (a lens cap, a covered lens, a
dead sensor) for a while make the camera *blind*, and its measurements say so
(`Measurement.blind`), so the head stops choosing it; the first frame with content clears it.

A frame is blank when the scanned rows' intensity has almost no spread (standard deviation under
`FLAT_STD`, on 0-255) or almost no light (mean under `DARK_MEAN`); a camera is blind after
`BLIND_AFTER_S` seconds of blank frames, by their capture times (a single dark frame, a flash or
a light switched off for a moment, is not blindness).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FLAT_STD = 2.0  # grey levels (0-255): a real scene has more texture than sensor noise
DARK_MEAN = 6.0  # grey levels: a capped sensor's black level
BLIND_AFTER_S = 2.0  # s of blank frames before the camera counts as blind


@dataclass(frozen=True)
class Blankness:
    mean: float  # grey level 0-255
    std: float  # grey levels

    @property
    def blank(self) -> bool:
        return self.std < FLAT_STD or self.mean < DARK_MEAN


def blankness(rows_bgr: np.ndarray) -> Blankness:
    """Mean and spread of the scanned rows' intensity (all channels pooled), in grey levels."""
    mean, std = cv2.meanStdDev(rows_bgr.reshape(rows_bgr.shape[0], -1))
    return Blankness(float(mean[0, 0]), float(std[0, 0]))


class BlindDetector:
    """Per camera: `update(rows, t)` with each frame's scanned rows and capture time (s) -> blind?"""

    def __init__(self, after_s: float = BLIND_AFTER_S):
        self.after_s = after_s
        self.blind = False
        self._blank_since: float | None = None
        self.last = Blankness(0.0, 0.0)

    def update(self, rows_bgr: np.ndarray, timestamp: float) -> bool:
        self.last = blankness(rows_bgr)
        if not self.last.blank:
            self._blank_since = None
            self.blind = False
        elif self._blank_since is None or timestamp < self._blank_since:
            self._blank_since = timestamp
        elif timestamp - self._blank_since >= self.after_s:
            self.blind = True
        return self.blind
