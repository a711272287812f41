"""Starting and reaping the real processes of the e2e tests: the project's commands run as
`python -m MODULE ...` from the repository (so they import this checkout), and every process a
test started is stopped (SIGCONT for a frozen one, SIGTERM, then SIGKILL) before the test ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterable, Sequence

from clusterhead.offline.nodes import with_parent

REPO = Path(__file__).resolve().parents[2]


def python_env(extra: dict | None = None) -> dict:
    """This process's environment (PYTHONPATH included), unbuffered output, and `extra`."""
    return {**os.environ, "PYTHONUNBUFFERED": "1", **(extra or {})}


def run_module(module: str, *args, timeout: float = 120, env: dict | None = None, cwd: Path = REPO,
               **kw) -> subprocess.CompletedProcess:
    """`python -m module args...` to its end; text stdout and stderr captured; `env` is added to
    this process's environment, as for every function here."""
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=python_env(env), cwd=cwd, **kw)


def popen_module(module: str, *args, env: dict | None = None, cwd: Path = REPO, **kw) -> subprocess.Popen:
    """`python -m module args...` started; stdout and stderr are text pipes unless `kw` says otherwise."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    if kw["stdout"] is subprocess.PIPE or kw["stderr"] is subprocess.PIPE:
        kw.setdefault("text", True)
    return subprocess.Popen([sys.executable, "-m", module, *map(str, args)], env=python_env(env), cwd=cwd, **kw)


def start_logged(module: str, *args, log: Path, env: dict | None = None, prefix: Sequence[str] = (),
                 tied: bool = False, append: bool = False) -> subprocess.Popen:
    """`python -m module args...` (after `prefix`, a wrapper command), stdout and stderr to the file
    `log` (appended to with `append`), environment `python_env(env)`. `tied`: through the head's
    launcher (clusterhead.offline.nodes.with_parent), so the process dies with the test run even if the test
    never gets to reap it."""
    argv = [*prefix, sys.executable, "-m", module, *map(str, args)]
    with open(log, "ab" if append else "wb") as out:  # the child keeps its own copy of the handle
        return subprocess.Popen(with_parent(argv) if tied else argv, stdout=out, stderr=subprocess.STDOUT,
                                env=python_env(env), cwd=REPO)


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    """Stop one process (woken first if a test froze it with SIGSTOP); its exit status."""
    reap([proc], timeout)
    return proc.returncode


def reap(procs: Iterable[subprocess.Popen], timeout: float = 15.0) -> None:
    """SIGCONT and SIGTERM to every one still running, then SIGKILL to any not gone within `timeout` s."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            try:
                os.kill(p.pid, signal.SIGCONT)
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class LabnodeProcess:
    """`labnode ARGS...` in a child process, stderr to a log file, stdout a pipe; `stop()` reaps it."""

    def __init__(self, args: list[str], tmp_path: Path):
        self.stderr_path = tmp_path / f"node-{time.monotonic_ns()}.log"
        self._err = open(self.stderr_path, "wb")
        self.proc = popen_module("labnode", *args, stdout=subprocess.PIPE, stderr=self._err, text=False)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        stop(self.proc, timeout)
        self._err.close()
        return self.proc.returncode

    def log(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.stderr_path.read_text(errors="replace")


def _proc_entries() -> Iterable[Path]:
    return (d for d in Path("/proc").iterdir() if d.name.isdigit())


def labnode_pids() -> list[int]:
    """Every running `labnode run` process of this user (a test must leave none behind)."""
    out = []
    for d in _proc_entries():
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            mine = d.stat().st_uid == os.getuid()
        except OSError:
            continue
        if b"labnode" in cmd and b"run" in cmd and mine:
            out.append(int(d.name))
    return out


def children_of(pid: int) -> list[int]:
    """The pids whose parent is `pid`."""
    out = []
    for d in _proc_entries():
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(d.name))
    return out
