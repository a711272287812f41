"""The zenoh session every camnet process opens: peer mode, explicit endpoints, no multicast, and
on a lab network mutual TLS with the lab's certificates and generated access control.

The one place a zenoh configuration is built (the keys' cryptography loads only for a link with keys); the
commands' flags for it are in `camnet.flags`.

Secure by default: an endpoint on anything but a loopback address, or multicast scouting, needs
the lab's keys (the `keys` setting: then every endpoint must be `tls/`), unless the user accepts an
open link (`insecure`: then one warning line per start). Loopback stays open without keys, so a demo
and the tests run as they always did.

This module names settings (`listen`, `connect`, `multicast_scouting`, `keys`, `insecure`), never
a flag: a refusal (`NetworkError`) and the warning say each setting in the words the user gave it
(`NetworkSettings.words`: `camnet.flags` fills in the flags; node.toml's keys are the settings' own
names), and `NetworkError.in_words` says a refusal again in another command's words.
"""

from __future__ import annotations

import ipaddress
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import zenoh

from camnet.errors import UserError
from camnet.protocol import ProtocolError

LOOPBACK_HOSTS = ("localhost",)
MODES = ("peer", "client", "router")
CLIENT_CONNECT_TIMEOUT_MS = 15_000  # how long a client's start waits for one of its routers
ROUTER = "router"  # a router's identity in a keys folder when none is named
HEAD = "head"  # the head's identity (camnet.keys.HEAD)
SETTINGS = ("connect", "listen", "multicast_scouting", "keys", "insecure", "client")  # NetworkSettings' fields


class NetworkError(UserError):
    """A network setting that cannot be used as given (one line, exit code 2).

    `setting` is the NetworkSettings field at fault (its `field`); the reason is a template naming
    settings as ``{keys}``, ``{insecure}``, ... and said in `words` (setting -> the user's word for
    it; a setting not in `words` is named as itself)."""

    def __init__(self, setting: str, template: str, words: Mapping[str, str] | None = None,
                 source: str | None = None, **values: str):
        self.setting, self.template, self.values = setting, template, values
        said = {s: (words or {}).get(s, s) for s in SETTINGS}
        super().__init__(template.format(**said, **values), source=source, field=said[setting])

    def in_words(self, words: Mapping[str, str], source: str | None = None) -> "NetworkError":
        """The same refusal in a command's words (its flags, a file's keys), from `source` (the file)."""
        return NetworkError(self.setting, self.template, words, source, **self.values)


@dataclass(frozen=True)
class Security:
    """Who this process is on the lab network: its identity in a keys folder (`camnet.keys`)."""

    keys: Path
    identity: str  # the certificate's common name: a camera id, "head" or an observer's name


@dataclass(frozen=True)
class NetworkSettings:
    """The zenoh session a command opens: explicit endpoints, multicast scouting off unless asked."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    keys: Path | None = None  # the lab's keys folder (mutual TLS and access control)
    insecure: bool = False  # the user accepts an open, unencrypted link beyond loopback
    mode: str = "peer"  # "client": everything goes through the routers it connects to (a lab of several rooms)
    # how the user gave each setting (a flag: camnet.flags.network_settings), for check_exposure's words
    words: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    @property
    def has_endpoint(self) -> bool:
        return bool(self.connect or self.listen or self.multicast_scouting)

    def security(self, identity: str) -> Security | None:
        return None if self.keys is None else Security(Path(self.keys), identity)


def endpoint_host(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of `proto/host:port` (IPv6 in brackets); ProtocolError when malformed."""
    proto, sep, rest = str(endpoint).partition("/")
    if not sep or not proto or not rest:
        raise ProtocolError(f"bad endpoint {endpoint!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    if rest.startswith("["):
        host = rest[1:].partition("]")[0]
    else:
        host = rest.rpartition(":")[0] or rest
    return proto, host


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(settings: NetworkSettings) -> str | None:
    """Refuse (NetworkError) an open link beyond loopback; return the one warning to log when the
    user accepted an open link (`insecure`), else None. With keys, every endpoint must be TLS. Both
    name the settings in `settings.words`."""
    words = settings.words
    exposed: list[tuple[str, str]] = []  # (setting, what reaches beyond this machine)
    for kind, endpoints in (("listen", settings.listen), ("connect", settings.connect)):
        for endpoint in endpoints:
            try:
                proto, host = endpoint_host(endpoint)
            except ProtocolError as exc:
                raise NetworkError(kind, "{reason}", words, reason=str(exc)) from None
            if settings.keys is not None and proto != "tls":
                raise NetworkError(kind, "{endpoint} is not encrypted: with {keys} every endpoint is tls/HOST:PORT",
                                   words, endpoint=endpoint)
            if not is_loopback(host):
                exposed.append((kind, endpoint))
    if settings.multicast_scouting:
        exposed.append(("multicast_scouting", "multicast scouting"))
    if not exposed or settings.keys is not None:
        return None
    if not settings.insecure:
        setting, what = exposed[0]
        raise NetworkError(setting, "{what} reaches beyond this machine without authentication or encryption: make "
                           "the lab's keys (`clusterhead keys init --scene SCENE --out DIR`) and use them ({keys}), "
                           "or accept an open link ({insecure})", words, what=what)
    said = ", ".join(words.get(s, s) + ("" if s == "multicast_scouting" else f" {what}") for s, what in exposed)
    return (f"INSECURE: {said} without keys: anyone who reaches it can read and forge camnet messages "
            f"({words.get('insecure', 'insecure')})")


def _tls_section(security: Security) -> tuple[dict, dict]:
    """zenoh's transport.link.tls and access_control sections for this identity.

    A one-room lab.json without routers gives `access_control(lab)`'s rules, as before; a lab of
    several rooms, or one with routers, gives `lab_access_control`'s (docs/deployment.md)."""
    from camnet.access import access_control, lab_access_control, read_lab_rooms  # cryptography (70 ms), these
    from camnet.keys import Lab, load_identity  # two: only a link with keys needs them

    ident = load_identity(security.keys, security.identity)
    lab = read_lab_rooms(security.keys)
    tls = {"root_ca_certificate": str(ident.ca), "enable_mtls": True,
           "listen_certificate": str(ident.certificate), "listen_private_key": str(ident.private_key),
           "connect_certificate": str(ident.certificate), "connect_private_key": str(ident.private_key),
           "verify_name_on_connect": False,  # peers are authenticated by the lab's CA and their common name
           "close_link_on_expiration": True}
    if len(lab.rooms) == 1 and not lab.routers and not lab.rooms[0].shared:
        room = lab.rooms[0]
        return tls, access_control(Lab(room.room, room.cameras, lab.observers))
    return tls, lab_access_control(lab)


def zenoh_config(connect: list[str] | tuple[str, ...] = (), listen: list[str] | tuple[str, ...] = (),
                 multicast_scouting: bool = False, *, security: Security | None = None, mode: str = "peer"):
    """A peer-mode ``zenoh.Config`` with exactly these endpoints (e.g. ``"tcp/127.0.0.1:7447"``);
    ``mode="client"`` reaches the others only through the routers in `connect` (zenoh's brokered
    topology: what a lab of several rooms uses), ``mode="router"`` makes a router (`router_config`).

    Multicast scouting is off unless asked for, so nothing leaves the configured links; gossip
    stays on so peers that share a router/peer learn about each other. Connecting peers keep
    retrying (a node may start before the cluster head). Listening on nothing is allowed (then
    the session only connects). With `security`, links are mutual TLS with the identity's
    certificate and the lab's access control applies. Raises :class:`ProtocolError` for a
    malformed endpoint, a KeysError for unusable keys.
    """
    if mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {MODES}, got {mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    for what, eps in (("connect", connect), ("listen", listen)):
        eps = [str(e) for e in eps]
        try:
            conf.insert_json5(f"{what}/endpoints", json.dumps(eps))
        except zenoh.ZError as exc:
            bad = next((e for e in eps if "/" not in e), eps)
            raise ProtocolError(
                f"bad {what} endpoint {bad!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
            ) from exc
    if mode == "client":  # a client's open waits for a router: bounded, so a missing router is an error, not a hang
        conf.insert_json5("connect/exit_on_failure", "true")
        conf.insert_json5("connect/timeout_ms", json.dumps(CLIENT_CONNECT_TIMEOUT_MS))
    else:
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5(
        "connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 4000, "period_increase_factor": 2})
    )
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    if security is not None:
        tls, acl = _tls_section(security)
        conf.insert_json5("transport/link/tls", json.dumps(tls))
        conf.insert_json5("access_control", json.dumps(acl))
    return conf


def session_config(settings: NetworkSettings, identity: str, *, room: str | None = None):
    """The zenoh config for `settings` as `identity` (a camera id, "head" or an observer); in
    client mode the session reaches the others only through the routers it connects to. With
    `room`, identity "head" is that room's head in a lab of several rooms (`head-<room>`)."""
    security = settings.security(identity)
    if security is not None and identity == HEAD and room is not None:
        from camnet.access import LabError, read_lab_rooms  # cryptography (70 ms), these two: only with keys
        from camnet.keys import LAB_FILE, KeysError

        try:
            security = Security(security.keys, read_lab_rooms(security.keys).room(room).head)
        except LabError as exc:
            raise KeysError(str(exc), source=str(security.keys / LAB_FILE)) from None
    return zenoh_config(settings.connect, settings.listen, settings.multicast_scouting,
                        security=security, mode=settings.mode)


def router_config(settings: NetworkSettings, identity: str = ROUTER):
    """A zenoh *router* (zenoh's own router mode): it routes between the peers and routers that
    connect to it, so nodes and heads in different subnets reach each other through it; with keys
    it authenticates every link with the lab's CA and enforces the lab's access control on what
    passes through (`camnet.access.lab_access_control`). It holds no camnet role of its own."""
    conf = zenoh_config(settings.connect, settings.listen, settings.multicast_scouting,
                        security=settings.security(identity), mode="router")
    return conf
