"""The head on the lab network (issue 12): the replay over mutual TLS gives the same table, and a
peer holding camera A's real certificate cannot make camera B a candidate or forge B's centre."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from camnet import protocol as P
from camnet.keys import Lab, init_lab
from camnet.network import Security, zenoh_config

from tests.support.net import free_port
from tests.support.processes import start_logged
from tests.support.wait import wait_until

from .conftest import REPO, run_cli

NODE_HAS_KEYS = "session_config" in "".join(p.read_text() for p in (REPO / "labnode").rglob("*.py"))
pytestmark = pytest.mark.skipif(not NODE_HAS_KEYS, reason="labnode does not open secured links yet")


@pytest.fixture(scope="module")
def lab_keys(session_path, tmp_path_factory) -> Path:
    from recordings.session import load_session

    session = load_session(session_path, check_videos=False)
    folder = tmp_path_factory.mktemp("keys") / "lab-keys"
    init_lab(folder, Lab(session.scene.room.name, tuple(session.camera_ids), ("viewer",)))
    return folder


# Speed 2, not 3: at 3x (45 fps) sixteen decoding nodes on two cores fall behind their pace and skip
# frames the replay then cannot get (1-2 % of the answers, run after run, on a quiet machine); the
# replay takes as long at 2x (its time goes to starting the nodes and selecting).
SPEED = 2
REPLAY = ("--trials", 4, "--k", "2-4", "--methods", "greedy,closest", "--speed", SPEED, "--seed", 5)
FAKETIME_LIB = Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")


ATTEMPTS = 3  # a live replay on a busy machine may lose an answer to its query timeout


def complete_replay(js: Path, *args, min_answered: float = 1.0) -> tuple[dict, subprocess.CompletedProcess]:
    """A replay in which every query (or `min_answered` of them) was answered (the table is a function
    of the answers, so two complete replays give the same table); retried when the machine dropped one."""
    for _ in range(ATTEMPTS):
        proc = run_cli("replay", *args, "--json", js)
        assert proc.returncode == 0, proc.stderr[-3000:]
        report = json.loads(js.read_text())
        if report["answered_fraction"] >= min_answered:
            return report, proc
    pytest.fail(f"no replay of {ATTEMPTS} answered {min_answered:.0%} of its queries "
                f"(last: {report['answered_fraction']})")


@pytest.fixture(scope="module")
def plain_table(session_path, tmp_path_factory) -> dict:
    return complete_replay(tmp_path_factory.mktemp("plain") / "plain.json", session_path, *REPLAY)[0]


def test_the_replay_over_mutual_tls_gives_the_same_table(session_path, lab_keys, plain_table, tmp_path):
    tls, _ = complete_replay(tmp_path / "tls.json", session_path, *REPLAY, "--keys", lab_keys)
    assert tls["methods"] == plain_table["methods"]


def _wait_until_serving(node: subprocess.Popen, endpoint: str, room: str, camera: str, warm_s: float) -> None:
    """Until the external node holds its token, then `warm_s` more so that its ring holds the
    session's frames (a node started from a fresh clone, with no bytecode cache, starts slowly)."""
    import zenoh

    with zenoh.open(zenoh_config(listen=[endpoint])) as probe:  # the node connects here until the replay listens
        wait_until(lambda: list(probe.liveliness().get(P.liveliness_key(room, camera), timeout=1.0)), 90, 0.2,
                   "the skewed node to serve its camera", [node])
    time.sleep(warm_s)


@pytest.mark.skipif(not FAKETIME_LIB.is_file(), reason="libfaketime (Debian package faketime) is not installed")
def test_a_node_half_a_second_ahead_gives_the_frames_due(session_path, plain_table, tmp_path):
    """One node's wall clock 0.5 s ahead (libfaketime): the replay measures it within 5 ms, warns,
    and its nearest-frame answers are the frames due: the same table as with no offset."""
    from clusterhead.offline.nodes import node_toml
    from recordings.session import load_session

    session = load_session(session_path, check_videos=False)
    cam = session.camera("cam05")
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = tmp_path / "node-cam05.toml"
    ring = max(256, 2 * max(c.n_frames for c in session.cameras) + 64)
    cfg.write_text(node_toml(session.scene.room.name, "cam05", cam.video, cam.background, ep, session.fps * SPEED, ring))
    env = {**os.environ, "LD_PRELOAD": str(FAKETIME_LIB), "FAKETIME": "+0.5s", "DONT_FAKE_MONOTONIC": "1"}
    node = start_logged("labnode", "run", "--config", cfg, log=tmp_path / "node.log", env=env, tied=True)
    try:
        warm_s = max(c.n_frames for c in session.cameras) / session.fps / SPEED + 1.0
        _wait_until_serving(node, ep, session.scene.room.name, "cam05", warm_s)
        # Compared to 2 % below, so a replay that lost under 2 % of its answers to a busy machine
        # will do (answers 0.5 s off would come from other placements entirely).
        report, proc = complete_replay(tmp_path / "skewed.json", session_path, *REPLAY, "--listen", ep,
                                       "--external", "cam05", min_answered=0.98)
    finally:
        node.send_signal(signal.SIGTERM)
        node.wait(15)
    assert abs(report["clock_offsets_ms"]["cam05"] - 500.0) <= 5.0
    assert "node cam05's clock is +" in proc.stderr and "chrony" in proc.stderr
    # the frames due, not frames 0.5 s off (which would move the RMS by inches); a request converted
    # with a ~1 ms offset error may still pick a neighbour on rare frames, so: the same table to 2 %
    # (a placement lasts about two frames: answers 0.5 s off come from other placements entirely)
    for method, figures in plain_table["methods"].items():
        for key, values in figures.items():
            assert report["methods"][method][key] == pytest.approx(values, rel=2e-2), (method, key)


def test_camera_a_certificate_cannot_make_camera_b_appear_or_forge_its_centre(session_path, lab_keys, tmp_path):
    import zenoh

    from clusterhead.offline.nodes import node_toml
    from recordings.session import load_session

    session = load_session(session_path, check_videos=False)
    room = session.scene.room.name
    a, b = "cam01", "cam05"
    ep = f"tls/127.0.0.1:{free_port()}"
    head_log = tmp_path / "head.log"
    head = start_logged("clusterhead.cli", "run", "--scene", session.scene.source, "--k", "2", "--listen", ep,
                        "--keys", lab_keys, "--duration", "12", log=head_log)
    cam = session.camera(a)
    cfg = tmp_path / "node-a.toml"
    cfg.write_text(node_toml(room, a, cam.video, cam.background, ep, session.fps, 64, keys=lab_keys))
    node = start_logged("labnode", "run", "--config", cfg, log=tmp_path / "node-a.log", tied=True)
    estimates: list[P.Estimate] = []
    forged = P.Measurement(room=room, camera_id=b, frame_index=1, timestamp=time.time(), seen=True, center_col=12.0,
                           width_px=5.0, image_width=320)
    try:
        observer = zenoh.open(zenoh_config(connect=[ep], security=Security(lab_keys, "viewer")))
        forger = zenoh.open(zenoh_config(connect=[ep], security=Security(lab_keys, a)))
        sub = observer.declare_subscriber(P.estimate_key(room), lambda s: estimates.append(
            P.Estimate.from_bytes(s.payload)))

        def answer(q):
            q.reply(P.query_key(room, b), forged.to_bytes())

        handles = [forger.liveliness().declare_token(P.liveliness_key(room, b)),
                   forger.declare_queryable(P.query_key(room, b), answer),
                   forger.declare_publisher(P.measurement_key(room, b))]
        deadline = time.monotonic() + 40
        while len(estimates) < 40 and time.monotonic() < deadline:
            handles[2].put(forged.to_bytes())
            time.sleep(0.05)
        assert len(estimates) >= 40, head_log.read_text()[-3000:]
        head.wait(30)
        sub.undeclare()
        for h in handles:
            h.undeclare()
        forger.close()
        observer.close()
    finally:
        for p in (head, node):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(15)
    assert head.returncode == 0, head_log.read_text()[-3000:]
    text = head_log.read_text()
    assert f"node {a} appeared" in text and f"node {b} appeared" not in text
    assert all(b not in e.cameras_asked for e in estimates)
    assert any(a in e.cameras_asked for e in estimates)  # the real camera A still serves
