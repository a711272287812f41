"""Fault injection against the live system: real head and node processes on 127.0.0.1.

Every case ends with the state a lab cares about: estimates still flowing at the expected rate
(counted by a real subscriber), the log line a person acts on, nothing left running."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from camnet import protocol as P

from tests.support.processes import children_of, labnode_pids
from tests.support.wait import wait_until

from .conftest import CAMERAS, DEMO, RATE, REPO, node_has

MIN_RATE = 0.6 * RATE  # estimates/s a loaded 2-core machine must still deliver


def start(lab, cameras=CAMERAS, *head_args):
    lab.head("--rate", RATE, *head_args)
    for c in cameras:
        lab.node(c)
    lab.wait_estimates(10)


def test_sigkill_of_an_asked_node_is_noticed_and_estimates_keep_flowing(lab, rng):
    start(lab)
    time.sleep(rng.uniform(0, 1.0))
    victim = lab.estimates[-1][1].cameras_asked[0]
    lab.nodes[victim].kill()
    lab.wait_log(rf"node {victim} lost")
    t = time.monotonic()
    assert lab.rate(2.0) >= MIN_RATE
    assert all(victim not in e.cameras_asked for e in lab.since(t + 0.5))
    assert lab.stop_head() == 0


def test_a_frozen_node_is_dropped_and_taken_back(lab, rng):
    start(lab)
    time.sleep(rng.uniform(0, 1.0))
    victim = lab.estimates[-1][1].cameras_asked[0]
    os.kill(lab.nodes[victim].pid, signal.SIGSTOP)
    lab.wait_log(rf"camera {victim} is unavailable for selection: its node does not answer", timeout=10)
    t = time.monotonic()
    assert lab.rate(1.5) >= MIN_RATE
    assert all(victim not in e.cameras_asked for e in lab.since(t + 0.3))
    os.kill(lab.nodes[victim].pid, signal.SIGCONT)
    lab.wait_log(rf"camera {victim} is available for selection again", timeout=10)
    assert lab.stop_head() == 0
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert any(e["camera"] == victim and e["event"] == "unavailable" for e in summary["node_events"])


def test_sigterm_of_the_head_ends_it_cleanly_with_its_summary(lab, rng):
    start(lab, CAMERAS[:2])
    time.sleep(rng.uniform(0, 1.0))
    assert lab.stop_head() == 0
    assert "ticks; capture->estimate latency" in lab.log()
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert summary["ticks"] > 0 and summary["failure"] is None


def test_two_heads_of_one_room_warn_about_each_other(lab):
    start(lab, CAMERAS[:2])
    second = lab.head("--rate", RATE, name="head2", listen=False)
    lab.wait_log(r"another cluster head serves room", timeout=30)
    lab.wait_log(r"another cluster head serves room", name="head2", timeout=30)
    lab.wait_log(r"that this head did not publish", name="head2", timeout=30)  # the first head's estimates
    assert lab.stop_head(second) == 0
    assert lab.stop_head() == 0


def test_two_nodes_claiming_one_camera_are_named(lab):
    start(lab, CAMERAS[:2])
    lab.node(CAMERAS[0], name="impostor")
    lab.wait_log(rf"2 nodes claim camera {CAMERAS[0]}: ", timeout=30)
    assert lab.rate(1.5) >= MIN_RATE
    assert lab.stop_head() == 0


def test_flapping_and_phantom_tokens_warn_rate_limited_and_are_never_selected(lab, rng):
    start(lab, CAMERAS[:2])
    raw = lab.client.liveliness()
    t = time.monotonic()
    for i in range(80):  # a phantom camera, junk ids, and a scene camera without a node, flapping
        tokens = [raw.declare_token(P.liveliness_key(lab.room, k)) for k in ("phantom", f"junk{i}", "cam12")]
        time.sleep(rng.uniform(0.005, 0.03))
        for tok in tokens:
            tok.undeclare()
    assert lab.rate(1.5) >= MIN_RATE
    asked = {c for e in lab.since(t) for c in e.cameras_asked}
    assert "phantom" not in asked and not any(c.startswith("junk") for c in asked)
    log = lab.log()
    assert 1 <= log.count("node phantom is alive but not in the scene") <= 3
    assert log.count("node cam12 lost") <= 3
    assert lab.stop_head() == 0


def test_an_occluder_priors_feed_keeps_the_estimates_flowing(lab):
    start(lab)
    pub = lab.client.declare_publisher(P.occluders_key(lab.room))
    t = time.monotonic()
    for i in range(30):
        msg = P.OccluderPriors(room=lab.room, timestamp=time.time(), means=((40.0 + i, 60.0), (90.0, 50.0)),
                               covs=(((50.0, 0.0), (0.0, 50.0)), ((80.0, 5.0), (5.0, 60.0))))
        pub.put(msg.to_bytes())
        time.sleep(0.05)
    assert len(lab.since(t)) >= MIN_RATE * 1.5 * 0.8
    assert lab.rate(1.0) >= MIN_RATE
    pub.undeclare()
    assert lab.stop_head() == 0
    assert json.loads((lab.tmp / "head.json").read_text())["failed_ticks"] == 0


FAKETIME_LIB = Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")


@pytest.mark.skipif(not node_has("clock_key"), reason="labnode does not answer the clock exchange yet")
def test_a_node_half_a_second_ahead_is_measured_warned_and_corrected(lab):
    """libfaketime shifts the node's wall clock by +0.5 s (its monotonic clock left alone: the
    `faketime` wrapper forks, so the node would not die with its launcher, and it shifts that too)."""
    assert FAKETIME_LIB.is_file(), "libfaketime (Debian package faketime) is needed"
    skewed = {"LD_PRELOAD": str(FAKETIME_LIB), "FAKETIME": "+0.5s", "DONT_FAKE_MONOTONIC": "1"}
    lab.head("--rate", RATE)
    lab.node(CAMERAS[0])
    lab.node(CAMERAS[1], env=skewed)
    lab.wait_log(rf"node {CAMERAS[1]}'s clock is \+(49\d|50\d)\.\d ms off .*chrony", timeout=20)
    lab.wait_estimates(20)
    t = time.monotonic()
    assert lab.rate(2.0) >= MIN_RATE  # the frame lock keeps both cameras' frames in step
    both = [e for e in lab.since(t) if CAMERAS[1] in e.cameras_asked]
    assert len(both) >= MIN_RATE  # the skewed camera is still asked (its answers are usable)
    assert lab.stop_head() == 0
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert abs(summary["clock_offsets_ms"][CAMERAS[1]] - 500.0) <= 5.0
    assert abs(summary["clock_offsets_ms"][CAMERAS[0]]) <= 5.0
    assert CAMERAS[1] not in summary["unavailable"]
    assert summary["link"]["stale"] == 0
    assert summary["link"]["future"] <= 3  # answers before the first exchange, at most


def _replay(tmp, *extra):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "TMPDIR": str(tmp)}
    return subprocess.Popen([sys.executable, "-m", "clusterhead.cli", "replay", str(DEMO), "--trials", "1", "--k", "2",
                             "--methods", "greedy", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)


def _wait_nodes(proc, n=16, timeout=60.0) -> list[int]:
    def started() -> list[int] | None:
        kids = [k for k in children_of(proc.pid) if k in set(labnode_pids())]
        return kids if len(kids) >= n else None

    return wait_until(started, timeout, 0.1, f"the replay's {n} nodes to start")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_replay_leaves_no_node_and_no_folder(tmp_path, rng, sig):
    from clusterhead.offline.nodes import clean_stale_workdirs

    if not (DEMO / "session.toml").is_file():
        pytest.skip("recordings/demo is not in this checkout")
    proc = _replay(tmp_path)
    try:
        kids = _wait_nodes(proc)
        time.sleep(rng.uniform(0, 1.5))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 10
    while set(kids) & set(labnode_pids()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not set(kids) & set(labnode_pids()), "the replay's nodes outlived it"
    root = tmp_path / f"camnet-replay-{os.getuid()}"
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and err.strip().splitlines()[-1] == "interrupted"
        assert not (root / str(proc.pid)).exists()
    else:
        assert (root / str(proc.pid)).exists()  # SIGKILL: nobody could remove it ...
        assert clean_stale_workdirs(root) == [root / str(proc.pid)]  # ... the next replay does
        assert not (root / str(proc.pid)).exists()


def test_a_head_that_sees_no_node_says_so_with_its_endpoint(lab):
    lab.head("--rate", RATE)
    line = lab.wait_log(r"no node has been seen for \d+ s in room .*", timeout=20)
    assert lab.endpoint in line
    assert lab.stop_head() == 0


@pytest.mark.skipif(not node_has("blind"), reason="labnode does not report blind cameras yet")
def test_a_camera_its_node_reports_blind_is_not_kept(lab):
    """A lens cap: the node's video is black, the node says so (Measurement.blind), the head drops it."""
    import cv2
    import numpy as np

    from clusterhead.offline.nodes import node_toml

    black = lab.tmp / "black.avi"
    w = cv2.VideoWriter(str(black), cv2.VideoWriter_fourcc(*"MJPG"), RATE, (320, 240))
    for _ in range(30):
        w.write(np.zeros((240, 320, 3), np.uint8))
    w.release()
    lab.head("--rate", RATE)
    lab.node(CAMERAS[0])
    capped = CAMERAS[1]
    lab.node(capped)
    lab.wait_estimates(5, seen=False)
    cfg = lab.tmp / f"node-{capped}.toml"  # restart it with the lens cap on
    lab.nodes[capped].terminate()
    lab.nodes[capped].wait(10)
    cfg.write_text(node_toml(lab.room, capped, black, None, lab.endpoint, RATE, 64))
    lab.node(capped, name=f"{capped}-capped", config=cfg)
    lab.wait_log(rf"camera {capped} is unavailable for selection: its node reports the camera cannot see", timeout=20)
    t = time.monotonic()
    assert lab.rate(1.5) >= MIN_RATE
    assert all(capped not in e.cameras_asked for e in lab.since(t + 0.3))
    assert lab.stop_head() == 0
