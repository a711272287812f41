"""`clusterhead replay LOGS --scene SCENE`: a live run again, from its measurement logs.

The logs (`labnode run --log-measurements DIR`, `labnode.mlog`: `<camera>.jsonl`, one wire payload
per line) are served by real `labnode replay-measurements` processes with their logged timing,
under the scene's room, and a live head (`clusterhead.live.loop.main`, the head `clusterhead run`
runs) selects, queries and localizes from them until every log has played. The replaying process
reads and checks the logs (a log it refuses ends the replay with its one line) and shifts their
timestamps by whole seconds so that the run happens now. A session folder (videos and ground
truth) is `clusterhead.offline.replay`'s; `input_kind` tells the two apart.
"""

from __future__ import annotations

import shutil
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from camnet.errors import UserError
from camnet.network import zenoh_config
from camnet.scene import Scene
from clusterhead.core.planning import HeadConfig
from clusterhead.live import loop as live
from clusterhead.live.summary import LiveSummary
from clusterhead.offline.nodes import free_port, last_log_line, make_workdir, start_log_nodes, stop_nodes
from recordings.session import SESSION_FILE

SUFFIX = ".jsonl"  # a measurement log's name: <camera>.jsonl (labnode.mlog, which the head may not import)


def input_kind(path: str | Path) -> str:
    """"session" for a session folder (its session.toml), "measurements" for a `<camera>.jsonl` or a
    folder of them; else one line naming the path."""
    p = Path(path)
    if p.is_dir() and (p / SESSION_FILE).is_file():
        return "session"
    if (p.is_file() and p.suffix == SUFFIX) or (p.is_dir() and any(p.glob(f"*{SUFFIX}"))):
        return "measurements"
    if not p.exists():
        raise UserError("no such session folder or measurement log", source=str(path))
    raise UserError(f"is neither a session (a folder holding {SESSION_FILE}) nor a measurement log (a "
                    f"<camera>{SUFFIX}, or a folder of them, from labnode run --log-measurements)", source=str(path))


def log_paths(path: str | Path, scene: Scene) -> list[Path]:
    """The logs of `path` (a file, or a folder's *.jsonl), each named after a camera of the scene."""
    p = Path(path)
    paths = sorted(p.glob(f"*{SUFFIX}")) if p.is_dir() else [p]
    for log in paths:
        if log.stem not in scene.camera_ids:
            raise UserError(f"is the log of camera {log.stem!r}, which the scene {scene.source or ''} does not have "
                            f"(its cameras: {', '.join(scene.camera_ids)})", source=str(log))
    return paths


@dataclass(frozen=True)
class LogReplayResult:
    """What the head did over the logs; `as_dict()` is the `--json` report."""

    logs: tuple[str, ...]
    cameras: tuple[str, ...]
    summary: LiveSummary

    def as_dict(self) -> dict:
        return {"kind": "measurements", "logs": list(self.logs), "cameras": list(self.cameras),
                "summary": self.summary.as_dict()}


def replay_logs(paths: Sequence[Path], scene: Scene, config: HeadConfig, *, rate: float, rerun: str | None = None,
                listen: str | None = None) -> LogReplayResult:
    """Serve the logs through a replay-measurements process to a live head until they have played."""
    listen = listen or f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh_config(listen=[listen])
    workdir = make_workdir()
    stop = threading.Event()
    try:
        nodes = start_log_nodes(list(paths), listen, workdir, extra=("--room", scene.room.name))

        def when_played() -> None:  # the replaying process exits once every log has played
            while not stop.wait(0.2):
                if all(n.proc.poll() is not None for n in nodes.values()):
                    stop.set()

        watcher = threading.Thread(target=when_played, name="logs-played", daemon=True)
        watcher.start()
        try:
            summary = live.main(conf, scene, config, rate=rate, rerun=rerun, stop=stop, endpoints=(listen,))
        finally:
            stop.set()
            watcher.join(2.0)
            stop_nodes(nodes)
        refused = [n for n in nodes.values() if n.proc.returncode not in (0, None, -15)]
        if refused:
            raise UserError(f"labnode replay-measurements refused them: {last_log_line(refused[0])}",
                            source=", ".join(map(str, paths)))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return LogReplayResult(tuple(map(str, paths)), tuple(p.stem for p in paths), summary)
