"""`clusterhead run` live against real lab-node processes: estimates on zenoh, a Rerun recording."""

import json
import signal
import time

import numpy as np

from clusterhead.views.viz import verify_rrd
from camnet import protocol as P
from camnet.network import zenoh_config

from tests.support.net import free_port

from .conftest import popen_cli, start_node, static_clip



def quiet_cameras(session, placement: int, n: int = 4, min_angle_deg: float = 35.0) -> list[str]:
    """Cameras whose injected measurement noise is smallest at this placement, well spread around it.

    The clip freezes one frame, so each camera's injected noise becomes a fixed bias that the
    tracker cannot average away; with small offsets the tracked estimate must land within inches.
    """
    gt = session.ground_truth
    f = int(np.flatnonzero(gt.placement == placement)[0])
    truth = gt.placements[placement]
    offsets = gt.offsets[f] if gt.offsets is not None else np.zeros(len(session.cameras))
    cams = {c.id: c for c in session.scene.cameras}
    chosen: list[str] = []
    for j in np.argsort(np.abs(offsets)):
        cid = session.camera_ids[j]
        d = cams[cid].position - truth
        ang = np.degrees(np.arctan2(d[1], d[0]))
        if all(abs((ang - a + 180) % 360 - 180) >= min_angle_deg for a in
               (np.degrees(np.arctan2(*(cams[c].position - truth)[::-1])) for c in chosen)):
            chosen.append(cid)
        if len(chosen) == n:
            break
    return chosen


def test_live_head_localizes_a_still_target_and_survives_a_killed_node(session_path, tmp_path):
    import zenoh

    from recordings.session import load_session

    session = load_session(session_path, check_videos=False)
    room = session.scene.room.name
    placement = 1
    truth = session.ground_truth.placements[placement]
    CAMERAS = quiet_cameras(session, placement)
    clips = static_clip(session, CAMERAS, placement, tmp_path)
    ep = f"tcp/127.0.0.1:{free_port()}"
    rrd, summary = tmp_path / "live.rrd", tmp_path / "summary.json"
    estimates = []
    head = popen_cli("run", "--scene", session_path / "scene.toml", "--k", 2, "--localizer", "bayes",
                     "--listen", ep, "--duration", 10, "--rerun", f"save:{rrd}", "--summary-json", summary)
    nodes = {}
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as client:
            sub = client.declare_subscriber(P.estimate_key(room),
                                            lambda s: estimates.append(P.Estimate.from_bytes(s.payload)))
            nodes = {c: start_node(c, v, bg, room, ep, tmp_path) for c, (v, bg) in clips.items()}
            # Once the head is tracking, SIGKILL the node of a camera it is asking.
            deadline = time.monotonic() + 30
            while len([e for e in estimates if e.cameras_seen]) < 25 and time.monotonic() < deadline:
                time.sleep(0.05)
            victim = estimates[-1].cameras_asked[0]
            nodes[victim].kill()
            killed_at = len(estimates)
            stdout, stderr = head.communicate(timeout=60)
            sub.undeclare()
    finally:
        for n in dict(nodes).values():
            if n.poll() is None:
                n.send_signal(signal.SIGTERM)
        for n in dict(nodes).values():
            n.wait(10)
        if head.poll() is None:
            head.kill()
    assert head.returncode == 0, stderr[-3000:]
    informative = [e for e in estimates if e.cameras_seen]
    assert len(informative) >= 40, (len(estimates), stderr[-2000:])
    # The lost node was noticed through liveliness and the head went on with the others.
    after = estimates[killed_at + 30:]
    assert len(after) >= 15 and all(victim not in e.cameras_asked for e in after)
    assert all(e.cameras_seen for e in after[-10:])
    assert f"node {victim} lost" in stderr
    for e in estimates:  # k = 2 among the alive ones (fewer while the nodes are coming up)
        assert set(e.cameras_asked) <= set(CAMERAS) and 1 <= len(e.cameras_asked) <= 2
    assert all(len(e.cameras_asked) == 2 for e in estimates[killed_at - 10:])
    # The tracked estimate settles on the still target, with a covariance that covers the error.
    last = informative[-10:]
    errs = [np.linalg.norm(np.array(e.mean) - truth) for e in last]
    assert np.median(errs) < 4.0, errs
    spread = [np.sqrt(np.trace(np.array(e.cov))) for e in last]
    assert np.median(spread) < 6.0
    report = json.loads(summary.read_text())
    assert report["ticks"] >= len(estimates) - 1 and report["link"]["malformed"] == 0
    assert {e["camera"] for e in report["node_events"] if e["event"] == "appeared"} == set(CAMERAS)
    assert [e["camera"] for e in report["node_events"] if e["event"] == "lost"] == [victim]
    ok, msg = verify_rrd(rrd)
    assert ok, msg
