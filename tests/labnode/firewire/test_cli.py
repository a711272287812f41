"""The commands in real processes: list-cameras --firewire and run against the real libdc1394 (no
camera here), and a node serving the fake camera to a zenoh subscriber and liveliness watcher on
127.0.0.1 while the camera is unplugged and comes back."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from camnet import protocol as P
from tests.labnode.firewire.conftest import FAKE_GUID
from tests.support.net import endpoint, free_port
from tests.support.processes import run_module
from tests.support.wait import wait_until


def _labnode(*args: str, cwd: Path, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_module("labnode", *args, timeout=timeout, env=env, cwd=cwd)


def _no_firewire_here() -> bool:
    return not list(Path("/dev").glob("fw*"))


def test_list_cameras_firewire_on_this_machine(real_lib, tmp_path, monkeypatch):
    monkeypatch.delenv("CAMNET_LIBDC1394", raising=False)
    js = _labnode("list-cameras", "--firewire", "--json", cwd=tmp_path)
    assert js.returncode == 0, js.stderr
    out = json.loads(js.stdout)
    assert set(out) == {"usb", "aravis", "firewire"}
    text = _labnode("list-cameras", "--firewire", cwd=tmp_path)
    assert text.returncode == 0 and "Traceback" not in text.stderr
    if _no_firewire_here():
        assert out["firewire"] == []
        assert "no FireWire camera found" in text.stdout and "/dev/fw*" in text.stdout


def test_run_with_an_absent_guid_exits_2_with_one_line(real_lib, tmp_path, monkeypatch):
    if not _no_firewire_here():
        pytest.skip("this machine has a FireWire bus")
    monkeypatch.delenv("CAMNET_LIBDC1394", raising=False)
    run = _labnode("run", "--camera", "c1", "--source", "dc1394:guid=0x1", "--listen", endpoint(free_port()),
                   cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in run.stderr
    assert "0x0000000000000001" in errors[0] and "no FireWire bus" in errors[0]
    assert "/dev/fw*" in errors[0] and "group video" in errors[0]


def test_list_cameras_firewire_with_the_fake(fake, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_DC1394_CAMERAS", "2")
    js = _labnode("list-cameras", "--firewire", "--json", cwd=tmp_path)
    cams = json.loads(js.stdout)["firewire"]
    assert [c["source"] for c in cams] == [f"dc1394:guid=0x{FAKE_GUID + i:016x}" for i in range(2)]
    modes = {m["mode"]: m for m in cams[0]["modes"]}
    assert modes["640x480_YUV422"]["rates"] == [7.5, 15.0, 30.0]
    assert modes["FORMAT7_0"]["max_size"] == [640, 480] and "RAW8" in modes["FORMAT7_0"]["codings"]
    assert cams[0]["vendor"] == "camnet" and cams[0]["unit"] == 0
    text = _labnode("list-cameras", "--firewire", cwd=tmp_path).stdout
    assert f"source: dc1394:guid=0x{FAKE_GUID:016x}" in text and "640x480_MONO8 @ 7.5/15/30 fps" in text


class _Watcher:
    """Liveliness events and measurements of one room, as a cluster head would see them."""

    def __init__(self, session, room: str):
        import zenoh

        self.events: list[tuple[str, float]] = []
        self.measurements: list[P.Measurement] = []
        self._lock = threading.Lock()

        def on_token(sample):
            with self._lock:
                self.events.append(("put" if sample.kind == zenoh.SampleKind.PUT else "delete", time.monotonic()))

        def on_measurement(sample):
            m = P.Measurement.from_bytes(sample.payload.to_bytes())
            with self._lock:
                self.measurements.append(m)

        self._subs = [session.liveliness().declare_subscriber(P.liveliness_wildcard(room), on_token, history=True),
                      session.declare_subscriber(P.measurement_wildcard(room), on_measurement)]

    def kinds(self) -> list[str]:
        with self._lock:
            return [k for k, _ in self.events]

    def undeclare(self) -> None:
        for s in self._subs:
            s.undeclare()


def test_node_serves_the_fake_camera_and_survives_an_unplug(fake, start_node, client_session, monkeypatch):
    """Frames flow from the fake through the ctypes binding into the scan-line and out as measurements;
    the camera vanishes after 45 frames for 1.5 s: the token is withdrawn, then declared again."""
    monkeypatch.setenv("FAKE_DC1394_DROP_AFTER", "45")
    monkeypatch.setenv("FAKE_DC1394_DROP_MS", "1500")
    port = free_port()
    node = start_node("run", "--camera", "fw1", "--source", f"dc1394:guid=0x{FAKE_GUID:016x}?fps=30&timeout_s=1",
                      "--room", "fwlab", "--listen", endpoint(port))
    s = client_session([endpoint(port)])
    watch = _Watcher(s, "fwlab")
    wait_until(lambda: "put" in watch.kinds() or not node.alive(), what="the camera's token")
    assert node.alive(), node.log()
    wait_until(lambda: watch.kinds()[-1:] == ["delete"], timeout=20, what="token withdrawn on unplug")
    n_before = len(watch.measurements)
    wait_until(lambda: watch.kinds()[-1:] == ["put"], timeout=30, what="token back after the camera returns")
    wait_until(lambda: len(watch.measurements) > n_before + 5, what="measurements after recovery")
    assert watch.kinds()[:3] == ["put", "delete", "put"]
    ms = list(watch.measurements)
    assert all(m.camera_id == "fw1" and m.image_width == 640 for m in ms)
    seen = [m for m in ms if m.seen]
    assert len(seen) >= 0.9 * len(ms)
    # The marker's left edge is at 40 + 5k px: its centre 7.5 px further, whatever frame it was.
    assert all(abs((m.center_col - 47.5 + 2.5) % 5 - 2.5) <= 1.0 for m in seen)
    assert min(m.frame_index for m in ms[n_before:]) == 0  # counted again since the reopen
    assert all(abs(m.timestamp - time.time()) < 30 for m in ms)
    watch.undeclare()
    node.proc.send_signal(signal.SIGTERM)
    assert node.proc.wait(15) == 0, node.log()
    log = node.log()
    assert "source failed" in log and "recovered after" in log and "Traceback" not in log
