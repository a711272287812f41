"""Shared test set-up: the two tiers (tests/support/tiers.py says which test is in which; the guard of
tests/support/isolation.py holds the fast one to its promise) and the public test data beside the
repo. (Rerun analytics are switched off by `make`, which runs `rerun analytics disable` before the tests.)"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import matplotlib.font_manager  # noqa: F401  (its first import runs fc-list for the font list: here, unguarded)
import pytest

from clusterhead.blas import limit_blas_threads
from tests.support.isolation import GUARD, MARK
from tests.support.tiers import OVER_S, SLOW_MARK, TIMINGS, classify

limit_blas_threads()  # as the head's entry points do: the metric's small matrices on one BLAS thread


REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """`../shared/data` (public recordings and calibration images); skips when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"public test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects: the marks must be on by then
def pytest_collection_modifyitems(items):
    classify(items)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Every test outside the `process` tier runs (set-up, call, tear-down) under the guard."""
    if item.get_closest_marker(MARK) is not None:
        return (yield)
    with GUARD.armed():
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A trip the code under test swallowed (an `except Exception` around a subprocess) still fails the test."""
    report = yield
    tripped = GUARD.tripped()
    if tripped and report.passed:
        report.outcome = "failed"
        report.longrepr = "\n".join(tripped)
    return report


def pytest_runtest_logreport(report):
    TIMINGS.add(report)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """In the fast tier, name the tests that take too long for it."""
    if f"not {SLOW_MARK}" not in (config.option.markexpr or ""):
        return
    over = TIMINGS.over()
    if over:
        terminalreporter.write_sep("-", f"fast-tier tests over {OVER_S} s: mark them @pytest.mark.{SLOW_MARK} or make them faster")
        for seconds, nodeid in over:
            terminalreporter.write_line(f"{seconds:6.2f} s  {nodeid}")


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


def pytest_unconfigure(config):
    """Exit as soon as pytest has reported. zenoh's callback threads are not daemons, so one session
    a test forgot to close (seen once, in a combination of e2e files) kept the interpreter waiting
    at shutdown forever; CI must end with pytest's own status instead."""
    if _EXIT_STATUS and not hasattr(config, "workerinput"):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
