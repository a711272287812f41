"""zenoh access control generated from the lab: who may say what, on which keys (default deny).

Every camnet process loads the same rules (from the keys folder's `lab.json`), so whichever peer
receives a message checks it against the sender's certificate common name:

- camera `c` may put/delete measurements and node info, declare its queryables, answer queries
  and declare its liveliness token, on `camnet/<room>/node/c/**` and `camnet/<room>/alive/c` only;
- the head may subscribe, query (nodes, their clocks, liveliness), put the room's estimate (and
  the occluder priors it forwards) and hold its own liveliness token (`camnet/<room>/head/*`);
- an observer may only subscribe and query.

zenoh checks a message against the rules of the *remote* end's subject, in the direction it
travels, so the rules also allow what flows *to* each role (the head's subscriptions and queries
towards the cameras; the answers, and an observer's subscriptions, towards the head and the
observers — what they may not send is refused where it arrives): in peer mode a subscriber's
`declare_subscriber` leaves on egress and must be allowed there, or no publication ever comes back.
A subscriber's key expression must lie inside a rule's keys, hence `camnet/<room>/**`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from camnet.files import atomic_write_text
from camnet.keys import DEFAULT_DAYS, HEAD, LAB_FILE, Identity, KeysError, Lab, add_identity, init_lab
from camnet.protocol import (KEY_PREFIX, ProtocolError, estimate_key, head_wildcard, liveliness_key,
                             liveliness_wildcard, node_keys, occluders_key, room_keys, validate_name)

READS = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
ANSWERS = ["put", "delete", "reply", "liveliness_token", "declare_queryable"]


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def access_control(lab: Lab) -> dict[str, Any]:
    """The `access_control` section of a zenoh config for `lab` (see the module docstring)."""
    everything = [room_keys(lab.room)]
    rules = [_rule("head-sends", "ingress", READS, everything),
             _rule("head-publishes", "ingress", ["put"], [estimate_key(lab.room), occluders_key(lab.room)]),
             _rule("head-alive", "ingress", ["liveliness_token"], [head_wildcard(lab.room)]),
             _rule("observer-sends", "ingress", READS, everything),
             _rule("to-readers", "egress", ANSWERS + READS, everything),
             _rule("to-cameras", "egress", READS, everything)]
    subjects = [{"id": HEAD, "cert_common_names": [HEAD]}]
    policies = [{"rules": ["head-sends", "head-publishes", "head-alive", "to-readers"], "subjects": [HEAD]}]
    for camera in lab.cameras:
        rules.append(_rule(f"camera-{camera}-sends", "ingress", ANSWERS,
                           [node_keys(lab.room, camera), liveliness_key(lab.room, camera)]))
        subjects.append({"id": f"camera-{camera}", "cert_common_names": [camera]})
        policies.append({"rules": [f"camera-{camera}-sends", "to-cameras"], "subjects": [f"camera-{camera}"]})
    for observer in lab.observers:
        subjects.append({"id": f"observer-{observer}", "cert_common_names": [observer]})
        policies.append({"rules": ["observer-sends", "to-readers"], "subjects": [f"observer-{observer}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# ---------------------------------------------------------------------------- a lab of several rooms
#
# One keys folder (one CA) per lab: the routers authenticate every room's peers and an observer
# sees every room, so they must share a CA. Its lab.json then lists the rooms:
#
#     {"lab": "floor1",
#      "rooms": [{"room": "A", "cameras": ["cam01", "cam02"]},
#                {"room": "B", "cameras": ["cam03", "cam04"], "shared": ["cam02"]}],
#      "observers": ["viewer"], "routers": ["router"]}
#
# A camera lives in exactly one room (its node serves it under `camnet/<home>/...`); a room's
# "shared" cameras are other rooms' cameras its head may also query, under their home room's keys.
# Each room's head has its own identity, `head-<room>` (`head` when the lab has one room), so the
# rules can keep one room's head off another room's cameras. Routers are trusted to route: every
# peer accepts what a router forwards, and the router checks each message against its sender's
# and its receiver's rules (the same generated rules, loaded by every process).

LIVELINESS_READS = ["declare_liveliness_subscriber", "liveliness_query"]


@dataclass(frozen=True)
class RoomMembers:
    """One room of a lab: its cameras (served under this room's keys) and the other rooms' cameras
    its head may also query (shared cameras)."""

    room: str
    cameras: tuple[str, ...]
    shared: tuple[str, ...] = ()
    head: str = HEAD  # the identity (certificate common name) of this room's head


@dataclass(frozen=True)
class LabRooms:
    """A lab of one or more rooms, its observers (who see every room) and its routers."""

    rooms: tuple[RoomMembers, ...]
    observers: tuple[str, ...] = ()
    routers: tuple[str, ...] = ()
    name: str = "lab"

    def __post_init__(self) -> None:
        homes: dict[str, str] = {}
        for members in self.rooms:
            validate_name(members.room, "room")
            for camera in members.cameras:
                if camera in homes:
                    raise LabError(f"camera {camera!r} is listed in rooms {homes[camera]!r} and {members.room!r}: "
                                   f"a camera lives in one room (list it as shared in the other)")
                validate_name(camera, "camera id")
                homes[camera] = members.room
        for members in self.rooms:
            for camera in members.shared:
                if homes.get(camera) in (None, members.room):
                    raise LabError(f"room {members.room!r} shares camera {camera!r}, which no other room of the lab "
                                   "has")
        names = [m.head for m in self.rooms] + list(homes) + list(self.observers) + list(self.routers)
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise LabError(f"identity {duplicates[0]!r} has two roles in the lab")

    def home_of(self, camera: str) -> str | None:
        """The room whose keys the camera's node serves it under."""
        return next((m.room for m in self.rooms if camera in m.cameras), None)

    def room(self, name: str) -> RoomMembers:
        for members in self.rooms:
            if members.room == name:
                return members
        raise LabError(f"the lab has no room {name!r} (its rooms: {', '.join(m.room for m in self.rooms)})")


class LabError(ValueError):
    """A lab description that cannot be turned into access rules (names the room or camera)."""


def head_identity(room: str, n_rooms: int) -> str:
    """The identity of `room`'s head: `head` in a one-room lab, `head-<room>` when there are several."""
    return HEAD if n_rooms == 1 else f"{HEAD}-{validate_name(room, 'room')}"


def lab_rooms(labs: Sequence[Lab], *, shared: Mapping[str, Sequence[str]] | None = None,
              routers: Sequence[str] = (), name: str = "lab") -> LabRooms:
    """A lab of several rooms from one `Lab` per room (their observers join); `shared` maps a room
    to the other rooms' cameras its head may query."""
    shared = shared or {}
    observers = tuple(dict.fromkeys(o for lab in labs for o in lab.observers))
    rooms = tuple(RoomMembers(lab.room, tuple(lab.cameras), tuple(shared.get(lab.room, ())),
                              head_identity(lab.room, len(labs))) for lab in labs)
    return LabRooms(rooms, observers, tuple(routers), name)


def with_camera(lab: LabRooms, camera: str, home: str, shared_with: Sequence[str] = ()) -> LabRooms:
    """`lab` with `camera` living in room `home` and in the `shared` of each room of `shared_with`
    (what `keys init` makes of a scene's `room = "<home>"` camera); LabError naming a room that is
    not the lab's, or the camera's own."""
    lab.room(home)
    for room in shared_with:
        lab.room(room)
        if room == home:
            raise LabError(f"camera {camera!r} lives in room {home!r}: it is not shared with its own room")

    def member(m: RoomMembers) -> RoomMembers:
        if m.room == home and camera not in m.cameras:
            return replace(m, cameras=(*m.cameras, camera))
        if m.room in shared_with and camera not in m.shared:
            return replace(m, shared=(*m.shared, camera))
        return m

    return replace(lab, rooms=tuple(member(m) for m in lab.rooms))


def _head_keys(lab: LabRooms, members: RoomMembers) -> list[str]:
    """What a room's head may read: its room, and its shared cameras under their home room's keys."""
    keys = [room_keys(members.room)]
    for camera in members.shared:
        home = lab.home_of(camera)
        keys += [node_keys(home, camera), liveliness_key(home, camera)]
    return keys


def lab_access_control(lab: LabRooms | Sequence[Lab]) -> dict[str, Any]:
    """The `access_control` section for a lab of several rooms and its routers (default deny).

    What each subject may *send* is checked where it arrives (ingress); what may *reach* it on
    egress keeps a room's traffic off the other rooms' heads and cameras."""
    if not isinstance(lab, LabRooms):
        lab = lab_rooms(list(lab))
    everything = [f"{KEY_PREFIX}/**"]
    every_alive = [liveliness_wildcard("*")]
    rules = [_rule("all-sends", "ingress", ANSWERS + READS, everything),
             _rule("to-all", "egress", ANSWERS + READS, everything),
             _rule("observer-sends", "ingress", READS, everything),
             _rule("to-cameras", "egress", READS, everything),
             _rule("heads-see-liveliness", "ingress", LIVELINESS_READS, every_alive),
             _rule("to-heads-liveliness", "egress", ["liveliness_token"], every_alive),
             _rule("to-heads-reads", "egress", READS, everything)]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def subject(sid: str, name: str, rule_ids: list[str]) -> None:
        subjects.append({"id": sid, "cert_common_names": [name]})
        policies.append({"rules": rule_ids, "subjects": [sid]})

    for router in lab.routers:
        subject(f"router-{router}", router, ["all-sends", "to-all"])
    for members in lab.rooms:
        room = members.room
        readable = _head_keys(lab, members)
        rules += [_rule(f"head-{room}-sends", "ingress", READS, readable),
                  _rule(f"head-{room}-publishes", "ingress", ["put"], [estimate_key(room), occluders_key(room)]),
                  _rule(f"head-{room}-alive", "ingress", ["liveliness_token"], [head_wildcard(room)]),
                  _rule(f"to-head-{room}", "egress", ANSWERS, readable)]
        subject(f"head-of-{room}", members.head, [f"head-{room}-sends", f"head-{room}-publishes", f"head-{room}-alive",
                                                  "heads-see-liveliness", f"to-head-{room}", "to-heads-liveliness",
                                                  "to-heads-reads"])
        for camera in members.cameras:
            rules.append(_rule(f"camera-{camera}-sends", "ingress", ANSWERS,
                               [node_keys(room, camera), liveliness_key(room, camera)]))
            subject(f"camera-{camera}", camera, [f"camera-{camera}-sends", "to-cameras"])
    for observer in lab.observers:
        subject(f"observer-{observer}", observer, ["observer-sends", "to-all"])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def rooms_to_json(lab: LabRooms) -> dict[str, Any]:
    """lab.json's body for a lab of several rooms (the format above)."""
    rooms = []
    for m in lab.rooms:
        entry: dict[str, Any] = {"room": m.room, "cameras": list(m.cameras)}
        if m.shared:
            entry["shared"] = list(m.shared)
        if m.head != head_identity(m.room, len(lab.rooms)):
            entry["head"] = m.head
        rooms.append(entry)
    return {"lab": lab.name, "rooms": rooms, "observers": list(lab.observers), "routers": list(lab.routers)}


def rooms_from_json(body: Mapping[str, Any]) -> LabRooms:
    """A lab.json body, either format: one room (`room`, `cameras`) or several (`rooms`); raises
    LabError, KeyError or TypeError when it is neither."""
    observers = tuple(str(o) for o in body.get("observers", ()))
    routers = tuple(str(r) for r in body.get("routers", ()))
    if "rooms" not in body:
        members = RoomMembers(str(body["room"]), tuple(str(c) for c in body["cameras"]))
        return LabRooms((members,), observers, routers, str(body.get("lab", "lab")))
    raw = list(body["rooms"])
    rooms = tuple(RoomMembers(str(r["room"]), tuple(str(c) for c in r["cameras"]),
                              tuple(str(c) for c in r.get("shared", ())),
                              str(r.get("head") or head_identity(str(r["room"]), len(raw)))) for r in raw)
    if not rooms:
        raise LabError("lists no rooms")
    return LabRooms(rooms, observers, routers, str(body.get("lab", "lab")))


def read_lab_rooms(folder: str | Path) -> LabRooms:
    """The keys folder's lab.json, one room or several (KeysError naming the file when unusable)."""
    path = Path(folder) / LAB_FILE
    try:
        return rooms_from_json(json.loads(path.read_bytes()))
    except FileNotFoundError:
        raise KeysError("no lab file here (make the lab's keys with `clusterhead keys init --scene SCENE --out DIR`)",
                        source=str(path)) from None
    except (LabError, ProtocolError) as exc:  # ProtocolError: a room or camera id no zenoh key can hold
        raise KeysError(str(exc), source=str(path)) from None
    except (ValueError, KeyError, TypeError):
        raise KeysError("is not a camnet lab file (room, cameras, observers; or rooms)", source=str(path)) from None


def write_lab_rooms(folder: str | Path, lab: LabRooms) -> None:
    """Write lab.json for a lab of several rooms (atomically)."""
    atomic_write_text(Path(folder) / LAB_FILE, json.dumps(rooms_to_json(lab), indent=2) + "\n")


def init_lab_rooms(folder: str | Path, lab: LabRooms, *, hosts: tuple[str, ...] = (),
                   days: int = DEFAULT_DAYS) -> list[Identity]:
    """A keys folder for a lab of several rooms: the CA, every room's head and cameras, the
    observers and the routers, and the rooms' lab.json (what `clusterhead keys init` with several
    scenes would do; built on `camnet.keys`)."""
    first = lab.rooms[0]
    plain_head = any(m.head == HEAD for m in lab.rooms)  # init_lab always issues `head`
    made = init_lab(folder, Lab(first.room, first.cameras, lab.observers), hosts=hosts, days=days)
    made = [i for i in made if i.name != HEAD or plain_head]
    wanted = [(m.head, "head") for m in lab.rooms if m.head != HEAD]
    wanted += [(c, "camera") for m in lab.rooms[1:] for c in m.cameras] + [(r, "router") for r in lab.routers]
    made += [add_identity(folder, name, role, hosts=hosts, days=days, update_lab=False) for name, role in wanted]
    if not plain_head:
        for suffix in (".pem", ".key"):
            (Path(folder) / f"{HEAD}{suffix}").unlink(missing_ok=True)
    write_lab_rooms(folder, lab)
    return made
