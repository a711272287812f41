"""The fault-injection lab: a real `clusterhead run` process and real `labnode run` processes (file
sources from recordings/demo) on 127.0.0.1, an estimate subscriber on its own zenoh session, and
the checks every case ends with (estimates at the expected rate, the log line, nothing left)."""

from __future__ import annotations

import random
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from camnet import protocol as P
from camnet.network import zenoh_config
from clusterhead.offline.nodes import node_toml
from tests.support.net import free_port
from tests.support.processes import labnode_pids, reap, start_logged
from tests.support.wait import wait_until

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "recordings" / "demo"
RATE = 15.0  # the demo's frame rate, ticks/s
CAMERAS = ("cam01", "cam05", "cam09")


class Lab:
    """One head, its nodes, and what they did."""

    def __init__(self, tmp: Path, scene: Path = DEMO / "scene.toml", room: str | None = None):
        from camnet.scene import load_scene

        self.tmp = tmp
        self.scene = scene
        self.room = room or load_scene(scene).room.name
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.procs: list[subprocess.Popen] = []
        self.nodes: dict[str, subprocess.Popen] = {}
        self.heads: list[subprocess.Popen] = []
        self.estimates: list[tuple[float, P.Estimate]] = []
        import zenoh

        self._client = zenoh.open(zenoh_config(connect=[self.endpoint]))
        self._sub = self._client.declare_subscriber(P.estimate_key(self.room), self._on_estimate)

    def _on_estimate(self, sample) -> None:
        self.estimates.append((time.monotonic(), P.Estimate.from_bytes(sample.payload)))

    @property
    def client(self):
        return self._client

    def head(self, *args, name: str = "head", listen: bool = True, env: dict | None = None) -> subprocess.Popen:
        net = ["--listen", self.endpoint] if listen else ["--connect", self.endpoint]
        p = start_logged("clusterhead.cli", "run", "--scene", self.scene, "--k", "2",
                         "--summary-json", self.tmp / f"{name}.json", *net, *args, log=self.tmp / f"{name}.log", env=env)
        self.heads.append(p)
        self.procs.append(p)
        return p

    def node(self, camera_id: str, *, name: str | None = None, prefix: tuple[str, ...] = (),
             env: dict | None = None, config: Path | None = None) -> subprocess.Popen:
        """A `labnode run` of `camera_id` playing its demo video (or as `config` says)."""
        name = name or camera_id
        cfg = config or self.tmp / f"node-{name}.toml"
        if config is None:
            cfg.write_text(node_toml(self.room, camera_id, DEMO / f"{camera_id}.avi",
                                     DEMO / f"{camera_id}.background.jpg", self.endpoint, RATE, 64))
        p = start_logged("labnode", "--log-level", "warning", "run", "--config", cfg, log=self.tmp / f"node-{name}.log",
                         env=env, prefix=prefix, tied=True)
        self.nodes[name] = p
        self.procs.append(p)
        return p

    def log(self, name: str = "head") -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def wait_log(self, pattern: str, name: str = "head", timeout: float = 30.0) -> str:
        return wait_until(lambda: re.search(pattern, self.log(name)), timeout, 0.1,
                          lambda: f"{pattern!r} in {name}'s log:\n{self.log(name)[-3000:]}")[0]

    def wait_estimates(self, n: int, timeout: float = 60.0, seen: bool = True) -> None:
        start = len(self.estimates)
        wait_until(lambda: len([e for _, e in self.estimates[start:] if e.cameras_seen or not seen]) >= n, timeout,
                   0.05, lambda: f"{n} estimates:\n{self.log()[-3000:]}")

    def rate(self, seconds: float = 2.0) -> float:
        """Estimates per second a real subscriber receives over the next `seconds`."""
        start = len(self.estimates)
        time.sleep(seconds)
        return (len(self.estimates) - start) / seconds

    def since(self, t: float) -> list[P.Estimate]:
        return [e for at, e in self.estimates if at >= t]

    def stop_head(self, p: subprocess.Popen | None = None, timeout: float = 30.0) -> int:
        p = p or self.heads[0]
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        return p.wait(timeout)

    def close(self) -> None:
        reap(self.procs)
        self._sub.undeclare()
        self._client.close()


@pytest.fixture
def lab(tmp_path):
    if not (DEMO / "session.toml").is_file():
        pytest.skip("recordings/demo is not in this checkout")
    lab = Lab(tmp_path)
    try:
        yield lab
    finally:
        lab.close()
    deadline = time.monotonic() + 10
    while _nodes_of(tmp_path) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _nodes_of(tmp_path), "labnode processes left running"


def _nodes_of(tmp: Path) -> set[int]:
    """The running labnode processes whose command line names this test's folder (their config is
    in it): other tests' nodes, of other sessions on a shared machine, are not this one's to reap."""
    out = set()
    for pid in labnode_pids():
        try:
            if str(tmp).encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                out.add(pid)
        except OSError:
            continue
    return out


@pytest.fixture
def rng(request):
    """Random moments, reproducible per test (the seed is in the test's name)."""
    return random.Random(request.node.name)


def node_has(feature: str) -> bool:
    """Whether the camera PC's side has landed a contract item (grep of labnode's sources)."""
    text = "".join(p.read_text(errors="replace") for p in (REPO / "labnode").rglob("*.py"))
    return feature in text
