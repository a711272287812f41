"""``labnode`` command line: run a node, list cameras, query a node, record (if installed)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import logging
import signal
import sys
import threading
import time

from clusterhead.errors import UserError, run_cli

from labnode._version import __version__
from labnode import protocol as P

log = logging.getLogger("labnode")


def _add_network_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--room", default=None, help="room name, the key-expression prefix camnet/<room>/ (default: lab)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    p.add_argument("--multicast-scouting", action="store_true", default=None,
                   help="turn zenoh multicast scouting on (off by default)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="labnode", description="camnet lab node: cameras -> scan-line -> zenoh")
    parser.add_argument("--version", action="version", version=f"labnode {__version__}")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="serve one or more cameras over zenoh",
                         description="Serve cameras: give --camera ID --source URI pairs (repeatable) or --config node.toml.")
    run.add_argument("--config", metavar="node.toml", help="cameras and network settings from a TOML file")
    run.add_argument("--camera", action="append", default=[], metavar="ID", help="camera id (pairs with --source)")
    run.add_argument("--source", action="append", default=[], metavar="URI",
                     help="file:PATH, v4l2:/dev/videoN, v4l2:serial=XXXX, aravis:DEVICE-ID or dc1394:guid=0xGUID")
    _add_network_args(run)
    run.add_argument("--loop", action="store_true", help="file: sources start again at the end")
    run.add_argument("--no-pace", action="store_true", help="file: sources run as fast as possible")
    run.add_argument("--ring-size", type=int, default=None, help="measurements kept per camera for queries (default 64)")
    run.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    run.add_argument("--stats", action="store_true", help="print per-camera counters as JSON on exit")
    run.add_argument("--report-every", type=float, default=60.0, metavar="S",
                     help="log each camera's frame rate, seen ratio and failures every S seconds (0 = never)")
    run.set_defaults(func=cmd_run)

    lc = sub.add_parser("list-cameras", help="list USB video devices (GenICam with --aravis, FireWire with --firewire)")
    lc.add_argument("--json", action="store_true", help="machine-readable output")
    lc.add_argument("--aravis", action="store_true", help="also list cameras Aravis sees")
    lc.add_argument("--fake", action="store_true", help="include Aravis's fake camera (with --aravis)")
    lc.add_argument("--firewire", action="store_true", help="also list FireWire (IIDC) cameras libdc1394 sees")
    lc.add_argument("--sysfs", default="/sys", help=argparse.SUPPRESS)
    lc.set_defaults(func=cmd_list_cameras)

    q = sub.add_parser("query", help="ask a running node for a camera's measurement or info")
    q.add_argument("--camera", required=True, metavar="ID", help="camera id, or * for every camera")
    q.add_argument("--info", action="store_true", help="ask for NodeInfo instead of a measurement")
    q.add_argument("--timestamp", type=float, default=None, help="measurement nearest this time.time() [s]")
    q.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    _add_network_args(q)
    q.set_defaults(func=cmd_query)

    if importlib.util.find_spec("labnode.record") is not None:
        try:
            importlib.import_module("labnode.record").register(sub)
        except Exception as exc:  # noqa: BLE001 - a broken add-on must not disable `labnode run`
            print(f"warning: labnode record unavailable: {exc}", file=sys.stderr)
    return parser


# --------------------------------------------------------------------------- run


def node_config_from_args(args):
    from labnode.node import CameraSpec, NodeConfig, load_node_config
    from labnode.sources import check_source_uri

    overrides = {}
    if args.room is not None:
        overrides["room"] = args.room
    if args.connect:
        overrides["connect"] = tuple(args.connect)
    if args.listen:
        overrides["listen"] = tuple(args.listen)
    if args.multicast_scouting:
        overrides["multicast_scouting"] = True
    if args.ring_size is not None:
        overrides["ring_size"] = args.ring_size
    file_opts = {}
    if args.loop:
        file_opts["loop"] = True
    if args.no_pace:
        file_opts["pace"] = False

    if args.config:
        if args.camera or args.source:
            raise UserError("give either --config or --camera/--source pairs, not both", field="--config")
        cfg = load_node_config(args.config, overrides=overrides)
        if file_opts:
            from dataclasses import replace

            cams = tuple(replace(c, source_options={**file_opts, **c.source_options}) if c.source.startswith("file:") else c
                         for c in cfg.cameras)
            cfg = replace(cfg, cameras=cams)
        return cfg
    if not args.camera:
        raise UserError("give --camera ID --source URI (repeatable) or --config node.toml", field="--camera")
    if len(args.camera) != len(args.source):
        raise UserError(f"{len(args.camera)} --camera but {len(args.source)} --source: give them in pairs",
                        field="--source")
    cams = []
    for cam, uri in zip(args.camera, args.source):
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


def cmd_run(args) -> int:
    import cv2

    from labnode.node import Node

    cfg = node_config_from_args(args)
    if not cfg.connect and not cfg.listen:
        raise UserError("no zenoh endpoint: give --listen (e.g. tcp/0.0.0.0:7447) and/or --connect "
                        "(e.g. tcp/<cluster-head>:7447)", field="--listen")
    cv2.setNumThreads(1)  # one camera per thread; OpenCV's own pool only adds contention here
    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("received %s, shutting down", signal.Signals(signum).name)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = Node(cfg)
    try:
        try:
            node.start()
        except P.ProtocolError as exc:
            raise UserError(str(exc), field="--connect/--listen") from None
        except ValueError as exc:  # a camera's own settings, e.g. an unreadable background image
            raise UserError(str(exc)) from None
        except Exception as exc:  # zenoh cannot bind/listen: port in use, bad address
            raise UserError(f"cannot open the zenoh session: {_zenoh_reason(exc)}", field="--connect/--listen") from None
        deadline = None if args.duration is None else time.monotonic() + args.duration
        report = _Reporter(node, args.report_every)
        while not stop.is_set():
            if node.wait(timeout=0.2):
                log.info("every source has ended; exiting")
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            report.maybe()
    finally:
        node.stop()
        for s, h in old.items():
            signal.signal(s, h)
    if args.stats:
        print(json.dumps(node.stats(), indent=1))
    refused = [f"camera {cam}: {w.config_error}" for cam, w in node.workers.items() if w.config_error]
    if refused:
        raise UserError("; ".join(refused), field="--source")
    return 0


class _Reporter:
    """Periodic one-line health log per camera (what a lab reads in journalctl)."""

    def __init__(self, node, every_s: float):
        self.node, self.every = node, every_s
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
            log.info("camera %s: %.1f fps, target seen in %d%% of frames, %s, %d source failure(s), "
                     "%d malformed queries in total", cam, frames / dt, 100 * seen // max(1, frames),
                     st["source_state"], st["source_failures"], st["malformed_queries"])
        self.last_t, self.last = now, stats


def _zenoh_reason(exc: BaseException) -> str:
    """zenoh's message without the Rust source locations it appends."""
    import re

    return re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", str(exc)).strip(" .[]") or type(exc).__name__


# --------------------------------------------------------------------------- list-cameras


def cmd_list_cameras(args) -> int:
    from labnode.sources import list_aravis_devices, list_cameras

    cams = list_cameras(args.sysfs)
    arv = list_aravis_devices(include_fake=args.fake) if args.aravis else []
    fw = importlib.import_module("labnode.firewire").list_firewire_cameras() if args.firewire else None
    if args.json:
        out = {"usb": [dict(c.__dict__, video_nodes=list(c.video_nodes), uri=c.uri) for c in cams],
               "aravis": [{"device_id": d, "uri": f"aravis:{d}"} for d in arv]}
        if fw is not None:
            out["firewire"] = fw.as_json()
        print(json.dumps(out, indent=1))
        return 0
    if not cams:
        print("no USB video devices found (nothing under /sys/class/video4linux and no UVC device on the USB bus)")
    for c in cams:
        nodes = ", ".join(c.video_nodes) or "no /dev/video node (driver not bound?)"
        print(f"{c.vendor_id}:{c.product_id}  {c.manufacturer} {c.product}".rstrip())
        print(f"    serial: {c.serial or '(none)'}   bus path: {c.bus_path}   device: {nodes}")
        if c.uri:
            print(f"    source: {c.uri}")
    if args.aravis:
        if not arv:
            print("no GenICam camera found by Aravis")
        for d in arv:
            print(f"GenICam {d}\n    source: aravis:{d}")
    if fw is not None:
        print(fw.text())
    return 0


# --------------------------------------------------------------------------- query


def cmd_query(args) -> int:
    import zenoh

    room = args.room or "lab"
    if not args.connect and not args.listen:
        raise UserError("give --connect ENDPOINT of the node (e.g. tcp/127.0.0.1:7447)", field="--connect")
    if not args.timeout > 0:
        raise UserError(f"must be > 0, got {args.timeout}", field="--timeout")
    try:
        if args.camera == "*":
            key = P.info_wildcard(room) if args.info else P.query_wildcard(room)
        else:
            key = P.info_key(room, args.camera) if args.info else P.query_key(room, args.camera)
        conf = P.zenoh_config(args.connect, args.listen, bool(args.multicast_scouting))
        payload = None if args.info else P.MeasurementRequest(timestamp=args.timestamp).to_bytes()
    except P.ProtocolError as exc:
        raise UserError(str(exc)) from None
    n = 0
    with zenoh.open(conf) as session:
        for reply in session.get(key, payload=payload, timeout=args.timeout):
            if reply.ok is not None:
                print(reply.ok.payload.to_bytes().decode())
                n += 1
            else:
                print(f"error reply: {reply.err.payload.to_bytes().decode()}", file=sys.stderr)
    if n == 0:
        print(f"no reply on {key} within {args.timeout} s", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------- entry point


def _main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return int(args.func(args) or 0)


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
