"""`clusterhead router`: a zenoh router joining a lab's rooms (docs/deployment.md, "Several rooms").

    clusterhead router --listen tls/0.0.0.0:7447 --keys lab-keys/            (identity `router`)
    clusterhead router --listen tcp/127.0.0.1:7447                            (loopback, no keys)

zenoh's own router mode: the nodes and heads of every room connect to it (`--connect
tls/ROUTER:7447`) and it routes between them, so they need not reach each other directly; a
second router joins with `--connect` to the first. With keys it authenticates every link with
the lab's CA and enforces the lab's generated access control on everything it forwards. It
holds no camnet role. Exit codes: 0 after SIGTERM/SIGINT (or --duration), 2 for a configuration
error, a port in use or an address this machine does not have (one line, nothing opened).
"""

from __future__ import annotations

import argparse
import logging
import re
import threading
import time

import zenoh

from camnet.cli import on_stop_signals
from camnet.errors import UserError
from camnet.flags import add_network_arguments, network_settings
from camnet.network import ROUTER, check_exposure, router_config
from camnet.protocol import ProtocolError

log = logging.getLogger("clusterhead.router")
POLL_S = 0.5  # s between looks at the router's links (log lines only)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("router", help="a zenoh router joining the rooms of a lab",
                              description=__doc__.split("\n\n")[0])
    add_network_arguments(p, listen_example="tls/0.0.0.0:7447", connect_example="tls/192.0.2.20:7447")
    p.add_argument("--identity", default=None, metavar="NAME",
                   help="the router's identity in the keys folder (default: router)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.set_defaults(func=run)
    return p


def _config(args: argparse.Namespace):
    """The router's zenoh configuration; every refusal names its flag (exit code 2)."""
    net = network_settings(args)
    if not net.listen and not net.connect:
        raise UserError("a router needs an endpoint: --listen tls/0.0.0.0:7447 (with --keys DIR), "
                        "or --listen tcp/127.0.0.1:7447 on one machine", field="--listen")
    if args.identity and net.keys is None:
        raise UserError("names an identity of a keys folder: give --keys DIR too", field="--identity")
    warning = check_exposure(net)
    try:
        conf = router_config(net, args.identity or ROUTER)
    except ProtocolError as exc:
        raise UserError(str(exc), field="--connect/--listen") from None
    return net, conf, warning


def _links(session) -> tuple[int, int]:
    """(peers, routers) connected to this router now."""
    return len(list(session.info.peers_zid())), len(list(session.info.routers_zid()))


def _route(session, net, stop: threading.Event, duration: float | None) -> None:
    """Log the links until `stop` or `duration` (s)."""
    secured = f"mutual TLS, access control of {net.keys}" if net.keys else "no keys"
    log.info("router %s listening on %s, connecting to %s (%s)", session.info.zid(), ", ".join(net.listen) or "-",
             ", ".join(net.connect) or "-", secured)
    deadline = None if duration is None else time.monotonic() + duration
    last = (0, 0)
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        now = _links(session)
        if now != last:
            log.info("links: %d peers, %d routers", *now)
            last = now
        stop.wait(POLL_S)


def run(args: argparse.Namespace) -> int:
    """Route until SIGTERM/SIGINT (or --duration); log every change in the links."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    net, conf, warning = _config(args)
    if warning:
        log.warning(warning)
    stop = threading.Event()
    with on_stop_signals(lambda _signum: stop.set()):
        try:
            session = zenoh.open(conf)
        except zenoh.ZError as exc:  # a port in use, an address this machine does not have, unusable TLS files
            reason = re.sub(r" at /\S+", "", str(exc)).strip()[:300]
            raise UserError(f"cannot open the router: {reason}", field="--listen/--connect") from None
        try:
            _route(session, net, stop, args.duration)
        finally:
            session.close()
    log.info("router stopped")
    return 0
