"""The node on the lab network: with keys it serves its camera to the head over mutual TLS, it
refuses a certificate that is not its camera's, it refuses an exposed link without keys (and warns
with --insecure), and its clock queryable answers with its own (here: faked) clock."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from camnet import protocol as P
from camnet.keys import Lab, init_lab
from camnet.network import Security, zenoh_config
from labnode import synthetic as S
from tests.labnode.helpers import REPO, alive_cameras, get_one
from tests.support.net import free_port
from tests.support.processes import run_module
from tests.support.wait import wait_until

ROOM = "lab"
LAB = Lab(ROOM, ("cam01", "cam02"), ("viewer",))
FAKETIME_LIB = Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("keys") / "lab-keys"
    init_lab(folder, LAB)
    return folder


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("secure-video") / "synthetic.avi"
    S.write_video(path, n_frames=30, fps=30.0, empty_frames=5)
    return path


def _run(*args: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_module("labnode", *args, timeout=timeout, env=env)


def _one_line(run: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stderr
    assert "Traceback" not in run.stderr
    return lines[0]


def test_a_node_with_keys_serves_its_camera_to_the_head(keys, video, start_node):
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    with __import__("zenoh").open(zenoh_config(listen=[endpoint], security=Security(keys, "head"))) as head:
        node = start_node("run", "--camera", "cam01", "--source", f"file:{video}", "--loop", "--room", ROOM,
                          "--connect", endpoint, "--keys", str(keys))
        wait_until(lambda: "cam01" in alive_cameras(head, ROOM), timeout=30, what="cam01's token over TLS")
        ok = wait_until(lambda: get_one(head, P.query_key(ROOM, "cam01"))[0], timeout=20, what="a measurement")
        assert P.Measurement.from_bytes(ok).camera_id == "cam01"
        info = wait_until(lambda: get_one(head, P.info_key(ROOM, "cam01"))[0], timeout=20, what="info")
        assert P.NodeInfo.from_bytes(info).camera_id == "cam01"
        clock = wait_until(lambda: get_one(head, P.clock_key(ROOM, "cam01"))[0], timeout=20, what="clock")
        reply = P.ClockReply.from_bytes(clock)
        assert abs(reply.receive_time - time.time()) < 2.0
        assert node.alive()
    assert "INSECURE" not in node.log()


def test_a_certificate_that_is_not_the_cameras_refuses_to_start(keys, video, tmp_path):
    wrong = tmp_path / "keys"
    shutil.copytree(keys, wrong)
    for ext in ("pem", "key"):  # cam02's pair copied under cam01's name: it names cam02
        shutil.copy(keys / f"cam02.{ext}", wrong / f"cam01.{ext}")
    run = _run("run", "--camera", "cam01", "--source", f"file:{video}", "--room", ROOM,
               "--connect", f"tls/127.0.0.1:{free_port()}", "--keys", str(wrong), "--duration", "5")
    assert run.returncode == 2
    line = _one_line(run)
    assert "cam01.pem" in line and "names 'cam02', not 'cam01'" in line


@pytest.mark.parametrize("camera,room,needle", [("cam09", ROOM, "no certificate"), ("cam01", "hall", "'lab', but this node serves room 'hall'")])
def test_a_camera_or_room_the_keys_do_not_hold_refuses_to_start(keys, video, camera, room, needle):
    run = _run("run", "--camera", camera, "--source", f"file:{video}", "--room", room,
               "--connect", f"tls/127.0.0.1:{free_port()}", "--keys", str(keys), "--duration", "5")
    assert run.returncode == 2
    assert needle in _one_line(run)


def test_an_exposed_listen_without_keys_exits_2_and_with_insecure_runs_and_warns_once(video, start_node):
    run = _run("run", "--camera", "c1", "--source", f"file:{video}", "--listen", "tcp/0.0.0.0:0")
    assert run.returncode == 2
    line = _one_line(run)
    assert line.startswith("error: --listen: tcp/0.0.0.0:0 reaches beyond this machine") \
        and "clusterhead keys init" in line and line.endswith("(--keys DIR), or accept an open link (--insecure)")
    port = free_port()  # 0.0.0.0 is every address of this machine; the test talks to it on 127.0.0.1 only
    node = start_node("run", "--camera", "c1", "--source", f"file:{video}", "--loop", "--room", "open",
                      "--listen", f"tcp/0.0.0.0:{port}", "--insecure", "--report-every", "1")
    with __import__("zenoh").open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
        wait_until(lambda: "c1" in alive_cameras(s, "open"), timeout=30, what="the insecure node up")
    time.sleep(1.5)  # a health line or two later, the warning has still been given once
    assert node.alive()
    assert node.log().count("INSECURE") == 1, node.log()
    assert f"INSECURE: --listen tcp/0.0.0.0:{port} without keys" in node.log() and "(--insecure)" in node.log()


def test_an_exposed_listen_in_node_toml_is_refused_in_the_files_words(video, tmp_path):
    """A node.toml user sees the file and its key; a flag that overrides the key is said as the flag."""
    toml = tmp_path / "node.toml"
    toml.write_text(f'listen = ["tcp/0.0.0.0:0"]\n[[camera]]\nid = "c1"\nsource = "file:{video}"\n')
    line = _one_line(_run("run", "--config", str(toml)))
    assert line.startswith(f"error: {toml}: listen: tcp/0.0.0.0:0 reaches beyond this machine") \
        and line.endswith('(keys = "DIR"), or accept an open link (insecure = true)') and "--" not in \
        line.replace("clusterhead keys init --scene SCENE --out DIR", ""), line
    line = _one_line(_run("run", "--config", str(toml), "--listen", "tcp/0.0.0.0:1"))
    assert line.startswith("error: --listen: tcp/0.0.0.0:1 reaches beyond") and "(insecure = true)" in line, line


def test_keys_with_a_plain_tcp_endpoint_are_refused(keys, video):
    run = _run("run", "--camera", "cam01", "--source", f"file:{video}", "--room", ROOM,
               "--connect", "tcp/127.0.0.1:7447", "--keys", str(keys))
    assert run.returncode == 2
    assert "tls/HOST:PORT" in _one_line(run)


@pytest.mark.skipif(not FAKETIME_LIB.exists(), reason="libfaketime is not installed (apt-get install faketime)")
def test_the_clock_queryable_answers_with_the_nodes_faked_clock(video, start_node, tmp_path):
    """A node 0.5 s ahead (libfaketime) answers clock exchanges 0.5 s ahead, stamps its frames so, and
    stops cleanly on SIGTERM. libfaketime 0.9.10 with a faked monotonic clock makes Python's timed
    waits hang, hence FAKETIME_DONT_FAKE_MONOTONIC=1 (the node does not call time.sleep, which then fails)."""
    port = free_port()
    env = dict(os.environ, LD_PRELOAD=str(FAKETIME_LIB), FAKETIME="+0.5s", FAKETIME_DONT_FAKE_MONOTONIC="1",
               PYTHONUNBUFFERED="1")
    log = open(tmp_path / "skewed.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "labnode", "run", "--camera", "c1", "--source", f"file:{video}",
                             "--loop", "--room", "skew", "--listen", f"tcp/127.0.0.1:{port}"],
                            cwd=REPO, env=env, stderr=log, stdout=subprocess.DEVNULL)
    try:
        with __import__("zenoh").open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            wait_until(lambda: "c1" in alive_cameras(s, "skew"), timeout=40, what="the skewed node up")
            offsets = []
            for _ in range(8):
                t0 = time.time()
                ok, _ = get_one(s, P.clock_key("skew", "c1"))
                t3 = time.time()
                if ok:
                    r = P.ClockReply.from_bytes(ok)
                    offsets.append((t3 - t0 - (r.send_time - r.receive_time),
                                    ((r.receive_time - t0) + (r.send_time - t3)) / 2))
            assert len(offsets) >= 4
            _, offset = min(offsets)  # the exchange with the lowest round trip, as the head keeps
            assert abs(offset - 0.5) < 0.05, offsets
            m = P.Measurement.from_bytes(wait_until(lambda: get_one(s, P.query_key("skew", "c1"))[0]))
            assert 0.3 < m.timestamp - time.time() < 0.7  # frames stamped on the node's clock
            err = get_one(s, P.clock_key("skew", "c1"), payload=b"junk")[1]
            assert P.ErrorReply.from_bytes(err).code == "bad_request"
    finally:
        proc.terminate()
        try:
            code = proc.wait(20)
        except subprocess.TimeoutExpired:  # never leave a node behind, whatever the clock did
            proc.kill()
            code = proc.wait()
        log.close()
    assert code == 0, "a node under libfaketime stops cleanly on SIGTERM"
    assert np.isfinite(offset)
