"""The network flags every camnet command spells the same way (like zenoh-python's
`examples/common/common.py`): the zenoh endpoints, scouting, keys and client mode.

Commands parse flags here and hand plain values to library code, which raises domain errors: the
settings remember the flags they came from (`NETWORK_FLAGS`), so `camnet.network.check_exposure`
refuses ``--listen``, not the `listen` setting, in one line (exit code 2). The helpers without a
network (the one-line parser, number checks, signals) are `camnet.cli`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from camnet.cli import nonnegative_float, positive_float
from camnet.network import NetworkSettings

__all__ = ["NETWORK_FLAGS", "NetworkSettings", "add_network_arguments", "network_settings", "nonnegative_float",
           "positive_float"]  # the number checks stay importable from here (camnet.cli owns them)

NETWORK_FLAGS = {"connect": "--connect", "listen": "--listen", "multicast_scouting": "--multicast-scouting",
                 "keys": "--keys DIR", "insecure": "--insecure", "client": "--client"}
"""NetworkSettings field -> the flag that sets it, as the network's refusals and warning say it."""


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
    """The network flags as settings (scouting stays off unless the flag was given), named as flags."""
    keys = getattr(args, "keys", None)
    return NetworkSettings(tuple(args.connect or ()), tuple(args.listen or ()), bool(args.multicast_scouting),
                           Path(keys) if keys else None, bool(getattr(args, "insecure", False)),
                           mode="client" if getattr(args, "client", False) else "peer", words=NETWORK_FLAGS)
