"""``labnode list-cameras --firewire``: the IIDC cameras libdc1394 can open, with their modes and rates.

Listing only reads the cameras' registers (it never switches transmission), so it is safe while
a node streams from them.
"""

from __future__ import annotations

import ctypes
from collections import Counter
from dataclasses import dataclass

from labnode.firewire import binding as B
from labnode.firewire.source import NO_CAMERA_HINT, enumerate_ids, supported_modes, supported_rates


@dataclass(frozen=True)
class ModeInfo:
    mode: str  # the name the ``mode`` option takes, e.g. 640x480_YUV422 or FORMAT7_0
    rates: tuple[float, ...] = ()  # fps, fixed modes
    max_size: tuple[int, int] | None = None  # Format7: the largest roi
    codings: tuple[str, ...] = ()  # Format7: colour codings offered

    def text(self) -> str:
        if self.max_size is None:
            return f"{self.mode} @ {'/'.join(f'{r:g}' for r in self.rates)} fps"
        return f"{self.mode} up to {self.max_size[0]}x{self.max_size[1]} ({', '.join(self.codings)})"


@dataclass(frozen=True)
class FirewireCamera:
    guid: int
    unit: int
    vendor: str
    model: str
    vendor_id: int
    model_id: int
    bmode: bool  # 1394B capable (S800 and up)
    modes: tuple[ModeInfo, ...]
    uri: str
    error: str = ""  # set when the camera enumerates but cannot be opened or read

    def as_dict(self) -> dict:
        return {"guid": f"0x{self.guid:016x}", "unit": self.unit, "vendor": self.vendor, "model": self.model,
                "vendor_id": f"0x{self.vendor_id:06x}", "model_id": f"0x{self.model_id:06x}", "bmode": self.bmode,
                "modes": [{"mode": m.mode, "rates": list(m.rates),
                           "max_size": list(m.max_size) if m.max_size else None, "codings": list(m.codings)}
                          for m in self.modes],
                "source": self.uri, "error": self.error}


@dataclass(frozen=True)
class FirewireListing:
    cameras: tuple[FirewireCamera, ...]
    note: str = ""  # why the list is empty (no library, no bus, no permission)

    def as_json(self) -> list[dict]:
        return [c.as_dict() for c in self.cameras]

    def text(self) -> str:
        if not self.cameras:
            return f"no FireWire camera found: {self.note}"
        out = []
        for c in self.cameras:
            out.append(f"FireWire {c.guid:016x} unit {c.unit}  {c.vendor} {c.model}{'  (1394B)' if c.bmode else ''}")
            if c.error:
                out.append(f"    cannot read it: {c.error}")
            else:
                out.append(f"    modes: {'; '.join(m.text() for m in c.modes)}")
            out.append(f"    source: {c.uri}")
        return "\n".join(out)


def list_firewire_cameras(lib: B.Lib | None = None) -> FirewireListing:
    """Every camera libdc1394 sees; an empty listing with the reason when there is none."""
    try:
        lib = lib or B.load()
    except B.LibraryMissing as exc:
        return FirewireListing((), str(exc))
    ctx = lib.dc1394_new()
    if not ctx:
        return FirewireListing((), f"libdc1394 cannot start (no FireWire stack?); {NO_CAMERA_HINT}")
    try:
        ids = enumerate_ids(lib, ctx)
        per_guid = Counter(g for g, _ in ids)
        cams = tuple(_describe(lib, ctx, guid, unit, per_guid[guid] > 1) for guid, unit in ids)
    except B.Dc1394Error as exc:
        return FirewireListing((), f"{exc}; {NO_CAMERA_HINT}")
    finally:
        lib.dc1394_free(ctx)
    return FirewireListing(cams, "" if cams else NO_CAMERA_HINT)


def _describe(lib: B.Lib, ctx, guid: int, unit: int, with_unit: bool) -> FirewireCamera:
    uri = f"dc1394:guid=0x{guid:016x}" + (f",unit={unit}" if with_unit else "")
    cam = lib.dc1394_camera_new_unit(ctx, guid, unit)
    if not cam:
        return FirewireCamera(guid, unit, "", "", 0, 0, False, (), uri, "cannot open (no permission on /dev/fw*?)")
    try:
        c = cam.contents
        base = dict(guid=guid, unit=c.unit, vendor=(c.vendor or b"").decode(errors="replace"),
                    model=(c.model or b"").decode(errors="replace"), vendor_id=c.vendor_id, model_id=c.model_id,
                    bmode=bool(c.bmode_capable), uri=uri)
        try:
            modes = tuple(_mode_info(lib, cam, m) for m in supported_modes(lib, cam))
        except B.Dc1394Error as exc:
            return FirewireCamera(modes=(), error=str(exc), **base)
        return FirewireCamera(modes=modes, **base)
    finally:
        lib.dc1394_camera_free(cam)


def _mode_info(lib: B.Lib, cam, mode: B.VideoMode) -> ModeInfo:
    if not mode.is_format7:
        return ModeInfo(mode.label, tuple(supported_rates(lib, cam, mode)))
    w, h = ctypes.c_uint32(), ctypes.c_uint32()
    lib.check(lib.dc1394_format7_get_max_image_size(cam, mode, ctypes.byref(w), ctypes.byref(h)), "Format7 size")
    codings = B.ColorCodings()
    lib.check(lib.dc1394_format7_get_color_codings(cam, mode, ctypes.byref(codings)), "Format7 codings")
    known = B.ColorCoding._value2member_map_
    names = tuple(B.ColorCoding(c).name for c in codings.codings[: codings.num] if c in known)
    return ModeInfo(mode.label, (), (w.value, h.value), names)
