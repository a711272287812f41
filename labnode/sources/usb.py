"""Camera discovery (``labnode list-cameras``): USB video devices from sysfs, plus UVC devices
pyusb sees without a /dev/video node (no driver bound)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("labnode.sources")


@dataclass(frozen=True)
class UsbCamera:
    vendor_id: str  # 4 hex digits
    product_id: str
    manufacturer: str
    product: str
    serial: str
    bus_path: str  # USB port path, e.g. "1-2.3" (stable for a given physical port)
    video_nodes: tuple[str, ...]  # capture nodes, e.g. ("/dev/video0",)

    @property
    def uri(self) -> str:
        if self.serial:
            return f"v4l2:serial={self.serial}"
        return f"v4l2:{self.video_nodes[0]}" if self.video_nodes else ""


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace").strip()
    except OSError:
        return ""


def list_cameras(sysfs_root: str | os.PathLike = "/sys", use_pyusb: bool = True) -> list[UsbCamera]:
    """USB video devices from sysfs (``class/video4linux``), plus UVC devices pyusb sees that have
    no /dev/video node (driver not bound). Empty list on a machine without cameras."""
    root = Path(sysfs_root)
    by_usb: dict[str, dict] = {}
    v4l = root / "class" / "video4linux"
    if v4l.is_dir():
        for entry in sorted(v4l.iterdir(), key=lambda p: _natural(p.name)):
            if not entry.name.startswith("video"):
                continue
            # index 0 is the capture node; UVC cameras add a metadata node with index 1.
            if _read(entry / "index") not in ("", "0"):
                continue
            usb_dev = _usb_device_dir(entry / "device")
            if usb_dev is None:
                continue
            rec = by_usb.setdefault(str(usb_dev), {"dir": usb_dev, "nodes": []})
            rec["nodes"].append(f"/dev/{entry.name}")
    cams = []
    for rec in by_usb.values():
        d = rec["dir"]
        cams.append(UsbCamera(
            vendor_id=_read(d / "idVendor"), product_id=_read(d / "idProduct"),
            manufacturer=_read(d / "manufacturer"), product=_read(d / "product"), serial=_read(d / "serial"),
            bus_path=d.name, video_nodes=tuple(rec["nodes"]),
        ))
    if use_pyusb:
        known = {(c.vendor_id, c.product_id, c.serial) for c in cams}
        for c in _pyusb_video_devices():
            if (c.vendor_id, c.product_id, c.serial) not in known:
                cams.append(c)
    return cams


def _natural(name: str):
    digits = "".join(ch for ch in name if ch.isdigit())
    return (name.rstrip("0123456789"), int(digits) if digits else -1)


def _usb_device_dir(device_link: Path) -> Path | None:
    """The USB device directory (with idVendor) above a video4linux node's interface directory."""
    try:
        d = device_link.resolve()
    except OSError:
        return None
    for candidate in (d, *d.parents):
        if (candidate / "idVendor").is_file():
            return candidate
        if candidate.name in ("devices", "") or candidate == candidate.parent:
            break
    return None


def _pyusb_video_devices() -> list[UsbCamera]:
    try:
        import usb.core  # pyusb (20 ms), these two: only a listing of the cameras needs them, never a node
        import usb.util
    except ImportError:
        return []
    try:
        devices = list(usb.core.find(find_all=True))
    except Exception as exc:  # noqa: BLE001 - NoBackendError: libusb missing
        log.info("pyusb cannot enumerate USB devices: %s", exc)
        return []
    out = []
    for dev in devices:
        try:
            is_video = dev.bDeviceClass == 0x0E or any(
                intf.bInterfaceClass == 0x0E for cfg in dev for intf in cfg
            )
        except Exception:  # noqa: BLE001 - descriptor read denied
            continue
        if not is_video:
            continue

        def s(index):
            try:
                return usb.util.get_string(dev, index) or "" if index else ""
            except Exception:  # noqa: BLE001 - no permission to read strings
                return ""

        ports = ".".join(str(p) for p in (getattr(dev, "port_numbers", None) or ()))
        out.append(UsbCamera(
            vendor_id=f"{dev.idVendor:04x}", product_id=f"{dev.idProduct:04x}",
            manufacturer=s(dev.iManufacturer), product=s(dev.iProduct), serial=s(dev.iSerialNumber),
            bus_path=f"{dev.bus}-{ports}" if ports else str(dev.bus), video_nodes=(),
        ))
    return out
