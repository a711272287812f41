"""The camnet wire contract, part one: the zenoh key expressions (see docs/protocol.md, "Keys").

Part of `camnet.protocol`, which re-exports every name here: import them from there. Kept in its own
file because the payloads alone fill one.
"""

from __future__ import annotations

import re

from camnet.wirefields import ProtocolError, validate_name

KEY_PREFIX = "camnet"


def _node_key(room: str, camera_id: str, leaf: str) -> str:
    return f"{KEY_PREFIX}/{validate_name(room, 'room')}/node/{validate_name(camera_id, 'camera id')}/{leaf}"


def measurement_key(room: str, camera_id: str) -> str:
    """Where a node publishes one :class:`Measurement` per processed frame."""
    return _node_key(room, camera_id, "measurement")


def info_key(room: str, camera_id: str) -> str:
    """Queryable answering with the camera's :class:`NodeInfo`."""
    return _node_key(room, camera_id, "info")


def query_key(room: str, camera_id: str) -> str:
    """Queryable answering a :class:`MeasurementRequest` with one :class:`Measurement`."""
    return _node_key(room, camera_id, "query")


def clock_key(room: str, camera_id: str) -> str:
    """Queryable answering a clock exchange with a :class:`ClockReply` (the node's receive and send
    times), from which the head measures the node's clock offset."""
    return _node_key(room, camera_id, "clock")


def liveliness_key(room: str, camera_id: str) -> str:
    """Liveliness token a node holds while the camera is served (gone = node dead or stopped)."""
    return f"{KEY_PREFIX}/{validate_name(room, 'room')}/alive/{validate_name(camera_id, 'camera id')}"


def head_key(room: str, head_id: str) -> str:
    """Liveliness token a cluster head holds while it serves ``room`` (``head_id``: host and process),
    so that a second head of the same room notices the first."""
    return f"{KEY_PREFIX}/{validate_name(room, 'room')}/head/{validate_name(head_id, 'head id')}"


def head_wildcard(room: str) -> str:
    """Liveliness subscription / get for every head of ``room``."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/head/*"


def estimate_key(room: str) -> str:
    """Where the cluster head publishes its :class:`Estimate` every tick."""
    return f"{KEY_PREFIX}/{validate_name(room, 'room')}/estimate"


def occluders_key(room: str) -> str:
    """Where another tracker may publish the moving-occluder priors (:class:`OccluderPriors`)."""
    return f"{KEY_PREFIX}/{validate_name(room, 'room')}/occluders"


def room_keys(room: str) -> str:
    """Every key of ``room`` (access-control rules and a room's observers)."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/**"


def node_keys(room: str, camera_id: str) -> str:
    """Every key a camera's node publishes or answers on."""
    return _node_key(room, camera_id, "**")


def _room_or_star(room: str) -> str:
    return "*" if room == "*" else validate_name(room, "room")


def measurement_wildcard(room: str = "*") -> str:
    """Subscribe to every camera's measurements in ``room`` (``"*"``: every room)."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/node/*/measurement"


def info_wildcard(room: str = "*") -> str:
    """Query every camera's info in ``room``."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/node/*/info"


def query_wildcard(room: str = "*") -> str:
    """Query every camera's measurement in ``room`` at once."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/node/*/query"


def liveliness_wildcard(room: str = "*") -> str:
    """Liveliness subscription / get for every camera in ``room``."""
    return f"{KEY_PREFIX}/{_room_or_star(room)}/alive/*"


_KEY_RE = re.compile(
    rf"^{KEY_PREFIX}/(?P<room>[^/]+)/(?:node/(?P<cam>[^/]+)/(?:measurement|info|query|clock)|alive/(?P<alive>[^/]+))$"
)


def parse_key(key: object) -> tuple[str, str]:
    """``(room, camera_id)`` of a per-camera key (measurement, info, query or liveliness)."""
    m = _KEY_RE.match(str(key))
    if not m:
        raise ProtocolError(f"{str(key)!r} is not a camnet per-camera key expression")
    room = validate_name(m["room"], "room")
    cam = validate_name(m["cam"] or m["alive"], "camera id")
    return room, cam


def camera_id_from_key(key: object) -> str:
    """Camera id of a per-camera key (``zenoh.KeyExpr`` or str), e.g. from a sample or a liveliness token."""
    return parse_key(key)[1]


def room_from_key(key: object) -> str:
    return parse_key(key)[0]
