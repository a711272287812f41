"""End-to-end fixtures: a recorded session with ground truth, replayed through real node processes."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_cli(*args, timeout=240) -> subprocess.CompletedProcess:
    env = {**os.environ, "RERUN_ANALYTICS": "0", "PYTHONUNBUFFERED": "1"}
    return subprocess.run([sys.executable, "-m", "clusterhead.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=REPO)


def popen_cli(*args) -> subprocess.Popen:
    env = {**os.environ, "RERUN_ANALYTICS": "0", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "clusterhead.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
