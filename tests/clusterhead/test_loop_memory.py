"""The live loop holds no more memory after thousands of ticks than after hundreds: what a head
running for weeks needs (the soak measures the process, benchmarks/bench_soak.py; this measures
the Python objects the loop keeps, with tracemalloc, on the fake clock of test_loop_driver)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest


from .test_loop_driver import Cameras, drive, scene  # noqa: F401 - the fixture

REPO = Path(__file__).resolve().parents[2]
TICKS = 1000
MAX_GROWTH = 64 * 1024  # bytes over TICKS ticks (100 000 kept tick records grew it 1.5 KB a tick)


class Dropped(list):
    """A list that keeps nothing (the fake link's record of what it was asked and sent)."""

    def append(self, item) -> None:
        pass


IN_FRESH_PROCESS = "CAMNET_LOOP_MEMORY_TEST"


@pytest.mark.process
def test_a_thousand_more_ticks_keep_no_more_memory():
    """Measured in a fresh interpreter, as a head's process is: a whole test session leaves
    caches, loggers and imported state behind that are not the loop's (in the full suite an
    earlier test's state grew the traced memory where a lone run and a real head do not)."""
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        f"{__file__}::test_the_loops_memory_here"], cwd=REPO, capture_output=True, text=True,
                       timeout=300, env={**os.environ, IN_FRESH_PROCESS: "1"})
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout[-4000:] + r.stderr[-2000:]


@pytest.mark.skipif(os.environ.get(IN_FRESH_PROCESS) != "1",
                    reason="run in a fresh interpreter by test_a_thousand_more_ticks_keep_no_more_memory")
def test_the_loops_memory_here(monkeypatch, scene):  # noqa: F811 - the fixture
    for name in ("unavailable", "clock_table"):  # the health line's questions (every 10 s of the fake clock)
        monkeypatch.setattr(Cameras, name, lambda self: {}, raising=False)
    for name in ("clusterhead", "camnet"):
        # pytest keeps every record it captures until the test ends: an INFO line per tick, let
        # through by a level an earlier test left on these loggers, would look like the loop's
        # memory. Warnings still pass (a warning every tick is a fault of its own).
        monkeypatch.setattr(logging.getLogger(name), "level", logging.WARNING)
    ours = [tracemalloc.Filter(True, f"{REPO}/{pkg}/*") for pkg in ("clusterhead", "camnet")]
    tracemalloc.start()  # from the first tick: what the loop keeps is traced whenever it was made
    try:
        cams, loop = drive(monkeypatch, scene, 0.002, ticks=300)  # warm: the record ring full, the caches made
        cams.asks, cams.published = Dropped(), Dropped()
        for _ in range(100):
            loop.step()
        before = tracemalloc.take_snapshot().filter_traces(ours)
        for _ in range(TICKS):
            loop.step()
        after = tracemalloc.take_snapshot().filter_traces(ours)
    finally:
        tracemalloc.stop()
    diff = after.compare_to(before, "lineno")
    growth = sum(d.size_diff for d in diff)
    assert loop.policy.tick >= 300 + 100 + TICKS - 5
    assert growth <= MAX_GROWTH, "\n".join(str(d) for d in diff[:8])
