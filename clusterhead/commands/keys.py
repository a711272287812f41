"""`clusterhead keys`: the lab's certificate authority and identities (docs/deployment.md).

    clusterhead keys init --scene lab.toml --out lab-keys/ [--observer NAME] [--host HOST]
    clusterhead keys init --scene a.toml --scene b.toml --router r1 --out lab-keys/   (several rooms;
        a scene's cameras of another room, `room = "A"`, become that room's `shared` in lab.json)
    clusterhead keys add --keys lab-keys/ --camera cam17 [--room ROOM]     (or --observer NAME, --router NAME)
    clusterhead keys add --keys lab-keys/ --camera cam02 --room A --shared-with B   (cam02 lives in A; B's head
        may query it too: B's `shared` in lab.json)
    clusterhead keys show --keys lab-keys/ [--json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from camnet.errors import UserError
from camnet.fields import check_number
from camnet.access import LabError, init_lab_rooms, lab_rooms, read_lab_rooms, with_camera, write_lab_rooms
from camnet.keys import DEFAULT_DAYS, KeysError, Lab, add_identity, init_lab, list_identities, read_lab
from camnet.protocol import ProtocolError, validate_name
from camnet.scene import load_scene


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("keys", help="the lab's certificate authority and per-camera identities (mutual TLS)",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    init = sub.add_parser("init", help="a new CA, and a key + certificate for the head and every camera of the scene")
    init.add_argument("--scene", required=True, action="append",
                      help="scene file (TOML): its room and camera ids (repeat for a lab of several rooms)")
    init.add_argument("--router", action="append", default=[], metavar="NAME",
                      help="also an identity for a zenoh router joining the rooms (repeatable)")
    init.add_argument("--out", required=True, help="the keys folder to create")
    init.add_argument("--observer", action="append", default=[], metavar="NAME",
                      help="also an identity for a read-only viewer (repeatable)")
    _common(init)
    add = sub.add_parser("add", help="issue an identity for a new camera or observer (or renew one)")
    add.add_argument("--keys", required=True, metavar="DIR", help="the lab's keys folder")
    who = add.add_mutually_exclusive_group(required=True)
    who.add_argument("--camera", metavar="ID", help="a camera id")
    who.add_argument("--observer", metavar="NAME", help="an observer's name")
    who.add_argument("--router", metavar="NAME", help="a router's name")
    who.add_argument("--head", action="store_true", help="the head's identity")
    add.add_argument("--room", default=None, help="the new camera's room, in a lab of several rooms")
    add.add_argument("--shared-with", action="append", default=[], metavar="ROOM",
                     help="another room whose head may also query the camera (repeatable; the camera still lives "
                          "in --room, and an existing camera keeps its identity)")
    _common(add)
    show = sub.add_parser("show", help="list the identities with their expiry")
    show.add_argument("--keys", required=True, metavar="DIR", help="the lab's keys folder")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", action="append", default=[], metavar="HOST",
                   help="a host name or address to put in the certificates (repeatable; loopback is always in)")
    p.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"certificate lifetime (default {DEFAULT_DAYS})")


def run(args: argparse.Namespace) -> int:
    check_number(getattr(args, "days", 1), field="--days", integer=True, minimum=1)
    try:
        if args.keys_command == "init":
            return _init(args)
        if args.keys_command == "add":
            return _add(args)
        return _show(args)
    except KeysError:
        raise
    except LabError as exc:
        raise UserError(str(exc), source=str(getattr(args, "keys", None) or args.out)) from None
    except OSError as exc:
        raise UserError(f"cannot write the keys ({exc.strerror})", source=str(exc.filename or "")) from None


def _init(args: argparse.Namespace) -> int:
    for flag, names in (("--observer", args.observer), ("--router", args.router)):
        for name in names:
            _named(name, flag)
    scenes = [load_scene(path) for path in args.scene]
    labs = [Lab(scene.room.name, tuple(c for c in scene.camera_ids if c not in scene.shared_cameras),
                tuple(args.observer)) for scene in scenes]
    shared = {scene.room.name: tuple(scene.shared_cameras) for scene in scenes if scene.shared_cameras}
    if len(labs) == 1 and not args.router and not shared:
        made = init_lab(args.out, labs[0], hosts=tuple(args.host), days=args.days)
    else:
        _check_homes(scenes, labs)
        try:
            rooms = lab_rooms(labs, shared=shared, routers=tuple(args.router))
        except LabError as exc:
            raise UserError(str(exc), source=", ".join(args.scene)) from None
        made = init_lab_rooms(args.out, rooms, hosts=tuple(args.host), days=args.days)
    names = ", ".join(repr(lab.room) for lab in labs)
    print(f"lab CA and {len(made)} identities for room{'s' if len(labs) > 1 else ''} {names} in {args.out}")
    _print_table([(i.name, i.role, i.not_after, "ok") for i in made])
    print(f"keep {Path(args.out) / 'ca.key'} on this PC; copy ca.pem, lab.json, <id>.pem and <id>.key to each "
          "camera PC (docs/deployment.md)")
    return 0


def _check_homes(scenes, labs: list[Lab]) -> None:
    """Each shared camera's home room is one of the scenes, and lists it as its own camera."""
    rooms = {lab.room: lab for lab in labs}
    for scene in scenes:
        for i, cam in enumerate(scene.cameras):
            home = scene.shared_cameras.get(cam.id)
            if home is None:
                continue
            where = f"cameras[{i}].room"
            if home not in rooms:
                raise UserError(f"camera {cam.id!r} lives in room {home!r}, which none of the --scene files is "
                                f"(rooms {', '.join(map(repr, rooms))}): give room {home}'s scene too",
                                source=scene.source, field=where)
            if cam.id not in rooms[home].cameras:
                raise UserError(f"camera {cam.id!r} lives in room {home!r}, but that room's scene has no camera "
                                f"{cam.id!r} of its own", source=scene.source, field=where)


def _who(args: argparse.Namespace) -> tuple[str, str]:
    for role in ("camera", "observer", "router"):
        if getattr(args, role):
            return _named(getattr(args, role), f"--{role}"), role
    return "head", "head"


def _named(name: str, flag: str) -> str:
    """A flag's name: it becomes a certificate's common name and a zenoh key chunk (else one line naming the flag)."""
    try:
        return validate_name(name, "identity")
    except ProtocolError as exc:
        raise UserError(str(exc), field=flag) from None


def _add(args: argparse.Namespace) -> int:
    name, role = _who(args)
    rooms = _rooms_or_none(args.keys)
    if args.shared_with and role != "camera":
        raise UserError("only a camera is shared with another room", field="--shared-with")
    if rooms is None:
        if role == "router":
            raise UserError("a one-room lab has no routers: make a lab of several rooms with keys init",
                            field="--router")
        if args.shared_with:
            raise UserError("a one-room lab has no other room to share a camera with: make a lab of several rooms "
                            "with keys init --scene a.toml --scene b.toml", field="--shared-with")
        if role == "camera" and name not in read_lab(args.keys).cameras:
            print(f"note: {name} is new to lab.json: copy the new lab.json to every PC and restart them")
        ident = add_identity(args.keys, name, role, hosts=tuple(args.host), days=args.days)
    elif role == "camera" and args.shared_with and rooms.home_of(name) is not None:
        return _share(args, rooms, name)
    else:
        _add_to_rooms(args.keys, rooms, name, role, args.room, tuple(args.shared_with))
        ident = add_identity(args.keys, name, role, hosts=tuple(args.host), days=args.days, update_lab=False)
    print(f"issued {ident.certificate} and {ident.private_key} ({role}, valid until {ident.not_after:%Y-%m-%d})")
    return 0


def _rooms_or_none(folder: str):
    """The lab's rooms when lab.json describes several (or routers), else None (a one-room lab)."""
    body = json.loads((Path(folder) / "lab.json").read_text()) if (Path(folder) / "lab.json").exists() else {}
    return read_lab_rooms(folder) if "rooms" in body else None


def _share(args: argparse.Namespace, rooms, name: str) -> int:
    """A camera the lab has, now shared with more rooms: lab.json only (its certificate names the
    camera, not its rooms, so the camera PC's identity stays)."""
    _add_to_rooms(args.keys, rooms, name, "camera", args.room, tuple(args.shared_with))
    home = rooms.home_of(name)
    print(f"camera {name} (room {home}) shared with room {', '.join(args.shared_with)}: lab.json updated, its "
          "identity unchanged; copy lab.json to every PC and restart them, and list it in the scene of room "
          f'{", ".join(args.shared_with)} with room = "{home}"')
    return 0


def _home_room(rooms, name: str, room: str | None) -> str:
    """The room a camera is added to: --room, which must be its home when the lab already has it."""
    if room is None:
        raise UserError(f"the lab has several rooms ({', '.join(m.room for m in rooms.rooms)}): "
                        "say which with --room", field="--room")
    home = rooms.home_of(name)
    if home is not None and home != room:
        raise UserError(f"camera {name!r} lives in room {home!r}: to let the head of room {room!r} query it too, "
                        f"give --room {home} --shared-with {room}", field="--room")
    return room


def _add_to_rooms(folder: str, rooms, name: str, role: str, room: str | None,
                  shared_with: tuple[str, ...] = ()) -> None:
    """Record a new camera (in its home room, and in the `shared` of the rooms it is shared with),
    observer or router in a lab of several rooms (lab.json)."""
    if role == "camera":
        rooms = with_camera(rooms, name, _home_room(rooms, name, room), shared_with)
    elif role == "observer" and name not in rooms.observers:
        rooms = replace(rooms, observers=(*rooms.observers, name))
    elif role == "router" and name not in rooms.routers:
        rooms = replace(rooms, routers=(*rooms.routers, name))
    write_lab_rooms(folder, rooms)


def _show(args: argparse.Namespace) -> int:
    rows = list_identities(args.keys)
    rooms = _rooms_or_none(args.keys)
    if rooms is not None:
        cameras = sum(len(m.cameras) for m in rooms.rooms)
        if args.json:
            print(json.dumps({"rooms": [m.room for m in rooms.rooms], "identities": [
                {"name": n, "role": r, "expires": e.isoformat(), "status": s} for n, r, e, s in rows]}))
            return 0
        print(f"rooms {', '.join(m.room for m in rooms.rooms)}: {cameras} cameras, {len(rooms.observers)} observers, "
              f"{len(rooms.routers)} routers")
        _print_table(rows)
        return 0
    lab = read_lab(args.keys)
    if args.json:
        print(json.dumps({"room": lab.room, "identities": [
            {"name": n, "role": r, "expires": e.isoformat(), "status": s} for n, r, e, s in rows]}))
        return 0
    print(f"room {lab.room!r}: {len(lab.cameras)} cameras, {len(lab.observers)} observers")
    _print_table(rows)
    return 0


def _print_table(rows) -> None:
    print(f"  {'identity':<16} {'role':<9} {'expires':<17} status")
    for name, role, expires, status in rows:
        print(f"  {name:<16} {role:<9} {expires:%Y-%m-%d %H:%M}  {status}")
