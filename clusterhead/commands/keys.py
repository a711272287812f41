"""`clusterhead keys`: the lab's certificate authority and identities (docs/deployment.md).

    clusterhead keys init --scene lab.toml --out lab-keys/ [--observer NAME] [--host HOST]
    clusterhead keys add --keys lab-keys/ --camera cam17      (or --observer NAME)
    clusterhead keys show --keys lab-keys/ [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from camnet.errors import UserError
from camnet.keys import (DEFAULT_DAYS, KeysError, Lab, add_identity, init_lab, list_identities, read_lab)
from camnet.scene import load_scene


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("keys", help="the lab's certificate authority and per-camera identities (mutual TLS)",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    init = sub.add_parser("init", help="a new CA, and a key + certificate for the head and every camera of the scene")
    init.add_argument("--scene", required=True, help="scene file (TOML): its room and camera ids")
    init.add_argument("--out", required=True, help="the keys folder to create")
    init.add_argument("--observer", action="append", default=[], metavar="NAME",
                      help="also an identity for a read-only viewer (repeatable)")
    _common(init)
    add = sub.add_parser("add", help="issue an identity for a new camera or observer (or renew one)")
    add.add_argument("--keys", required=True, metavar="DIR", help="the lab's keys folder")
    who = add.add_mutually_exclusive_group(required=True)
    who.add_argument("--camera", metavar="ID", help="a camera id")
    who.add_argument("--observer", metavar="NAME", help="an observer's name")
    who.add_argument("--head", action="store_true", help="the head's identity")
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
    if getattr(args, "days", 1) < 1:
        raise UserError(f"must be >= 1, got {args.days}", field="--days")
    try:
        if args.keys_command == "init":
            return _init(args)
        if args.keys_command == "add":
            return _add(args)
        return _show(args)
    except KeysError:
        raise
    except OSError as exc:
        raise UserError(f"cannot write the keys ({exc.strerror})", source=str(exc.filename or "")) from None


def _init(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    lab = Lab(scene.room.name, scene.camera_ids, tuple(args.observer))
    made = init_lab(args.out, lab, hosts=tuple(args.host), days=args.days)
    print(f"lab CA and {len(made)} identities for room {lab.room!r} in {args.out}")
    _print_table([(i.name, i.role, i.not_after, "ok") for i in made])
    print(f"keep {Path(args.out) / 'ca.key'} on this PC; copy ca.pem, lab.json, <id>.pem and <id>.key to each "
          "camera PC (docs/deployment.md)")
    return 0


def _add(args: argparse.Namespace) -> int:
    name, role = ((args.camera, "camera") if args.camera else (args.observer, "observer") if args.observer
                  else ("head", "head"))
    if role == "camera" and name not in read_lab(args.keys).cameras:
        print(f"note: {name} is new to lab.json: copy the new lab.json to every PC and restart them")
    ident = add_identity(args.keys, name, role, hosts=tuple(args.host), days=args.days)
    print(f"issued {ident.certificate} and {ident.private_key} ({role}, valid until {ident.not_after:%Y-%m-%d})")
    return 0


def _show(args: argparse.Namespace) -> int:
    rows = list_identities(args.keys)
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
