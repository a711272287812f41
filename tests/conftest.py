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
