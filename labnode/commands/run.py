"""``labnode run``: serve cameras over zenoh until Ctrl-C/SIGTERM, ``--duration`` or every source's end.

Cameras come from ``--camera ID --source URI`` pairs or ``--config node.toml``; ``--room``, the
network flags (camnet.flags: endpoints, ``--keys``, ``--insecure``) and ``--log-measurements``
override the file. Exit codes (docs/labnode.md): 0 after a clean shutdown (SIGINT and SIGTERM are
the normal way to stop a service), 2 (one line) for bad input, unusable keys, a network that
cannot be opened, or a camera whose settings can never work (the node exits as soon as every
camera has stopped on its settings).
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import cv2

from camnet import protocol as P
from camnet.cli import nonnegative_float, on_stop_signals, positive_float
from camnet.errors import PermanentError, UserError
from camnet.fields import check_number
from camnet.flags import NETWORK_FLAGS, add_network_arguments, network_settings
from camnet.network import SETTINGS, NetworkError
from labnode.config import NETWORK_WORDS
from labnode.node import CameraSpec, Node, NodeConfig, SourceOpenError, load_node_config
from labnode.sources import check_source_uri

log = logging.getLogger("labnode")


def add_room_argument(p: argparse.ArgumentParser) -> None:
    """--room, spelled the same by `run` and `query`."""
    p.add_argument("--room", default=None, help="room name, the key-expression prefix camnet/<room>/ (default: lab)")


RING_FLAG_RANGE = (1, 100_000)  # the same as node.toml's ring_size


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="serve one or more cameras over zenoh",
                              description="Serve cameras: give --camera ID --source URI pairs (repeatable) or "
                                          "--config node.toml.")
    p.add_argument("--config", metavar="node.toml", help="cameras and network settings from a TOML file")
    p.add_argument("--camera", action="append", default=[], metavar="ID", help="camera id (pairs with --source)")
    p.add_argument("--source", action="append", default=[], metavar="URI",
                   help="file:PATH, v4l2:/dev/videoN, v4l2:serial=XXXX, aravis:DEVICE-ID or dc1394:guid=0xGUID")
    add_room_argument(p)
    add_network_arguments(p, listen_example="tcp/0.0.0.0:7447", connect_example="tcp/192.168.1.10:7447")
    p.add_argument("--loop", action="store_true", help="file: sources start again at the end")
    p.add_argument("--no-pace", action="store_true", help="file: sources run as fast as possible")
    p.add_argument("--ring-size", type=int, default=None, help="measurements kept per camera for queries (default 64)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--stats", action="store_true", help="print per-camera counters as JSON on exit")
    p.add_argument("--report-every", type=float, default=60.0, metavar="S",
                   help="log each camera's frame rate, seen ratio and failures every S seconds (0 = never)")
    p.add_argument("--log-measurements", metavar="DIR", default=None,
                   help="append every published payload to DIR/<camera>.jsonl (for labnode replay-measurements)")
    p.set_defaults(func=run)
    return p


def _overrides(args) -> dict:
    """The flags that override node.toml's top-level settings, as NodeConfig fields."""
    net = network_settings(args)
    out: dict = {}
    if args.room is not None:
        out["room"] = args.room
    if net.connect:
        out["connect"] = net.connect
    if net.listen:
        out["listen"] = net.listen
    if net.multicast_scouting:
        out["multicast_scouting"] = True
    if net.keys is not None:
        out["keys"] = net.keys
    if net.insecure:
        out["insecure"] = True
    if net.mode == "client":
        out["client"] = True
    if args.ring_size is not None:
        lo, hi = RING_FLAG_RANGE
        out["ring_size"] = check_number(args.ring_size, field="--ring-size", integer=True, minimum=lo, maximum=hi)
    if args.log_measurements:
        out["log_measurements"] = Path(args.log_measurements)
    return out


def check_numbers(args) -> None:
    """The numeric flags of `run`: finite and in range, or one line naming the flag."""
    if args.duration is not None:
        positive_float(args.duration, "--duration")
    nonnegative_float(args.report_every, "--report-every")


def _file_options(args) -> dict:
    out: dict = {}
    if args.loop:
        out["loop"] = True
    if args.no_pace:
        out["pace"] = False
    return out


def node_config_from_args(args):
    """The NodeConfig the flags describe, or one line naming the bad flag."""
    check_numbers(args)
    if getattr(args, "room", None) is not None:
        try:
            P.validate_name(args.room, "room")
        except P.ProtocolError as exc:
            raise UserError(str(exc), field="--room") from None
    overrides, file_opts = {**_overrides(args), "network_words": network_words(args)}, _file_options(args)
    if args.config:
        if args.camera or args.source:
            raise UserError("give either --config or --camera/--source pairs, not both", field="--config")
        cfg = load_node_config(args.config, overrides=overrides)
        if file_opts:
            cams = tuple(replace(c, source_options={**file_opts, **c.source_options}) if c.source.startswith("file:")
                         else c for c in cfg.cameras)
            cfg = replace(cfg, cameras=cams)
        return cfg
    if not args.camera:
        raise UserError("give --camera ID --source URI (repeatable) or --config node.toml", field="--camera")
    if len(args.camera) != len(args.source):
        raise UserError(f"{len(args.camera)} --camera but {len(args.source)} --source: give them in pairs",
                        field="--source")
    cams = []
    for cam, uri in zip(args.camera, args.source):
        try:
            P.validate_name(cam, "camera id")  # named by the flag alone: the id may hold a newline
        except P.ProtocolError as exc:
            raise UserError(str(exc), field="--camera") from None
        opts = dict(file_opts) if uri.startswith("file:") else {}
        try:
            check_source_uri(uri, **opts)
            cams.append(CameraSpec(cam, uri, opts))
        except ValueError as exc:
            raise UserError(str(exc), field=f"--camera {cam}") from None
    try:
        return NodeConfig(cameras=tuple(cams), **overrides)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def network_words(args) -> dict[str, str]:
    """How this run's user gave each network setting: its flag, or with --config the node.toml key
    (labnode.config.NETWORK_WORDS) unless a flag overrode it."""
    if not args.config:
        return dict(NETWORK_FLAGS)
    flags = _overrides(args)
    return {s: NETWORK_FLAGS[s] if s in flags else NETWORK_WORDS.get(s, s) for s in SETTINGS}


def _start(node, args) -> None:
    """Start the node, its errors as one line naming the flag (or node.toml's file and key)."""
    try:
        node.start()
    except NetworkError as exc:  # an exposed link, said as the user gave the setting
        from_file = args.config and exc.setting not in _overrides(args)
        raise exc.in_words(network_words(args), source=args.config if from_file else None) from None
    except UserError:  # keys, a measurement log: they name their file or flag
        raise
    except SourceOpenError as exc:  # a camera that is not there: named with its source, nothing announced
        raise UserError(str(exc), source=args.config or None, field=None if args.config else "--source") from None
    except P.ProtocolError as exc:
        raise UserError(str(exc), field="--connect/--listen") from None
    except PermanentError as exc:  # a camera's own settings, e.g. an unreadable background image
        raise UserError(str(exc)) from None
    except Exception as exc:  # zenoh cannot bind/listen: port in use, bad address
        raise UserError(f"cannot open the zenoh session: {_zenoh_reason(exc)}", field="--connect/--listen") from None


def _serve(node, stop: threading.Event, duration: float | None, report_every: float) -> None:
    deadline = None if duration is None else time.monotonic() + duration
    report = Reporter(node, report_every)
    while not stop.is_set():
        if node.wait(timeout=0.2):
            if len(node.refused()) == len(node.workers):
                log.error("every camera has stopped on its settings; exiting")
            else:
                log.info("every source has ended; exiting")
            break
        if deadline is not None and time.monotonic() >= deadline:
            break
        report.maybe()


def run(args) -> int:
    cfg = node_config_from_args(args)
    if not cfg.connect and not cfg.listen:
        raise UserError("no zenoh endpoint: give --listen (e.g. tcp/0.0.0.0:7447) and/or --connect "
                        "(e.g. tcp/<cluster-head>:7447)", field="--listen")
    cv2.setNumThreads(1)  # one camera per thread; OpenCV's own pool only adds contention here
    stop = threading.Event()

    def on_signal(signum: int) -> None:
        log.info("received %s, shutting down", signal.Signals(signum).name)
        stop.set()

    node = Node(cfg)
    with on_stop_signals(on_signal):
        try:
            _start(node, args)
            _serve(node, stop, args.duration, args.report_every)
        finally:
            node.stop()
    if args.stats:
        print(json.dumps(node.stats(), indent=1))
    refused = [f"camera {cam}: {w.config_error}" for cam, w in node.workers.items() if w.config_error]
    if refused:
        raise UserError("; ".join(refused), field="--source")
    return 0


class Reporter:
    """Periodic one-line health log per camera (what a lab reads in journalctl)."""

    def __init__(self, node, every_s: float):
        self.node, self.every = node, every_s  # s between lines, 0 = never
        self.last_t = time.monotonic()
        self.last = node.stats()

    def maybe(self) -> None:
        if self.every <= 0 or time.monotonic() - self.last_t < self.every:
            return
        now, stats = time.monotonic(), self.node.stats()
        dt = now - self.last_t
        for cam, st in stats.items():
            prev = self.last.get(cam, {})
            frames = st["frames"] - prev.get("frames", 0)
            seen = st["seen"] - prev.get("seen", 0)
            blind = " BLIND (flat or dark frames)," if st["blind"] else ""
            log.info("camera %s: %.1f fps,%s target seen in %d%% of frames, %s, %d source failure(s), "
                     "%d malformed queries in total", cam, frames / dt, blind, 100 * seen // max(1, frames),
                     st["source_state"], st["source_failures"], st["malformed_queries"])
        self.last_t, self.last = now, stats


def _zenoh_reason(exc: BaseException) -> str:
    """zenoh's message without the Rust source locations it appends."""
    return re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", str(exc)).strip(" .[]") or type(exc).__name__
