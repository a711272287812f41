from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from camnet.presets import paper_fig9_scene
from camnet.scene import SelectionConfig, StaticOccluder

REPO = Path(__file__).resolve().parents[2]


def small_scene(n_cameras: int = 3):
    """The paper's room with a few of its cameras and one real box in the middle."""
    scene = paper_fig9_scene(np.random.default_rng(9))
    cams = tuple(scene.cameras[i] for i in (0, 5, 10, 13)[:n_cameras])
    box = StaticOccluder(np.array([[120.0, 150.0], [150.0, 150.0], [150.0, 165.0], [120.0, 165.0]]), 30.0)
    return replace(scene, cameras=cams, static_occluders=(box,), selection=SelectionConfig(k=1))


def run_py(*args: str, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
                          env=env, **kw)


@pytest.fixture(scope="session")
def rendered(tmp_path_factory):
    """A small synthetic session with a walking person and a real box (rendered once)."""
    from recordings.synth import RenderOptions, placement_plan, prior_placements, render_session

    scene = small_scene(3)
    plan = placement_plan(prior_placements(scene, 4, np.random.default_rng(3), 12.0), 3, 4)
    out = tmp_path_factory.mktemp("synth") / "small"
    return render_session(out, scene, plan, seed=5, people=1, progress=False,
                          opts=RenderOptions(size=(240, 180), supersample=2, noise_sigma_o=0.5, noise_zeta=2e-4))
