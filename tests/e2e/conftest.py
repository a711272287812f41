"""End-to-end fixtures: a recorded session with ground truth, replayed through real node processes."""

import subprocess
from pathlib import Path

import pytest

from tests.support.processes import popen_module, run_module, start_logged

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "recordings" / "demo"


@pytest.fixture(scope="session")
def session_path(tmp_path_factory) -> Path:
    """The bundled demo session; rendered (smaller) from its recipe if a checkout lacks it."""
    if (DEMO / "session.toml").is_file():
        return DEMO
    from recordings.build import demo_recipe, render

    out = tmp_path_factory.mktemp("session") / "demo-small"
    render(demo_recipe(placements=60), out, progress=False)
    return out


def run_cli(*args, timeout=240) -> subprocess.CompletedProcess:
    """`clusterhead ARGS...` to its end."""
    return run_module("clusterhead.cli", *args, timeout=timeout)


def popen_cli(*args) -> subprocess.Popen:
    """`clusterhead ARGS...` started, text pipes."""
    return popen_module("clusterhead.cli", *args)


def static_clip(session, camera_ids, placement: int, out_dir: Path, repeat: int = 45) -> dict:
    """Per camera, a video of one placement's frame repeated (a target standing still), MJPG."""
    import cv2
    import numpy as np

    from recordings.session import iter_frames

    frame = int(np.flatnonzero(session.ground_truth.placement == placement)[0])
    out = {}
    for cid in camera_ids:
        _, _, img = next(iter_frames(session, cid, frame, frame + 1))
        path = out_dir / f"{cid}.avi"
        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), session.fps, (img.shape[1], img.shape[0]))
        for _ in range(repeat):
            w.write(img)
        w.release()
        out[cid] = (path, session.camera(cid).background)
    return out


def start_node(camera_id: str, video: Path, background, room: str, connect: str, workdir: Path,
               fps: float = 15.0) -> subprocess.Popen:
    from clusterhead.offline.nodes import node_toml

    cfg = workdir / f"node-{camera_id}.toml"
    cfg.write_text(node_toml(room, camera_id, video, background, connect, fps, 64))
    return start_logged("labnode", "--log-level", "warning", "run", "--config", cfg,
                        log=workdir / f"node-{camera_id}.log", tied=True)
