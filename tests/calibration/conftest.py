"""Shared fixtures: the public test data, scene files to update, synthetic cameras."""

from __future__ import annotations

import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from clusterhead.scene import Camera, Intrinsics

REPO = Path(__file__).parents[2]
DATA = REPO.parent / "shared" / "data"
EXAMPLE_SCENE = REPO / "docs" / "examples" / "paper-fig9.toml"


def data_dir(name: str) -> Path:
    path = DATA / name
    if not path.is_dir():
        pytest.skip(f"test data {path} not present")
    return path


@pytest.fixture
def scene_copy(tmp_path):
    """A copy of the paper-fig9 example scene (16 cameras, inches) with a comment to keep."""
    dst = tmp_path / "scene.toml"
    text = EXAMPLE_SCENE.read_text()
    dst.write_text("# my lab's notes: keep me\n" + text)
    return dst


def lab_intrinsics(width: int = 640, height: int = 480, fov_deg: float = 47.0) -> Intrinsics:
    """A webcam-like lens: principal point off centre, barrel distortion."""
    base = Intrinsics.from_fov(width, height, math.radians(fov_deg))
    return replace(base, cx=base.cx + 0.02 * width, cy=base.cy - 0.01 * height,
                   distortion=(-0.25, 0.08, 0.0005, -0.0003, 0.0))


def fig9_cameras(every: int = 4, tilt_deg: float = 3.0) -> tuple[Camera, ...]:
    from clusterhead.presets import paper_fig9_room

    _, cams = paper_fig9_room()
    intr = lab_intrinsics()
    return tuple(replace(c, intrinsics=intr, tilt=math.radians(tilt_deg)) for c in cams[::every])


def bytes_of(path: Path) -> bytes:
    return Path(path).read_bytes()
