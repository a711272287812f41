"""The zenoh session every camnet process opens: peer mode, explicit endpoints, no multicast.

The one module of camnet that imports zenoh (lazily, inside the function), so the contracts stay
importable without it. The lab-network settings (endpoints, scouting) are built here and nowhere
else; the commands' flags for them are in `camnet.flags`.
"""

from __future__ import annotations

import json

from camnet.protocol import ProtocolError


def zenoh_config(connect: list[str] | tuple[str, ...] = (), listen: list[str] | tuple[str, ...] = (),
                 multicast_scouting: bool = False):
    """A peer-mode ``zenoh.Config`` with exactly these endpoints (e.g. ``"tcp/127.0.0.1:7447"``).

    Multicast scouting is off unless asked for, so nothing leaves the configured links; gossip
    stays on so peers that share a router/peer learn about each other. Connecting peers keep
    retrying (a node may start before the cluster head). Listening on nothing is allowed (then
    the session only connects). Raises :class:`ProtocolError` for a malformed endpoint.
    """
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    for what, eps in (("connect", connect), ("listen", listen)):
        eps = [str(e) for e in eps]
        try:
            conf.insert_json5(f"{what}/endpoints", json.dumps(eps))
        except zenoh.ZError as exc:
            bad = next((e for e in eps if "/" not in e), eps)
            raise ProtocolError(
                f"bad --{what} endpoint {bad!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
            ) from exc
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5(
        "connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 4000, "period_increase_factor": 2})
    )
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    return conf
