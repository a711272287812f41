"""Helpers for the lab-node tests: free loopback ports, node subprocesses, zenoh polling."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class NodeProcess:
    """``labnode run ...`` in a child process; stopped with SIGTERM on exit."""

    def __init__(self, args: list[str], tmp_path: Path):
        self.stderr_path = tmp_path / f"node-{time.monotonic_ns()}.log"
        self._err = open(self.stderr_path, "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "labnode", *args], cwd=REPO, env=env,
                                     stdout=subprocess.PIPE, stderr=self._err)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._err.close()
        return self.proc.returncode

    def log(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.stderr_path.read_text(errors="replace")


def wait_for(predicate, timeout: float = 15.0, interval: float = 0.05, what: str = "condition"):
    """Poll ``predicate`` until it returns a truthy value (returned) or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def alive_cameras(session, room: str) -> set[str]:
    from camnet.protocol import camera_id_from_key, liveliness_wildcard

    out = set()
    for reply in session.liveliness().get(liveliness_wildcard(room), timeout=1.0):
        if reply.ok is not None:
            out.add(camera_id_from_key(reply.ok.key_expr))
    return out


def get_one(session, key: str, payload: bytes | None = None, timeout: float = 2.0):
    """(ok_bytes or None, err_bytes or None) of the first reply to a query."""
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes(), None
        return None, reply.err.payload.to_bytes()
    return None, None
