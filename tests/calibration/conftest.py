"""Shared fixtures: the public test data, scene files to update, recorded sessions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from camnet.conventions import TARGET_BGR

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


def bytes_of(path: Path) -> bytes:
    return Path(path).read_bytes()


# ---------------------------------------------------------------------------- recorded sessions

MARKER_BGR = TARGET_BGR  # the scan-line's default target colour


def noisy_backgrounds(rng: np.random.Generator, width: int, height: int, n: int = 6) -> list[np.ndarray]:
    """A few grey, noisy views of an empty room (darker floor), cycled through the frames."""
    out = []
    for _ in range(n):
        img = np.clip(rng.normal(120, 6, size=(height, width, 3)), 0, 255).astype(np.uint8)
        img[height // 2:] -= 40
        out.append(img)
    return out


def render_frame(background: np.ndarray, column: float | None, row: float) -> np.ndarray:
    """The background with the green marker (6 px wide, 16 px tall) centred at `column`."""
    img = background.copy()
    width = img.shape[1]
    if column is not None and -3 <= column <= width + 2:
        a = int(round(column - 2.5))
        top = int(round(row - 8))
        img[max(top, 0):max(top + 16, 0), max(a, 0):max(a + 6, 0)] = MARKER_BGR
    return img


def write_session(folder: Path, scene_path: Path, true_cams, placements: np.ndarray, frames_per_placement: int,
                  noise, seed: int = 0, marker_height: float | None = None) -> Path:
    """A calibration session recorded by `true_cams` (their real poses and lenses) with the target
    at `placements`; the lateral error sigma_o^2 + zeta d^2 is drawn per placement and camera."""
    from recordings.session import GroundTruth, SessionWriter

    from calibration.pose import project_image

    rng = np.random.default_rng(seed)
    frame_placement = np.repeat(np.arange(len(placements)), frames_per_placement)
    with SessionWriter(folder, fps=10.0, kind="calibration", scene=scene_path) as w:
        for cam in true_cams:
            w.add_camera(cam.id, cam.intrinsics.width, cam.intrinsics.height)
        for cam in true_cams:
            k = cam.intrinsics
            d = np.linalg.norm(placements - cam.position, axis=1)
            v = rng.normal(size=len(placements)) * np.sqrt(noise.sigma_o ** 2 + noise.zeta * d ** 2)
            cols, rows = project_image(placements + v[:, None] * cam.a, cam.position, cam.theta, k, cam.tilt,
                                       cam.height, marker_height)
            backgrounds = noisy_backgrounds(rng, k.width, k.height)
            for f, p in enumerate(frame_placement):
                col = cols[p] if np.isfinite(cols[p]) else None
                img = render_frame(backgrounds[f % len(backgrounds)], col, rows[p] if col is not None else 0)
                w.write(cam.id, img, 0.1 * (f + 1))
        w.set_ground_truth(GroundTruth.from_placements(placements, frame_placement, marker_height=marker_height))
    return folder
