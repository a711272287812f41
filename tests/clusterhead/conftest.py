"""Shared by the cluster head's tests: `dataset`, the three real WILDTRACK frames of
tests/data/wildtrack made a dataset once per module, and `run_track`, `clusterhead track` run on
one as a process (the track command's and its view's tests)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from calibration.cli import main as calibrate

DATA = Path(__file__).resolve().parents[1] / "data" / "wildtrack"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wildtrack") / "three"
    assert calibrate(["dataset", "wildtrack", str(DATA), "-o", str(out)]) == 0
    return out


def run_track(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "clusterhead.cli", "track", *args], capture_output=True, text=True,
                          timeout=300)
