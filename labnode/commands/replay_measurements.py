"""``labnode replay-measurements LOG... --connect EP``: serve measurement logs (``labnode run
--log-measurements``) as the live node served them: the same tokens, queries and bytes, with the
original timing (``--speed`` for faster), timestamps shifted by one whole-second constant so the run
happens now (``--shift S`` to choose it, ``--keep-timestamps`` for none). Until every log has
played (``--loop``: until Ctrl-C/SIGTERM). Exit codes: 0 after a clean end or stop, 2 for bad
input (a log with no measurement, a bad flag, a network that cannot be opened)."""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from dataclasses import replace
from pathlib import Path

import zenoh

from camnet.cli import on_stop_signals, positive_float
from camnet.errors import UserError
from camnet.flags import add_network_arguments, network_settings
from camnet.network import check_exposure, session_config
from labnode.commands.run import _zenoh_reason, add_room_argument
from labnode.mlog import SUFFIX, read_log
from labnode.node import Node, shifted_listen
from labnode.replay import Replay, ReplayError, ReplaySettings

log = logging.getLogger("labnode")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "replay-measurements", help="serve measurement logs as the live node did (no frames, no decoding)",
        description="Publish logged measurements with their original timing and answer queries from them. "
                    "LOG is a <camera>.jsonl file or a folder of them.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="measurement log files, or folders of <camera>.jsonl")
    add_room_argument(p)
    add_network_arguments(p, listen_example="tcp/127.0.0.1:7447", connect_example="tcp/127.0.0.1:7447")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="play X times as fast as logged (default 1)")
    stamps = p.add_mutually_exclusive_group()
    stamps.add_argument("--shift", type=int, default=None, metavar="S",
                        help="add S whole seconds to every timestamp (default: chosen so the run happens now; "
                             "give several processes of one run the same S)")
    stamps.add_argument("--keep-timestamps", action="store_true", help="publish the logged timestamps untouched")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C/SIGTERM)")
    p.add_argument("--ring-size", type=int, default=64, help="measurements kept per camera for queries (default 64)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--stats", action="store_true", help="print the replay's counters as JSON on exit")
    p.set_defaults(func=run)
    return p


def log_files(items: list[str]) -> list[Path]:
    """The log files named, folders expanded to their *.jsonl; one line for a missing path."""
    out: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob(f"*{SUFFIX}"))
            if not found:
                raise UserError(f"holds no *{SUFFIX} measurement log", source=item)
            out.extend(found)
        elif path.is_file():
            out.append(path)
        else:
            raise UserError("no such file or folder", source=item)
    return out


def _settings(args):
    positive_float(args.speed, "--speed")
    if args.duration is not None:
        positive_float(args.duration, "--duration")
    try:
        return ReplaySettings(speed=args.speed, shift=args.shift, keep_timestamps=args.keep_timestamps,
                              loop=args.loop, ring_size=args.ring_size, room=args.room)
    except ReplayError as exc:
        flag = {"speed": "--speed", "ring_size": "--ring-size"}.get(str(exc).split()[0], "--room")
        raise UserError(str(exc), field=flag) from None
    except ValueError as exc:  # a bad room name
        raise UserError(str(exc), field="--room") from None


def run(args) -> int:
    settings = _settings(args)
    net = network_settings(args)
    if not net.has_endpoint:
        raise UserError("give --connect ENDPOINT of the head (e.g. tcp/127.0.0.1:7447) and/or --listen",
                        field="--connect")
    logs = [read_log(p) for p in log_files(args.logs)]
    warning = check_exposure(net)
    if warning:
        log.warning("%s", warning)
    sessions = _Sessions(net, logs, args.room)
    stop = threading.Event()
    with on_stop_signals(lambda _signum: stop.set()):
        try:
            try:
                replay = Replay(logs, settings, sessions.for_camera if net.keys else sessions.shared()).start()
            except ReplayError as exc:
                raise UserError(str(exc), field="--shift") from None
            _serve(replay, stop, args.duration)
            replay.stop()
        finally:
            sessions.close()
    if args.stats:
        print(json.dumps(replay.stats(), indent=1))
    return 0


class _Sessions:
    """One zenoh session for every camera, or with keys one per camera with its own identity
    (listen ports moved by the camera's position, as `labnode run` does)."""

    def __init__(self, net, logs, room: str | None):
        self.net, self.order = net, [lg.camera_id for lg in logs]
        self.open: list = []
        if net.keys is not None:
            for lg in logs:  # every identity checked before anything is opened
                Node.check_identity(net.keys, room or lg.room, lg.camera_id)

    def _open(self, settings, identity: str):
        try:
            session = zenoh.open(session_config(settings, identity))
        except Exception as exc:  # port in use, an address this machine does not have
            raise UserError(f"cannot open the zenoh session: {_zenoh_reason(exc)}",
                            field="--connect/--listen") from None
        self.open.append(session)
        return session

    def shared(self):
        return self._open(self.net, "")

    def for_camera(self, camera_id: str):
        i = self.order.index(camera_id)
        return self._open(replace(self.net, listen=shifted_listen(self.net.listen, i)), camera_id)

    def close(self) -> None:
        for session in self.open:
            session.close()


def _serve(replay, stop: threading.Event, duration: float | None) -> None:
    deadline = None if duration is None else time.monotonic() + duration
    while not stop.wait(0.2):
        if replay.wait(0):
            log.info("every log has played (%d measurements); exiting", replay.published)
            return
        if deadline is not None and time.monotonic() >= deadline:
            return
