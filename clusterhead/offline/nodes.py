"""The lab-node processes a replay starts: one `labnode run` per camera of a recorded session,
playing its video (`file:` source) and talking zenoh to the head over 127.0.0.1.

The head never imports `labnode`: it writes each node a node.toml (with `camnet.files.toml_value`,
the one TOML writer) and starts it as a process, as a lab PC would.

The nodes die with the process that started them, whatever kills it: each is started through a
tiny launcher that asks the kernel for a parent-death signal (`PR_SET_PDEATHSIG`: SIGKILL when
the starting thread ends; it survives `execve`) before it becomes `labnode`; a `preexec_fn` would
do the same but is unsafe with threads running. Their files live in one folder per replay under
`workdir_root()`; a replay killed before it could remove its own is cleaned by the next one.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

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


LAUNCHER = (
    "import ctypes, os, signal, sys\n"
    "libc = ctypes.CDLL(None, use_errno=True)\n"
    "if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:\n"  # 1: PR_SET_PDEATHSIG
    "    sys.exit('cannot set the parent-death signal: errno %d' % ctypes.get_errno())\n"
    "if os.getppid() != int(sys.argv[1]):\n"  # the parent died before prctl: nobody would kill us
    "    sys.exit(1)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)
"""`python -S -c LAUNCHER PARENT_PID PROGRAM ARGS...`: die with the parent, then become PROGRAM."""


def with_parent(argv: list[str]) -> list[str]:
    """`argv` run through the launcher: the process gets SIGKILL when this process's starting thread ends."""
    return [sys.executable, "-S", "-c", LAUNCHER, str(os.getpid()), *argv]


def workdir_root() -> Path:
    """The one folder that holds every replay's node files (per user, under the temp folder)."""
    return Path(tempfile.gettempdir()) / f"camnet-replay-{os.getuid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_workdirs(root: Path | None = None) -> list[Path]:
    """Remove the node folders of replays that are gone (killed before they could); returns them."""
    root = root or workdir_root()
    removed = []
    if not root.is_dir():
        return removed
    for d in root.iterdir():
        if d.is_dir() and d.name.isdigit() and int(d.name) != os.getpid() and not _pid_alive(int(d.name)):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def make_workdir(root: Path | None = None) -> Path:
    """This process's node folder (`root/<pid>`, empty), after removing the folders of dead replays."""
    root = root or workdir_root()
    clean_stale_workdirs(root)
    d = root / str(os.getpid())
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True, mode=0o700)
    return d


def node_toml(room: str, camera_id: str, video: Path, background: Path | None, connect: str, fps: float,
              ring_size: int, keys: Path | None = None, log_measurements: Path | None = None) -> str:
    """The node.toml of one camera playing `video` (looping, paced at `fps` frames/s); with `keys`
    the node opens its link as that camera's identity in the lab's keys folder; with
    `log_measurements` it logs what it publishes there (`labnode run --log-measurements`)."""
    lines = [f"room = {toml_value(room)}", f"connect = {toml_value([connect])}", f"ring_size = {int(ring_size)}"]
    if keys is not None:
        lines.append(f"keys = {toml_value(Path(keys).resolve().as_posix())}")
    if log_measurements is not None:
        lines.append(f"log_measurements = {toml_value(Path(log_measurements).resolve().as_posix())}")
    lines += ["", "[[camera]]", f"id = {toml_value(camera_id)}",
             f"source = {toml_value('file:' + video.resolve().as_posix())}",
             f"options = {toml_value({'loop': True, 'pace': True, 'fps': float(fps)})}"]
    if background is not None:
        lines.append(f"background = {toml_value(background.resolve().as_posix())}")
    return "\n".join(lines) + "\n"


def start_nodes(session: Session, room: str, connect: str, fps: float, workdir: Path, skip: Iterable[str] = (),
                nice: int = 0, keys: Path | None = None) -> dict[str, NodeProcess]:
    """One `labnode run` process per camera of the session (`file:` sources), logging to workdir,
    each killed by the kernel if this process dies first (call it from the thread that outlives
    them: the main thread). `nice` > 0 runs them at a lower CPU priority than the head, as if they
    had their own PCs; `keys`: the lab's keys folder (mutual TLS, each node its camera's identity)."""
    skip = set(skip)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    out = {}
    ring = max(256, 2 * max(c.n_frames for c in session.cameras) + 64)
    for cam in session.cameras:
        if cam.camera_id in skip:
            continue
        cfg = workdir / f"node-{cam.camera_id}.toml"
        cfg.write_text(node_toml(room, cam.camera_id, cam.video, cam.background, connect, fps, ring, keys))
        log_path = workdir / f"node-{cam.camera_id}.log"
        fh = open(log_path, "wb")
        argv = with_parent([sys.executable, "-m", "labnode", "--log-level", "warning", "run", "--config", str(cfg)])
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


def start_log_nodes(logs: Sequence[Path], connect: str, workdir: Path, *, processes: int = 1,
                    shift: int | None = None, extra: Sequence[str] = (), nice: int = 0) -> dict[str, NodeProcess]:
    """`labnode replay-measurements` serving measurement logs (`labnode.mlog`), the cameras dealt
    round-robin over `processes` processes, each killed with this process as `start_nodes`'s are.
    `shift`: the whole seconds every process adds to the logged timestamps (one value keeps them in
    step; None: each chooses its own); `nice` as `start_nodes`'s. Keyed by the first camera's log
    stem of each process."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    groups = [list(logs[i::processes]) for i in range(max(1, min(processes, len(logs))))]
    out = {}
    for i, group in enumerate(groups):
        log_path = workdir / f"log-node-{i}.log"
        argv = [sys.executable, "-m", "labnode", "--log-level", "warning", "replay-measurements",
                *map(str, group), "--connect", connect, *(("--shift", str(shift)) if shift is not None else ()),
                *extra]
        with open(log_path, "wb") as fh:
            proc = subprocess.Popen(with_parent(argv), stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True)
        if nice > 0:
            os.setpriority(os.PRIO_PROCESS, proc.pid, os.getpriority(os.PRIO_PROCESS, 0) + nice)
        out[Path(group[0]).stem] = NodeProcess(Path(group[0]).stem, proc, log_path, Path(group[0]))
    return out
