"""The node over real zenoh sessions on 127.0.0.1: in-process and as a separate process."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.labnode.helpers import REPO, alive_cameras, get_one
from tests.support.net import endpoint, free_port
from tests.support.wait import wait_until
from camnet import protocol as P
from labnode import synthetic as S
from labnode.node import CameraSpec, MeasurementRing, Node, NodeConfig, load_node_config


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> tuple[Path, np.ndarray]:
    path = tmp_path_factory.mktemp("node-video") / "synthetic.avi"
    cols = S.write_video(path, n_frames=60, fps=30.0, empty_frames=10)
    return path, cols


def _subscribe(session, key: str):
    got: list[P.Measurement] = []
    lock = threading.Lock()

    def on_sample(sample):
        m = P.Measurement.from_bytes(sample.payload.to_bytes())
        with lock:
            got.append(m)

    sub = session.declare_subscriber(key, on_sample)
    return sub, got


# --------------------------------------------------------------------------- in-process


def test_in_process_node_publishes_answers_and_counts_bad_queries(video, client_session):
    """Two cameras from one file, processed independently; queries for latest, nearest, info;
    malformed queries get an error reply and are counted, the node keeps going."""
    path, cols = video
    port = free_port()
    cfg = NodeConfig(
        cameras=(CameraSpec("camA", f"file:{path}", {"loop": True}), CameraSpec("camB", f"file:{path}", {"loop": True})),
        room="testlab", listen=(endpoint(port),))
    with Node(cfg) as node:
        s = client_session([endpoint(port)])
        sub, got = _subscribe(s, P.measurement_wildcard("testlab"))
        wait_until(lambda: alive_cameras(s, "testlab") == {"camA", "camB"}, what="both liveliness tokens")
        wait_until(lambda: len({m.camera_id for m in got if m.frame_index > 20}) == 2, what="measurements of both")

        # The measurement matches the known target column of that frame.
        m = next(m for m in list(got) if m.frame_index >= 20)
        assert m.seen and abs(m.center_col - cols[m.frame_index]) <= 1.0  # MJPEG-compressed, so 1 px
        assert abs(m.center_row - 200.0) <= 3.0  # the blob's centre row (labnode.synthetic draws it at 200), to the row step
        assert m.image_width == 640 and m.node_version
        target_runs = [r for r in m.runs if r.start <= m.center_col <= r.end]  # every run travels, the target's too
        assert len(target_runs) == 1 and target_runs[0].bottom_row >= 470  # the tripod stands on the image's bottom

        ok, err = get_one(s, P.query_key("testlab", "camA"))
        latest = P.Measurement.from_bytes(ok)
        assert latest.camera_id == "camA" and err is None

        target_t = latest.timestamp - 0.2  # ~6 frames ago: still in the ring
        ok, _ = get_one(s, P.query_key("testlab", "camA"), P.MeasurementRequest(timestamp=target_t).to_bytes())
        near = P.Measurement.from_bytes(ok)
        assert abs(near.timestamp - target_t) <= 1.0 / 30 + 0.02

        ok, _ = get_one(s, P.query_key("testlab", "camB") + "?timestamp=" + repr(target_t))
        assert abs(P.Measurement.from_bytes(ok).timestamp - target_t) <= 1.0 / 30 + 0.02

        _, err = get_one(s, P.query_key("testlab", "camA"),
                         P.MeasurementRequest(timestamp=latest.timestamp - 3600, max_dt=0.1).to_bytes())
        assert P.ErrorReply.from_bytes(err).code == "too_far"

        ok, _ = get_one(s, P.info_key("testlab", "camB"))
        info = P.NodeInfo.from_bytes(ok)
        assert info.resolution == (640, 480) and info.fps == pytest.approx(30.0)
        assert info.source == f"file:{path}" and info.scanline["row_step"] == 4
        assert info.foot_rows is True  # the scan reaches the image's bottom: runs carry their feet rows

        replies = list(s.get(P.query_wildcard("testlab"), timeout=2.0))
        assert sorted(P.Measurement.from_bytes(r.ok.payload.to_bytes()).camera_id for r in replies) == ["camA", "camB"]

        for bad in (b"{", b'{"v":1,"type":"measurement_request","timestamp":"x"}', b"\xff" * 10,
                    b'{"v":99,"type":"measurement_request"}'):
            _, err = get_one(s, P.query_key("testlab", "camA"), bad)
            assert P.ErrorReply.from_bytes(err).code == "bad_request"
        _, err = get_one(s, P.query_key("testlab", "camA") + "?frame=3")
        assert P.ErrorReply.from_bytes(err).code == "bad_request"
        stats = node.stats()
        assert stats["camA"]["malformed_queries"] == 5
        assert stats["camB"]["malformed_queries"] == 0
        n_before = stats["camA"]["frames"]
        wait_until(lambda: node.stats()["camA"]["frames"] > n_before + 5, what="frames after bad queries")
        sub.undeclare()
    wait_until(lambda: alive_cameras(s, "testlab") == set(), what="tokens gone after stop")


def test_node_shares_a_given_session(video, client_session):
    path, _ = video
    port = free_port()
    server = client_session([], [endpoint(port)])
    client = client_session([endpoint(port)])
    cfg = NodeConfig(cameras=(CameraSpec("c1", f"file:{path}", {"pace": False}),), room="lab2")
    node = Node(cfg, session=server).start()
    try:
        assert node.wait(timeout=20), "a non-looping file ends"
        assert node.stats()["c1"]["frames"] == 60
        ok = wait_until(lambda: get_one(client, P.query_key("lab2", "c1"))[0], what="a reply via the shared session")
        assert P.Measurement.from_bytes(ok).frame_index == 59  # the last frame stays queryable
    finally:
        node.stop()
    assert not server.is_closed()  # not ours to close


def test_ring_nearest_and_latest():
    ring = MeasurementRing(4)
    assert ring.latest() is None and ring.nearest(1.0) is None
    for i in range(6):
        ring.append(P.Measurement(room="r", camera_id="c", frame_index=i, timestamp=10.0 + i, seen=False,
                                  center_col=None, width_px=0.0, image_width=10))
    assert len(ring) == 4 and ring.latest().frame_index == 5
    assert ring.nearest(13.4).frame_index == 3
    assert ring.nearest(13.6).frame_index == 4
    assert ring.nearest(0.0).frame_index == 2  # oldest kept
    assert ring.nearest(99.0).frame_index == 5


def test_node_config_file(tmp_path, video):
    path, _ = video
    shutil.copy(path, tmp_path / "cam.avi")
    cfg_path = tmp_path / "node.toml"
    cfg_path.write_text("""
room = "lab-b"
listen = ["tcp/127.0.0.1:7451"]
ring_size = 16

[scanline]
row_step = 2

[[camera]]
id = "c1"
source = "file:cam.avi"
options = { loop = true }
scanline = { diff_threshold = 25 }

[[camera]]
id = "c2"
source = "aravis:Fake_1?fps=15"
""")
    cfg = load_node_config(cfg_path)
    assert cfg.room == "lab-b" and cfg.ring_size == 16 and cfg.listen == ("tcp/127.0.0.1:7451",)
    c1, c2 = cfg.cameras
    assert c1.source == f"file:{(tmp_path / 'cam.avi').as_posix()}" and c1.source_options == {"loop": True}
    assert c1.scanline.row_step == 2 and c1.scanline.diff_threshold == 25
    assert c2.scanline.row_step == 2 and c2.scanline.diff_threshold == 30


# --------------------------------------------------------------------------- separate processes


def test_file_source_node_process_answers_queries_from_this_process(video, start_node, client_session):
    path, cols = video
    port = free_port()
    node = start_node("run", "--camera", "cam7", "--source", f"file:{path}", "--loop", "--room", "e2e",
                      "--listen", endpoint(port))
    s = client_session([endpoint(port)])
    wait_until(lambda: "cam7" in alive_cameras(s, "e2e") or not node.alive(), what="node process up")
    assert node.alive(), node.log()

    def seen_measurement():
        ok, _ = get_one(s, P.query_key("e2e", "cam7"))
        m = P.Measurement.from_bytes(ok) if ok else None
        return m if m is not None and m.seen else None

    m = wait_until(seen_measurement, what="a measurement with the target seen")
    assert abs(m.center_col - cols[m.frame_index]) <= 1.0
    assert abs(m.timestamp - time.time()) < 5.0
    ok, _ = get_one(s, P.info_key("e2e", "cam7"))
    info = P.NodeInfo.from_bytes(ok)
    assert info.camera_id == "cam7" and info.resolution == (640, 480) and info.hostname

    # SIGTERM: clean shutdown, exit code 0, liveliness withdrawn
    node.proc.send_signal(signal.SIGTERM)
    assert node.proc.wait(15) == 0, node.log()
    wait_until(lambda: "cam7" not in alive_cameras(s, "e2e"), what="liveliness withdrawn")
    assert "Traceback" not in node.log()


def test_aravis_fake_camera_node_to_subscriber_in_another_process(aravis, start_node, client_session):
    port = free_port()
    node = start_node("run", "--camera", "gige1", "--source", "aravis:Fake_1?width=320&height=240&fps=30",
                      "--room", "arv", "--listen", endpoint(port))
    s = client_session([endpoint(port)])
    sub, got = _subscribe(s, P.measurement_key("arv", "gige1"))
    wait_until(lambda: len(got) >= 10 or not node.alive(), timeout=30, what="10 measurements from the fake camera")
    assert node.alive(), node.log()
    ms = list(got)
    assert all(m.camera_id == "gige1" and m.image_width == 320 and m.room == "arv" for m in ms)
    idx = [m.frame_index for m in ms]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    assert all(abs(m.timestamp - time.time()) < 10 for m in ms)
    ok, _ = get_one(s, P.info_key("arv", "gige1"))
    info = P.NodeInfo.from_bytes(ok)
    assert info.resolution == (320, 240) and info.source.startswith("aravis:Fake_1") and info.fps == pytest.approx(30, rel=0.01)
    sub.undeclare()


def test_node_process_survives_its_file_dying_and_recovers(video, tmp_path, start_node, client_session):
    """The recording is truncated while the node plays it, then restored: the node withdraws the
    camera's liveliness, keeps answering, logs the failure, and serves again once the file is back."""
    path, _ = video
    live = tmp_path / "live.avi"
    shutil.copy(path, live)
    port = free_port()
    node = start_node("run", "--camera", "c1", "--source", f"file:{live}", "--loop", "--room", "die",
                      "--listen", endpoint(port))
    s = client_session([endpoint(port)])
    wait_until(lambda: "c1" in alive_cameras(s, "die"), what="node up")
    live.write_bytes(path.read_bytes()[:5000])  # truncated under the running node
    wait_until(lambda: "c1" not in alive_cameras(s, "die"), what="liveliness withdrawn on failure")
    assert node.alive()
    ok, _ = get_one(s, P.info_key("die", "c1"))
    assert P.NodeInfo.from_bytes(ok).camera_id == "c1"  # still answering
    shutil.copy(path, live)
    wait_until(lambda: "c1" in alive_cameras(s, "die"), timeout=30, what="liveliness back after recovery")
    sub, got = _subscribe(s, P.measurement_key("die", "c1"))
    wait_until(lambda: len(got) >= 3, what="measurements after recovery")
    sub.undeclare()
    assert node.stop() == 0
    log = node.log()
    assert "source failed" in log and "recovered" in log and "Traceback" not in log


def test_bad_payloads_from_another_process_do_not_hurt_the_node(video, start_node):
    """A second process floods the node's queryables with garbage; the node answers errors and
    its counters (printed with --stats at exit) show every malformed query."""
    path, _ = video
    port = free_port()
    node = start_node("run", "--camera", "c1", "--source", f"file:{path}", "--loop", "--room", "junk",
                      "--listen", endpoint(port), "--stats")
    script = f"""
import sys, time, zenoh
sys.path.insert(0, {str(REPO)!r})
from camnet import protocol as P
from camnet.network import zenoh_config
with zenoh.open(zenoh_config(connect=[{endpoint(port)!r}])) as s:
    deadline = time.time() + 20
    while not list(s.liveliness().get(P.liveliness_key("junk", "c1"), timeout=1.0)):
        assert time.time() < deadline
    codes = []
    for bad in [b"{{", b"[]", b"null", b'{{"v":1,"type":"measurement_request","max_dt":-1}}', bytes(range(256))]:
        for r in s.get(P.query_key("junk", "c1"), payload=bad, timeout=2.0):
            codes.append(P.ErrorReply.from_bytes(r.err.payload.to_bytes()).code)
    for r in s.get(P.info_key("junk", "c1"), payload=b"garbage", timeout=2.0):
        codes.append(P.ErrorReply.from_bytes(r.err.payload.to_bytes()).code)
    ok = [r for r in s.get(P.query_key("junk", "c1"), timeout=2.0) if r.ok is not None]
    print(",".join(codes), len(ok))
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    codes, n_ok = run.stdout.split()
    assert codes.split(",") == ["bad_request"] * 6 and n_ok == "1"
    node.proc.send_signal(signal.SIGINT)  # Ctrl-C
    out, _ = node.proc.communicate(timeout=15)
    assert node.proc.returncode == 0
    stats = json.loads(out)
    assert stats["c1"]["malformed_queries"] == 6 and stats["c1"]["frames"] > 0


# --------------------------------------------------------------------------- CLI errors


@pytest.mark.parametrize("args, needle", [
    (["run", "--camera", "c1"], "--source"),
    (["run", "--camera", "c1", "--source", "rtsp://x", "--listen", "tcp/127.0.0.1:1"], "source"),
    (["run", "--camera", "a/b", "--source", "file:x.mp4", "--listen", "tcp/127.0.0.1:1"], "camera id"),
    (["run", "--camera", "c1", "--source", "file:x.mp4"], "endpoint"),
    (["run", "--camera", "c1", "--source", "file:x.mp4", "--connect", "localhost"], "endpoint"),
    (["run", "--camera", "c", "--source", "file:x.mp4", "--camera", "c", "--source", "file:y.mp4",
      "--listen", "tcp/127.0.0.1:1"], "unique"),
    (["run", "--config", "/nonexistent/node.toml"], "no such file"),
    (["query", "--camera", "c1", "--connect", "tcp/127.0.0.1:1", "--timestamp", "-5"], "timestamp"),
    (["query", "--camera", "c1", "--connect", "tcp/127.0.0.1:1", "--timeout", "-1"], "--timeout"),
])
def test_cli_errors_are_one_line_exit_2(args, needle):
    run = subprocess.run([sys.executable, "-m", "labnode", *args], capture_output=True, text=True, cwd=REPO,
                         timeout=60)
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], run.stderr


def test_cli_config_errors_name_the_field(tmp_path):
    bad = tmp_path / "node.toml"
    bad.write_text('room = "lab"\nlisten = ["tcp/127.0.0.1:7000"]\n[[camera]]\nid = "c1"\nsource = "file:a.mp4"\n'
                   'scanline = { row_step = 0 }\n')
    run = subprocess.run([sys.executable, "-m", "labnode", "run", "--config", str(bad)], capture_output=True,
                         text=True, cwd=REPO, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip() == f"error: {bad}: camera[0].scanline: row_step must be >= 1, got 0"


def test_settings_a_camera_refuses_end_the_run_with_exit_2(aravis, port):
    run = subprocess.run([sys.executable, "-m", "labnode", "run", "--camera", "c1", "--source",
                          "aravis:Fake_1?pixel_format=NoSuch8", "--listen", f"tcp/127.0.0.1:{port}"],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert run.returncode == 2, run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("error: --source: camera c1: pixel_format 'NoSuch8' not offered"), run.stderr
    assert "Traceback" not in run.stderr


def test_config_background_errors_name_the_field(tmp_path):
    from camnet.errors import UserError

    cfg = tmp_path / "node.toml"
    for value, reason in (('"nope.png"', "no such file"), ("5", "must be a path")):
        cfg.write_text(f'[[camera]]\nid = "c1"\nsource = "file:a.mp4"\nbackground = {value}\n')
        with pytest.raises(UserError, match=reason) as err:
            load_node_config(cfg)
        assert err.value.field == "camera[0].background"


def test_config_multicast_scouting_must_be_a_boolean(tmp_path):
    from camnet.errors import UserError

    cfg = tmp_path / "node.toml"
    cfg.write_text('multicast_scouting = "false"\n[[camera]]\nid = "c1"\nsource = "file:a.mp4"\n')
    with pytest.raises(UserError, match="multicast_scouting: must be true or false"):
        load_node_config(cfg)


def test_port_in_use_is_a_one_line_error(video, start_node, client_session):
    path, _ = video
    port = free_port()
    first = start_node("run", "--camera", "c1", "--source", f"file:{path}", "--loop", "--room", "busy",
                       "--listen", endpoint(port))
    s = client_session([endpoint(port)])
    wait_until(lambda: "c1" in alive_cameras(s, "busy"), what="first node up")
    run = subprocess.run([sys.executable, "-m", "labnode", "run", "--camera", "c2", "--source", f"file:{path}",
                          "--listen", endpoint(port)], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Address already in use" in lines[0] and ".rs:" not in lines[0]
    assert first.alive()


def test_every_subcommand_dispatches_through_func_and_record_is_registered(monkeypatch):
    """`labnode record` comes from labnode/record.py's register(subparsers) when that module exists."""
    import importlib.machinery
    import importlib.util
    import types

    from labnode import cli

    called = {}
    if importlib.util.find_spec("labnode.record") is None:
        fake = types.ModuleType("labnode.record")
        fake.__spec__ = importlib.machinery.ModuleSpec("labnode.record", None)

        def register(subparsers):
            p = subparsers.add_parser("record", help="record a session")
            p.add_argument("--out")
            p.set_defaults(func=lambda args: called.setdefault("out", args.out) and 0)

        fake.register = register
        monkeypatch.setitem(sys.modules, "labnode.record", fake)
        assert cli.main(["record", "--out", "x"]) == 0 and called == {"out": "x"}
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert {"run", "list-cameras", "query", "record"} <= set(sub.choices)
    for name, p in sub.choices.items():
        assert callable(p.get_default("func")), name
