"""A node's clock that moves during a run, not just one that is off: a step (the clock set forward
mid-run) and a drift (a clock running 1000 ppm fast), on a real `labnode run` under libfaketime
(its wall clock only: FAKETIME_DONT_FAKE_MONOTONIC), against a real `clusterhead run`. The head
must say so in one line naming the camera and the size, measure the offset again, and keep the
camera's answers usable (the camera asked again, its frames on the head's clock)."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest

from .conftest import CAMERAS, RATE, node_has

FAKETIME_LIB = Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")
MIN_RATE = 0.6 * RATE  # estimates/s a loaded 2-core machine must still deliver

pytestmark = [
    pytest.mark.skipif(not FAKETIME_LIB.is_file(), reason="libfaketime (Debian package faketime) is not installed"),
    pytest.mark.skipif(not node_has("clock_key"), reason="labnode does not answer the clock exchange yet"),
]


def _faked(**spec: str) -> dict:
    return {"LD_PRELOAD": str(FAKETIME_LIB), "DONT_FAKE_MONOTONIC": "1", **spec}


def _asked_again(lab, camera: str, n: int, timeout: float) -> None:
    from tests.support.wait import wait_until

    t = time.monotonic()
    wait_until(lambda: sum(camera in e.cameras_seen for e in lab.since(t)) >= n, timeout, 0.1,
               lambda: f"{n} estimates seeing {camera}:\n{lab.log()[-3000:]}")


def test_a_node_clock_stepped_forward_mid_run_is_reported_measured_again_and_used(lab):
    """The node's clock reads from a file libfaketime looks at every second: "+0", then "+0.3"."""
    spec = lab.tmp / "faketime"
    spec.write_text("+0\n")
    stepped = CAMERAS[1]
    lab.head("--rate", RATE)
    lab.node(CAMERAS[0])
    lab.node(stepped, env=_faked(FAKETIME_TIMESTAMP_FILE=str(spec), FAKETIME_CACHE_DURATION="1"))
    lab.wait_estimates(20)
    _asked_again(lab, stepped, 5, 30)
    spec.write_text("+0.3\n")  # the clock jumps 300 ms ahead
    line = lab.wait_log(rf"node {stepped}'s clock stepped \+\d+\.\d ms .*", timeout=15)
    size = float(re.search(r"stepped \+(\d+\.\d) ms", line).group(1))
    assert abs(size - 300.0) <= 10.0, line
    assert lab.log().count(f"node {stepped}'s clock stepped") == 1  # said once
    _asked_again(lab, stepped, 10, 30)  # its answers are usable again: on the head's clock
    assert lab.rate(2.0) >= MIN_RATE
    assert lab.stop_head() == 0
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert abs(summary["clock_offsets_ms"][stepped] - 300.0) <= 5.0
    assert abs(summary["clock_offsets_ms"][CAMERAS[0]]) <= 5.0
    assert stepped not in summary["unavailable"]


def test_a_drifting_node_clock_is_reported_with_its_rate_and_followed(lab):
    """1000 ppm fast (1 ms more each second): after half a minute the offset is 30 ms and growing."""
    drifting = CAMERAS[1]
    lab.head("--rate", RATE)
    lab.node(CAMERAS[0])
    lab.node(drifting, env=_faked(FAKETIME="+0 x1.001"))
    line = lab.wait_log(rf"node {drifting}'s clock drifts [+-]\d+ ppm .*", timeout=45)
    ppm = float(re.search(r"drifts ([+-]\d+) ppm", line).group(1))
    assert 800 <= ppm <= 1200, line
    assert not re.search(rf"node {CAMERAS[0]}'s clock drifts", lab.log())  # the true clock is left alone
    _asked_again(lab, drifting, 10, 30)
    assert lab.rate(2.0) >= MIN_RATE
    assert lab.stop_head() == 0
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert 800 <= summary["clock_drift_ppm"][drifting] <= 1200
    assert CAMERAS[0] not in summary["clock_drift_ppm"]
    assert lab.log().count(f"node {drifting}'s clock drifts") == 1
    assert summary["link"]["future"] <= 3 and summary["link"]["stale"] <= 3
