"""The dataset format's records and constants: what `load_dataset` returns and `write_dataset`
writes (docs/recordings.md, "Datasets").

A dataset is a session without video: per annotated frame, where each person really stood (the
ground truth, scene units) and, per camera, the box each person makes in the image (pixels). The
boxes are detections: annotated by hand (WILDTRACK) or by a detector; `clusterhead score` reads
their centres as the cameras' measurements and `calibrate noise` fits the noise model from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from camnet.errors import UserError
from camnet.scene import Scene

FORMAT_VERSION = 1
DATASET_FILE = "dataset.toml"
PEOPLE_FILE = "people.csv"
BOXES_FILE = "boxes.csv"
PEOPLE_HEADER = ("frame", "person", "x", "y")
BOXES_HEADER = ("frame", "person", "camera", "xmin", "ymin", "xmax", "ymax")
MAX_FRAME_NUMBER = 2**53  # frame numbers are read through floats by numpy: keep them exact


class DatasetError(UserError):
    """A dataset that cannot be used: names the file, the key (or line) and the reason, in one line."""


@dataclass(frozen=True)
class DatasetCamera:
    """One camera of a dataset: its id and image size (pixels), the frame its boxes are drawn in."""

    camera_id: str
    width: int
    height: int


@dataclass(frozen=True)
class Dataset:
    """Annotated frames: people with their ground-truth floor positions and boxes per camera.

    One row per person-frame (`n_rows` = N), sorted by frame then person id, so a frame's people
    are the contiguous rows `rows_of(i)`. Arrays, aligned by row:
    `row_frame` (N,) index into `frames`; `person` (N,) person id (int, stable across frames);
    `positions` (N, 2) floor position, scene units; `boxes` (N, C, 4) xmin, ymin, xmax, ymax in
    pixels of camera c's image, NaN where camera c has no box of that person (not in its image,
    or not detected). Boxes may reach past the image border; each overlaps the image.
    """

    units: str  # the positions' length unit (the scene's, when there is one)
    cameras: tuple[DatasetCamera, ...]
    frames: np.ndarray  # (F,) int64 frame numbers, strictly increasing
    row_frame: np.ndarray  # (N,) int64, index into frames
    person: np.ndarray  # (N,) int64
    positions: np.ndarray  # (N, 2) float
    boxes: np.ndarray  # (N, C, 4) float, NaN = no box
    scene: Scene | None = None
    scene_file: str | None = None  # the scene's file name in the folder ("scene.toml"), if any
    fps: float | None = None  # frame numbers per second (frame n was taken at n / fps s), when known
    meta: Mapping[str, Any] = field(default_factory=dict)  # free-form: source, licence, recipe
    path: Path | None = None  # the folder it was read from

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(c.camera_id for c in self.cameras)

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def n_rows(self) -> int:
        """Person-frames: one per annotated person per frame."""
        return len(self.person)

    def camera_index(self, camera_id: str) -> int:
        ids = self.camera_ids
        if camera_id not in ids:
            raise DatasetError(f"no camera {camera_id!r} in the dataset (has {', '.join(ids)})",
                               source=str(self.path / DATASET_FILE) if self.path else None, field="cameras")
        return ids.index(camera_id)

    def rows_of(self, frame_index: int) -> slice:
        """The rows (person-frames) of frame `frame_index` (an index into `frames`)."""
        lo, hi = np.searchsorted(self.row_frame, [frame_index, frame_index + 1])
        return slice(int(lo), int(hi))

    @property
    def seen(self) -> np.ndarray:
        """(N, C) bool: camera c has a box of that person-frame."""
        return ~np.isnan(self.boxes[..., 0])

    def centres(self) -> np.ndarray:
        """(N, C, 2) box centre (column, row), pixels; NaN where there is no box."""
        b = self.boxes
        return np.stack([(b[..., 0] + b[..., 2]) / 2.0, (b[..., 1] + b[..., 3]) / 2.0], axis=-1)

    def bottoms(self) -> np.ndarray:
        """(N, C, 2) box bottom centre (column, ymax), pixels: where the feet are; NaN where no box."""
        b = self.boxes
        return np.stack([(b[..., 0] + b[..., 2]) / 2.0, b[..., 3]], axis=-1)


def check_dataset(d: Dataset, source: str = "<dataset>") -> None:
    """The laws every dataset keeps (the reader checks them line by line; the writer calls this)."""
    def fail(key: str, reason: str) -> DatasetError:
        return DatasetError(reason, source=source, field=key)

    n, c = len(d.person), len(d.cameras)
    if not d.cameras:
        raise fail("cameras", "a dataset needs at least one camera")
    ids = d.camera_ids
    if len(set(ids)) != len(ids):
        raise fail("cameras", f"duplicate camera ids in {list(ids)}")
    frames = np.asarray(d.frames)
    if frames.ndim != 1 or (len(frames) > 1 and np.any(np.diff(frames) <= 0)):
        raise fail("frames", "must be strictly increasing frame numbers")
    if d.row_frame.shape != (n,) or d.positions.shape != (n, 2) or d.boxes.shape != (n, c, 4):
        raise fail("people", f"arrays disagree: {n} rows, positions {d.positions.shape}, boxes {d.boxes.shape} "
                             f"for {c} cameras")
    if n and (d.row_frame.min() < 0 or d.row_frame.max() >= len(frames)):
        raise fail("people", "a row's frame index is outside the frames")
    if n > 1:
        key = d.row_frame * (2**31) + d.person
        if np.any(np.diff(key) <= 0):
            raise fail("people", "rows must be sorted by frame then person, each person once per frame")
    if not np.isfinite(d.positions).all():
        raise fail("people", "a position is not finite")
    _check_boxes(d, fail)


def _check_boxes(d: Dataset, fail) -> None:
    has = ~np.isnan(d.boxes[..., 0])
    if not np.array_equal(has[..., None].repeat(4, -1), ~np.isnan(d.boxes)):
        raise fail("boxes", "a box has some coordinates NaN and others not")
    for ci, cam in enumerate(d.cameras):
        b = d.boxes[has[:, ci], ci]
        if len(b) and not _boxes_ok(b, cam.width, cam.height):
            raise fail("boxes", f"camera {cam.camera_id!r}: a box is empty, not finite or outside the "
                                f"{cam.width}x{cam.height} image")


def _boxes_ok(b: np.ndarray, width: int, height: int) -> bool:
    return bool(np.isfinite(b).all() and (b[:, 0] < b[:, 2]).all() and (b[:, 1] < b[:, 3]).all()
                and (b[:, 2] >= 0).all() and (b[:, 0] <= width).all() and (b[:, 3] >= 0).all()
                and (b[:, 1] <= height).all())
