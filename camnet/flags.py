"""Command-line flags every camnet command spells the same way (like zenoh-python's
`examples/common/common.py`): the zenoh endpoints and scouting, and the numeric options' checks.

Commands parse flags here and hand plain values to library code, which raises domain errors; a
bad value is refused in one line naming the flag (exit code 2).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from camnet.errors import UserError
from camnet.network import NetworkSettings


def add_network_arguments(parser: argparse.ArgumentParser, *, listen_example: str = "tcp/127.0.0.1:7447",
                          connect_example: str = "tcp/127.0.0.1:7447") -> None:
    """--connect, --listen (repeatable) and --multicast-scouting, with one wording everywhere."""
    group = parser.add_argument_group("network (zenoh)")
    group.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help=f"zenoh endpoint to connect to, e.g. {connect_example} (repeatable)")
    group.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help=f"zenoh endpoint to listen on, e.g. {listen_example} (repeatable)")
    group.add_argument("--multicast-scouting", action="store_true", default=None,
                       help="turn zenoh multicast scouting on (off by default: nothing leaves the given endpoints)")
    group.add_argument("--keys", default=None, metavar="DIR",
                       help="the lab's keys folder (clusterhead keys init): mutual TLS and access control; "
                            "required for any endpoint beyond loopback")
    group.add_argument("--client", action="store_true",
                       help="reach the others only through the zenoh routers given with --connect "
                            "(a lab of several rooms: clusterhead router)")
    group.add_argument("--insecure", action="store_true",
                       help="allow an unauthenticated, unencrypted link beyond loopback (warns at every start)")


def network_settings(args: argparse.Namespace) -> NetworkSettings:
    """The network flags as settings (scouting stays off unless the flag was given)."""
    keys = getattr(args, "keys", None)
    return NetworkSettings(tuple(args.connect or ()), tuple(args.listen or ()), bool(args.multicast_scouting),
                           Path(keys) if keys else None, bool(getattr(args, "insecure", False)),
                           mode="client" if getattr(args, "client", False) else "peer")


def positive_float(value: float | None, flag: str, *, allow_none: bool = False) -> float | None:
    """A finite number > 0 from a flag, or one line naming the flag."""
    if value is None and allow_none:
        return None
    if value is None or not math.isfinite(value) or value <= 0:
        raise UserError(f"must be a finite number > 0, got {value}", field=flag)
    return float(value)


def nonnegative_float(value: float, flag: str) -> float:
    """A finite number >= 0 from a flag, or one line naming the flag."""
    if not math.isfinite(value) or value < 0:
        raise UserError(f"must be a finite number >= 0, got {value}", field=flag)
    return float(value)
