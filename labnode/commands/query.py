"""``labnode query``: ask running nodes for a camera's measurement (latest, or nearest a time) or
its NodeInfo, and print the JSON replies (error replies to stderr; exit code 1 if nobody answered)."""

from __future__ import annotations

import argparse
import sys

from camnet import protocol as P
from camnet.errors import UserError
from camnet.flags import add_network_arguments, network_settings
from labnode.commands.run import add_room_argument, refuse_keys


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("query", help="ask a running node for a camera's measurement or info")
    p.add_argument("--camera", required=True, metavar="ID", help="camera id, or * for every camera")
    p.add_argument("--info", action="store_true", help="ask for NodeInfo instead of a measurement")
    p.add_argument("--timestamp", type=float, default=None, help="measurement nearest this time.time() [s]")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    add_room_argument(p)
    add_network_arguments(p, connect_example="tcp/192.168.1.10:7447", listen_example="tcp/0.0.0.0:7447")
    p.set_defaults(func=run)
    return p


def _key(room: str, camera: str, info: bool) -> str:
    if camera == "*":
        return P.info_wildcard(room) if info else P.query_wildcard(room)
    return P.info_key(room, camera) if info else P.query_key(room, camera)


def run(args) -> int:
    import zenoh

    from camnet.network import zenoh_config

    refuse_keys(args)
    room = args.room or "lab"
    net = network_settings(args)
    if not net.connect and not net.listen:
        raise UserError("give --connect ENDPOINT of the node (e.g. tcp/127.0.0.1:7447)", field="--connect")
    if not args.timeout > 0:
        raise UserError(f"must be > 0, got {args.timeout}", field="--timeout")
    try:
        key = _key(room, args.camera, args.info)
        conf = zenoh_config(list(net.connect), list(net.listen), net.multicast_scouting)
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
