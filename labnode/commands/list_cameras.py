"""``labnode list-cameras``: the USB video devices (sysfs and pyusb) and, with ``--aravis``, the
GenICam cameras Aravis sees, with ``--firewire`` the IIDC cameras libdc1394 sees, each with the
source URI to give ``labnode run``."""

from __future__ import annotations

import argparse
import json

from labnode.firewire import list_firewire_cameras
from labnode.sources import list_aravis_devices, list_cameras


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("list-cameras",
                              help="list USB video devices (GenICam with --aravis, FireWire with --firewire)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--aravis", action="store_true", help="also list cameras Aravis sees")
    p.add_argument("--fake", action="store_true", help="include Aravis's fake camera (with --aravis)")
    p.add_argument("--firewire", action="store_true", help="also list FireWire (IIDC) cameras libdc1394 sees")
    p.add_argument("--sysfs", default="/sys", help=argparse.SUPPRESS)
    p.set_defaults(func=run)
    return p


def _print_usb(cams) -> None:
    if not cams:
        print("no USB video devices found (nothing under /sys/class/video4linux and no UVC device on the USB bus)")
    for c in cams:
        nodes = ", ".join(c.video_nodes) or "no /dev/video node (driver not bound?)"
        print(f"{c.vendor_id}:{c.product_id}  {c.manufacturer} {c.product}".rstrip())
        print(f"    serial: {c.serial or '(none)'}   bus path: {c.bus_path}   device: {nodes}")
        if c.uri:
            print(f"    source: {c.uri}")


def run(args) -> int:
    cams = list_cameras(args.sysfs)
    arv = list_aravis_devices(include_fake=args.fake) if args.aravis else []
    firewire = None
    if args.firewire:
        firewire = list_firewire_cameras()
    if args.json:
        out = {"usb": [dict(c.__dict__, video_nodes=list(c.video_nodes), uri=c.uri) for c in cams],
               "aravis": [{"device_id": d, "uri": f"aravis:{d}"} for d in arv]}
        if firewire is not None:
            out["firewire"] = firewire.as_json()
        print(json.dumps(out, indent=1))
        return 0
    _print_usb(cams)
    if args.aravis:
        if not arv:
            print("no GenICam camera found by Aravis")
        for d in arv:
            print(f"GenICam {d}\n    source: aravis:{d}")
    if firewire is not None:
        print(firewire.text())
    return 0
