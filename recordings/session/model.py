"""The recording format's records and constants: what `load_session` returns and `SessionWriter`
writes (docs/recordings.md). Lengths are scene units, times seconds, sizes pixels."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from camnet.errors import UserError
from camnet.scene import Scene

FORMAT_VERSION = 1
SESSION_FILE = "session.toml"
KINDS = ("tracking", "placements", "calibration")
STATUSES = ("complete", "recording", "repaired")
"""complete: closed normally; recording: stopped hard, the last checkpoint stands; repaired: stopped
hard, then `python -m recordings.session --repair` committed the frames written after that checkpoint."""

# The documented ranges of session.toml's numbers (docs/recordings.md): what a physical camera can do.
MAX_FPS = 1000.0  # frames/s: above the fastest machine-vision cameras at full frame
MAX_FRAMES = 10_000_000  # frames per camera: 2.8 h at 1000 fps, 3.9 days at 30 fps (an AVI ends at 2 GiB long before)
MAX_TIME_ORIGIN = 4_102_444_800.0  # Unix seconds of 2100-01-01: a time origin is a date, not a counter
MAX_MARKER_M = 10.0  # metres: a marker's height or diameter larger than a room is a unit mix-up


class SessionError(UserError):
    """A session that cannot be used: names the file, the key and the reason, in one line."""


@dataclass(frozen=True)
class CameraRecording:
    """One camera of a session: its video, frame count and capture times."""

    camera_id: str
    video: Path  # absolute path of the camera's video
    n_frames: int
    timestamps: np.ndarray  # (n_frames,) capture times, seconds from the session's time origin, increasing
    background: Path | None = None  # an image of the empty scene, if recorded
    width: int = 0  # pixels
    height: int = 0


@dataclass(frozen=True)
class Person:
    """A walking person rendered into a synthetic session: a vertical cylinder (scene units)."""

    positions: np.ndarray  # (F, 2) floor position per frame, NaN while outside the room
    diameter: float
    height: float


@dataclass(frozen=True)
class GroundTruth:
    """Where the target really was, per frame (frame indices are common to all cameras)."""

    positions: np.ndarray  # (F, 2) target floor position, scene units, NaN where unknown / absent
    placement: np.ndarray  # (F,) int, index into `placements`, -1 = none (background, between placements)
    placements: np.ndarray  # (P, 2) the placements' floor positions (empty (0, 2) for a free trajectory)
    marker_height: float | None = None  # centre of the marker above the floor, scene units
    marker_diameter: float | None = None  # scene units
    noise_sigma_o: float | None = None  # synthetic measurement noise injected per camera (paper's model)
    noise_zeta: float | None = None
    offsets: np.ndarray | None = None  # (F, C) injected lateral offset along a_i per camera, scene units
    people: tuple[Person, ...] = ()
    real_static_occluders: tuple[int, ...] = ()  # scene static occluders physically in the footage

    @property
    def n_frames(self) -> int:
        return len(self.placement)

    @staticmethod
    def from_placements(placements: np.ndarray, frame_placement: np.ndarray, **extra: Any) -> "GroundTruth":
        """Ground truth of a placements/calibration session: positions follow the placement index."""
        placements = np.asarray(placements, float).reshape(-1, 2)
        placement = np.asarray(frame_placement, np.int64)
        positions = np.full((len(placement), 2), np.nan)
        on = placement >= 0
        positions[on] = placements[placement[on]]
        return GroundTruth(positions, placement, placements, **extra)


@dataclass(frozen=True)
class Session:
    """A validated session folder (`load_session`)."""

    path: Path  # the session folder
    format_version: int
    scene: Scene | None
    fps: float  # nominal frame rate
    cameras: tuple[CameraRecording, ...]
    ground_truth: GroundTruth | None
    kind: str  # one of KINDS
    status: str = "complete"  # one of STATUSES; "recording"/"repaired": files may hold more than the committed frames
    end_reason: str | None = None
    time_origin: float | None = None  # Unix time of timestamp 0, when recorded live
    meta: Mapping[str, Any] = field(default_factory=dict)
    repair: Mapping[str, Any] = field(default_factory=dict)  # [repair]: previous_status, recovered_frames, time

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(c.camera_id for c in self.cameras)

    def camera(self, camera_id: str) -> CameraRecording:
        for c in self.cameras:
            if c.camera_id == camera_id:
                return c
        raise SessionError(f"no camera {camera_id!r} in the session (has {', '.join(self.camera_ids)})",
                           source=str(self.path / SESSION_FILE), field="cameras")

    @property
    def n_frames(self) -> int:
        """Frames per camera when every camera has the same count (always true with ground truth)."""
        counts = {c.n_frames for c in self.cameras}
        if len(counts) != 1:
            raise SessionError("cameras have different frame counts", source=str(self.path / SESSION_FILE),
                               field="cameras")
        return counts.pop()
