"""Shared test set-up: the public test data beside the repo. (Rerun analytics are switched off by
`make`, which runs `rerun analytics disable` before the tests.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from clusterhead.blas import limit_blas_threads

limit_blas_threads()  # as the head's entry points do: the metric's small matrices on one BLAS thread


REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """`../shared/data` (public recordings and calibration images); skips when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"public test data not found at {SHARED_DATA}")
    return SHARED_DATA


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


def pytest_unconfigure(config):
    """Exit as soon as pytest has reported. zenoh's callback threads are not daemons, so one session
    a test forgot to close (seen once, in a combination of e2e files) kept the interpreter waiting
    at shutdown forever; CI must end with pytest's own status instead."""
    if _EXIT_STATUS and not hasattr(config, "workerinput"):
        import os
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
