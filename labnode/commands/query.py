"""``labnode query``: ask running nodes for a camera's measurement (latest, or nearest a time), its
NodeInfo or its clock, and print the JSON replies (error replies to stderr). With ``--keys`` it
speaks as a read-only observer (``--identity``, default ``observer``). Exit code 0 when someone
answered, 1 if nobody did, 2 for bad input."""

from __future__ import annotations

import argparse
import sys

import zenoh

from camnet import protocol as P
from camnet.errors import UserError
from camnet.cli import positive_float
from camnet.flags import add_network_arguments, network_settings
from camnet.network import check_exposure, session_config
from labnode.commands.run import add_room_argument


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("query", help="ask a running node for a camera's measurement or info")
    p.add_argument("--camera", required=True, metavar="ID", help="camera id, or * for every camera")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--info", action="store_true", help="ask for NodeInfo instead of a measurement")
    what.add_argument("--clock", action="store_true", help="ask for the node's clock (a ClockReply)")
    p.add_argument("--timestamp", type=float, default=None, help="measurement nearest this time.time() [s]")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    add_room_argument(p)
    add_network_arguments(p, connect_example="tcp/192.168.1.10:7447", listen_example="tcp/0.0.0.0:7447")
    p.add_argument("--identity", default="observer", metavar="NAME",
                   help="with --keys: the identity to speak as (an observer's name; default observer)")
    p.set_defaults(func=run)
    return p


def _key(room: str, camera: str, leaf: str) -> str:
    if camera == "*":
        if leaf == "clock":
            raise UserError("ask one camera's clock at a time (a clock exchange is between two clocks)",
                            field="--camera")
        return P.info_wildcard(room) if leaf == "info" else P.query_wildcard(room)
    return {"info": P.info_key, "clock": P.clock_key, "query": P.query_key}[leaf](room, camera)


def run(args) -> int:
    room = args.room or "lab"
    net = network_settings(args)
    if not net.connect and not net.listen:
        raise UserError("give --connect ENDPOINT of the node (e.g. tcp/127.0.0.1:7447)", field="--connect")
    positive_float(args.timeout, "--timeout")
    leaf = "info" if args.info else "clock" if args.clock else "query"
    for flag, name, what in (("--room", room, "room"), ("--camera", args.camera, "camera id")):
        if name != "*":
            try:
                P.validate_name(name, what)
            except P.ProtocolError as exc:
                raise UserError(str(exc), field=flag) from None
    try:
        key = _key(room, args.camera, leaf)
        payload = P.MeasurementRequest(timestamp=args.timestamp).to_bytes() if leaf == "query" else None
        warning = check_exposure(net)
        conf = session_config(net, args.identity)
    except P.ProtocolError as exc:
        raise UserError(str(exc)) from None
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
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
