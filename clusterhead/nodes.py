"""The lab-node processes a replay starts: one `labnode run` per camera of a recorded session,
playing its video (`file:` source) and talking zenoh to the head over 127.0.0.1.

The head never imports `labnode`: it writes each node a node.toml (with `camnet.files.toml_value`,
the one TOML writer) and starts it as a process, as a lab PC would.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from camnet.files import toml_value
from recordings.session import Session


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class NodeProcess:
    """A started node: its process, its log and config files, and when fault injection killed it."""

    camera_id: str
    proc: subprocess.Popen
    log_path: Path
    config_path: Path
    killed_at: float | None = None  # time.time() of the SIGKILL


def node_toml(room: str, camera_id: str, video: Path, background: Path | None, connect: str, fps: float,
              ring_size: int) -> str:
    """The node.toml of one camera playing `video` (looping, paced at `fps` frames/s)."""
    lines = [f"room = {toml_value(room)}", f"connect = {toml_value([connect])}", f"ring_size = {int(ring_size)}",
             "", "[[camera]]", f"id = {toml_value(camera_id)}",
             f"source = {toml_value('file:' + video.resolve().as_posix())}",
             f"options = {toml_value({'loop': True, 'pace': True, 'fps': float(fps)})}"]
    if background is not None:
        lines.append(f"background = {toml_value(background.resolve().as_posix())}")
    return "\n".join(lines) + "\n"


def start_nodes(session: Session, room: str, connect: str, fps: float, workdir: Path, skip: Iterable[str] = (),
                nice: int = 0) -> dict[str, NodeProcess]:
    """One `labnode run` process per camera of the session (`file:` sources), logging to workdir.
    `nice` > 0 runs them at a lower CPU priority than the head, as if they had their own PCs."""
    skip = set(skip)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    out = {}
    ring = max(256, 2 * max(c.n_frames for c in session.cameras) + 64)
    for cam in session.cameras:
        if cam.camera_id in skip:
            continue
        cfg = workdir / f"node-{cam.camera_id}.toml"
        cfg.write_text(node_toml(room, cam.camera_id, cam.video, cam.background, connect, fps, ring))
        log_path = workdir / f"node-{cam.camera_id}.log"
        fh = open(log_path, "wb")
        argv = [sys.executable, "-m", "labnode", "--log-level", "warning", "run", "--config", str(cfg)]
        proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        if nice > 0:  # after the start: a preexec_fn is unsafe while other threads run
            os.setpriority(os.PRIO_PROCESS, proc.pid, nice)
        fh.close()
        out[cam.camera_id] = NodeProcess(cam.camera_id, proc, log_path, cfg)
    return out


def stop_nodes(nodes: dict[str, NodeProcess], timeout: float = 5.0) -> None:
    """SIGTERM every node still running, then SIGKILL the ones still there after `timeout` s."""
    for n in nodes.values():
        if n.proc.poll() is None:
            n.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for n in nodes.values():
        try:
            n.proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            n.proc.kill()
            n.proc.wait()


def last_log_line(node: NodeProcess) -> str:
    """The node's last log line (why it exited), or 'no output'."""
    last = node.log_path.read_text(errors="replace").strip().splitlines()[-1:]
    return last[0] if last else "no output"
