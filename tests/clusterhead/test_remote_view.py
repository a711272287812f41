"""Viewing on a remote machine (docs/clusterhead.md, "Viewing on a remote machine in a browser"): the
documented commands, run as written on free ports, put Rerun's web viewer and its gRPC proxy on
127.0.0.1 only (nothing on 0.0.0.0 for another machine to reach without the SSH tunnel), serve
the page the documented URL opens, and the documented head line runs against that proxy
(`--rerun connect:...`; what reaches the viewer is not read back here)."""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

from clusterhead.views.viz import rerun_cli
from tests.support.net import endpoint, free_port
from tests.support.wait import wait_until

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "clusterhead.md"
SCENE = REPO / "recordings" / "demo" / "scene.toml"


def documented(prefix: str) -> list[str]:
    """The first line of the doc's remote-viewing section that starts with `prefix`, as argv (its comment cut)."""
    section = DOC.read_text().split("**Viewing on a remote machine in a browser**", 1)[1]
    line = next(ln for ln in section.splitlines() if ln.startswith(prefix))
    return shlex.split(line.split("#", 1)[0])


def listening(port: int) -> set[str]:
    """The local addresses (hex, /proc/net/tcp's) listening on `port`."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for row in Path(table).read_text().splitlines()[1:]:
            local, state = row.split()[1], row.split()[3]
            address, _, hexport = local.rpartition(":")
            if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
                found.add(address)
    return found


def page(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=2) as r:
            return r.status
    except OSError:
        return 0


def test_the_documented_web_viewer_stays_on_loopback_and_the_documented_head_runs_against_it(tmp_path):
    viewer = documented("rerun --web-viewer")
    assert viewer[:4] == ["rerun", "--web-viewer", "--bind", "127.0.0.1"]
    grpc, web = free_port(), free_port()
    proc = subprocess.Popen([rerun_cli(), *viewer[1:], "--port", str(grpc), "--web-viewer-port", str(web)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
                            env={**os.environ, "BROWSER": "true"},  # no browser to open here
                            start_new_session=True)  # its own group: the wrapper's viewer child goes with it
    try:
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"  # as documented
        wait_until(lambda: page(url) == 200 or proc.poll() is not None, timeout=60, what="the web viewer's page")
        assert proc.poll() is None
        assert listening(web) == {"0100007F"} and listening(grpc) == {"0100007F"}  # 127.0.0.1, nothing else
        head = documented("clusterhead run")
        assert head[-2:] == ["--rerun", "connect"]
        argv = [sys.executable, "-m", "clusterhead.cli", *head[1:-1], f"connect:rerun+http://127.0.0.1:{grpc}/proxy",
                "--duration", "1"]
        argv[argv.index("room.toml")] = str(SCENE)
        argv[argv.index("tcp/127.0.0.1:7447")] = endpoint()
        run = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        assert "ticks" in run.stdout
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # the `rerun` script and the viewer binary it starts
        proc.wait(10)
        wait_until(lambda: not listening(web) and not listening(grpc), timeout=10, what="the viewer gone")
