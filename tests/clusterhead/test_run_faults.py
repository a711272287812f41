"""`clusterhead run` and the live loop when things go wrong: bad numbers, exposed or busy
endpoints, ticks that keep failing."""

from __future__ import annotations

import socket
import threading

import pytest

from camnet.presets import paper_fig9_scene
from camnet.scene import save_scene

from tests.support.net import free_port
from tests.support.processes import run_module

from .fakenode import FakeNode


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "room.toml"
    save_scene(paper_fig9_scene(), path)
    return path


def cli(*args, timeout=60):
    return run_module("clusterhead.cli", *args, timeout=timeout)


@pytest.mark.parametrize("args, flag", [
    (["--rate", "1e-9"], "--rate"), (["--rate", "nan"], "--rate"), (["--rate", "5000"], "--rate"),
    (["--timeout-ms", "inf"], "--timeout-ms"), (["--timeout-ms", "500"], "--timeout-ms"),
    (["--duration", "nan"], "--duration"), (["--duration", "-1"], "--duration"),
    (["--reuse-kl", "inf"], "--reuse-kl"),
])
def test_numeric_flags_out_of_range_are_one_line_exit_2(scene_file, capsys, args, flag):
    from clusterhead.cli import main

    code = main(["run", "--scene", str(scene_file), "--listen", "tcp/127.0.0.1:1", *args])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {flag}: ") and err.count("\n") == 1, err


def test_a_listen_beyond_loopback_without_keys_is_refused_in_one_line(scene_file, capsys):
    from clusterhead.cli import main

    code = main(["run", "--scene", str(scene_file), "--listen", "tcp/0.0.0.0:7447", "--duration", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--listen" in err and "clusterhead keys init" in err and "--insecure" in err


def test_with_insecure_it_runs_and_warns_once(scene_file, tmp_path):
    """Listens on every interface for a second (no traffic goes out: nothing to connect to)."""
    proc = cli("run", "--scene", scene_file, "--listen", f"tcp/0.0.0.0:{free_port()}", "--insecure",
               "--duration", 1.5)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("INSECURE: --listen tcp/0.0.0.0") == 1


def test_a_port_in_use_and_an_address_this_machine_lacks_are_one_line_exit_2(scene_file):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        proc = cli("run", "--scene", scene_file, "--listen", f"tcp/127.0.0.1:{busy}", "--duration", 1)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: --listen/--connect: cannot listen on tcp/127.0.0.1:{busy}: "
                                                "Address already in use"]
    # 192.0.2.1 (TEST-NET-1) is nobody's: binding fails before anything is sent
    proc = cli("run", "--scene", scene_file, "--listen", "tcp/192.0.2.1:7447", "--insecure", "--duration", 1)
    assert proc.returncode == 2 and "Cannot assign requested address" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_ticks_that_keep_failing_end_the_run_with_the_reason(monkeypatch, caplog):
    """Every tick raising: logged rate-limited with its reason, counted, and the run gives up."""
    from camnet.network import zenoh_config
    from clusterhead.core import tick
    from clusterhead.core.planning import Head, HeadConfig
    from clusterhead.live import loop as live

    monkeypatch.setattr(tick, "GIVE_UP_AFTER", 0.5)

    def broken(self, *a, **k):
        raise ValueError("the truth value of an array with more than one element is ambiguous")

    monkeypatch.setattr(Head, "plan", broken)
    scene = paper_fig9_scene()
    ep = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    node = None

    def start_node():
        nonlocal node
        node = FakeNode(scene.room.name, "cam01", ep)

    threading.Timer(0.3, start_node).start()
    try:
        summary = live.main(zenoh_config(listen=[ep]), scene, HeadConfig(k=2), rate=30.0, duration=20.0, stop=stop,
                            monitor=False)
    finally:
        if node is not None:
            node.close()
    assert summary.failure and "ValueError" in summary.failure and summary.ticks == 0
    assert summary.failed_ticks >= 3
    failed = [r for r in caplog.records if "failed: ValueError" in r.getMessage()]
    assert 1 <= len(failed) <= 2  # rate-limited: not one line per tick
    assert any("giving up" in r.getMessage() for r in caplog.records)
