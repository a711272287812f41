"""What calibration works on: per camera, the target's known floor position and the measured column."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraMeasurements:
    """One camera's scan-line results over the frames with a known target position.

    Arrays are aligned, one entry per frame: `points` (M, 2) the target's ground-truth floor
    position (scene units), `columns` (M,) the measured centre column (pixels, NaN where not
    seen), `seen` (M,), and `groups` (M,) the placement index (frames of one placement share
    their noise, so the confidence intervals resample placements, not frames).
    """

    camera_id: str
    frames: np.ndarray
    points: np.ndarray
    columns: np.ndarray
    seen: np.ndarray
    groups: np.ndarray

    def __post_init__(self):
        m = len(self.frames)
        for name in ("points", "columns", "seen", "groups"):
            if len(getattr(self, name)) != m:
                raise ValueError(f"{name} has {len(getattr(self, name))} entries, frames {m}")

    @property
    def n_seen(self) -> int:
        return int(np.count_nonzero(self.seen))

    def visible(self) -> "CameraMeasurements":
        """Only the frames where the camera saw the target."""
        s = np.asarray(self.seen, bool)
        return CameraMeasurements(self.camera_id, self.frames[s], self.points[s], self.columns[s], self.seen[s],
                                  self.groups[s])
