"""`clusterhead replay` on a recorded session through real lab-node processes (the Fig. 9 analogue)."""

import json
import math

import numpy as np
import pytest

from clusterhead.views.viz import verify_rrd
from camnet import protocol as P
from camnet.network import zenoh_config

from tests.support.net import free_port

from .conftest import popen_cli, run_cli

METHODS = ["greedy", "optimal", "closest", "uniform"]
KS = [2, 3, 4, 5, 6, 7]


@pytest.fixture(scope="module")
def replay_report(session_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    js, rrd = out / "report.json", out / "replay.rrd"
    proc = run_cli("replay", session_path, "--trials", 12, "--speed", 2, "--seed", 5, "--json", js, "--rrd", rrd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(js.read_text()), rrd, proc.stdout


def test_report_has_every_method_and_k(replay_report):
    report, _, stdout = replay_report
    assert report["k"] == KS
    assert set(report["methods"]) == set(METHODS)
    for m in METHODS:
        for key in ("rms", "predicted_rms", "rms_visibility"):
            values = report["methods"][m][key]
            assert len(values) == len(KS) and all(v is not None and math.isfinite(v) and v > 0 for v in values)
    assert "greedy" in stdout and "Rerun recording" in stdout
    # Every node answered (nothing lost, nothing dropped) and the target was found where visible.
    assert report["answered_fraction"] > 0.95
    assert report["dropped"]["malformed"] == 0 and not report["nodes"]["lost"]


def test_greedy_is_no_worse_than_closest_and_uniform(replay_report):
    report, _, _ = replay_report
    rms = {m: np.array(report["methods"][m]["rms"]) for m in METHODS}
    for other in ("closest", "uniform"):
        assert rms["greedy"].mean() <= rms[other].mean() * 1.02, (other, rms)
        assert np.all(rms["greedy"] <= rms[other] * 1.10), (other, rms)
    assert np.all(np.abs(rms["greedy"] - rms["optimal"]) <= 0.1 * rms["optimal"])


def test_actual_errors_agree_with_the_predicted_mse(replay_report):
    report, _, _ = replay_report
    for m in METHODS:
        actual = np.array(report["methods"][m]["rms"]) ** 2
        predicted = np.array(report["methods"][m]["predicted_rms"]) ** 2
        ratio = actual.mean() / predicted.mean()
        assert 0.8 <= ratio <= 1.2, (m, ratio)


def test_the_rerun_recording_verifies(replay_report):
    _, rrd, _ = replay_report
    ok, msg = verify_rrd(rrd)
    assert ok, msg


def test_a_killed_node_and_a_malformed_node_do_not_stop_the_replay(session_path, tmp_path):
    """cam07's node is SIGKILLed mid-replay; cam09's "node" is an impostor answering garbage."""
    import zenoh

    from recordings.session import load_session

    session = load_session(session_path, check_videos=False)
    room = session.scene.room.name
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    js = tmp_path / "faults.json"
    kill_at = 10
    answers = {"n": 0}

    def garbage(query):
        answers["n"] += 1
        payload = b"\xff{not json" if answers["n"] % 2 else json.dumps({"v": 1, "type": "measurement"}).encode()
        query.reply(P.query_key(room, "cam09"), payload)

    with zenoh.open(zenoh_config(connect=[ep])) as impostor:
        q = impostor.declare_queryable(P.query_key(room, "cam09"), garbage)
        token = impostor.liveliness().declare_token(P.liveliness_key(room, "cam09"))
        proc = popen_cli("replay", session_path, "--trials", 3, "--k", "3", "--methods", "greedy,closest",
                         "--speed", 3, "--listen", ep, "--external", "cam09", "--kill-node", f"cam07@{kill_at}",
                         "--json", js)
        try:
            stdout, stderr = proc.communicate(timeout=240)
        finally:
            if proc.poll() is None:
                proc.kill()
        token.undeclare()
        q.undeclare()
    assert proc.returncode == 0, stderr[-3000:]
    report = json.loads(js.read_text())
    # The lost node is reported with the time it was noticed, and the head reselected without it.
    lost = report["nodes"]["lost"]
    assert [e["camera"] for e in lost] == ["cam07"] and lost[0]["killed_by_fault_injection"]
    noticed = lost[0]["noticed_at_placement"]
    assert noticed is not None and kill_at <= noticed <= kill_at + 3
    assert report["reselections"] and report["reselections"][0]["lost"] == ["cam07"]
    assert all("cam07" not in asked for asked in report["asked"][noticed:])
    assert any("cam07" in asked for asked in report["asked"][:kill_at])
    assert "cam07 lost" in stdout
    # The impostor's answers were dropped and counted; the replay finished every placement.
    assert report["dropped"]["malformed"] >= 1
    assert report["dropped"]["malformed_by_reason"].get("malformed measurement", 0) >= 1
    assert len(report["asked"]) == report["placements"]
    for m in ("greedy", "closest"):
        assert all(math.isfinite(v) for v in report["methods"][m]["rms"])
