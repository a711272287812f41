"""``dc1394:`` sources: IEEE 1394 IIDC (DCAM) cameras through libdc1394, with a DMA ring.

``dc1394:guid=0x00b09d01004b3c2a`` binds a camera by its GUID (``,unit=N`` for a multi-unit
device); ``dc1394:`` takes the first camera. ``read()`` never blocks for long: it polls the
capture's file descriptor with a timeout, so an unplugged camera or a bus reset becomes a
:class:`~labnode.sources.SourceError` that :class:`~labnode.sources.ResilientSource` retries.
"""

from __future__ import annotations

import ctypes
import logging
import re
import select
import threading
import time
from dataclasses import dataclass

import numpy as np

from labnode.firewire import binding as B
from labnode.firewire.convert import BYTES_PER_PIXEL, FILTER_NAMES, SUPPORTED, bayer_pattern, to_bgr
from labnode.sources import Frame, FrameSource, SourceError, SourceSettingsError

log = logging.getLogger(__name__)

ISO_BUDGET_UNITS = 4915  # 80 % of the 6144 allocation units in a 125 µs cycle (IEEE 1394, S1600 quadlet times)
ISO_SPEEDS = {100: B.Speed.S100, 200: B.Speed.S200, 400: B.Speed.S400, 800: B.Speed.S800,
              1600: B.Speed.S1600, 3200: B.Speed.S3200}
RATES = {r.fps: r for r in B.Framerate}
NO_CAMERA_HINT = ("libdc1394 finds no FireWire camera: either there is no FireWire bus (load firewire-ohci; "
                  "a card gives /dev/fw0) or this user may not open /dev/fw* (libdc1394 skips those devices "
                  "silently: a udev rule SUBSYSTEM==\"firewire\", ATTR{units}==\"*0x00a02d:*\", GROUP=\"video\", "
                  "MODE=\"0660\" and the user in group video; see docs/labnode.md)")


class Dc1394ConfigError(SourceError, SourceSettingsError):
    """Refused, not retried: no libdc1394, a camera this process never had open, a setting the
    camera lacks, a bus over budget. The node stops that camera; ``labnode run`` exits 2."""


# --------------------------------------------------------------------------- options


def parse_target(rest: str) -> tuple[int | None, int]:
    """``""`` -> (None, -1): the first camera; ``guid=0xHEX[,unit=N]`` -> (guid, unit or -1: any unit)."""
    if not rest:
        return None, -1
    m = re.fullmatch(r"guid=(?:0x)?([0-9A-Fa-f]{1,16})(?:,unit=(\d+))?", rest.strip())
    if not m:
        raise Dc1394ConfigError(f"dc1394:{rest}: expected dc1394:guid=0x<16 hex digits>[,unit=N] or dc1394: "
                         "(see labnode list-cameras --firewire)")
    return int(m.group(1), 16), int(m.group(2)) if m.group(2) is not None else -1


def video_mode(value: object) -> B.VideoMode:
    """``640x480_YUV422``, ``FORMAT7_0``, ... (case-insensitive): the IIDC modes the node converts."""
    if isinstance(value, B.VideoMode):
        mode = value
    else:
        mode = {m.label.upper(): m for m in B.VideoMode}.get(str(value).strip().upper())
    if mode is None or not (mode.is_format7 or fixed_mode_coding(mode) in SUPPORTED):
        usable = [m.label for m in B.VideoMode if m.is_format7 or fixed_mode_coding(m) in SUPPORTED]
        raise ValueError(f"mode {value!r} is not one of {', '.join(usable)}")
    return mode


def fixed_mode_coding(mode: B.VideoMode) -> B.ColorCoding | None:
    label = mode.label
    if mode.is_format7 or "_" not in label:
        return None
    return B.ColorCoding.__members__.get(label.partition("_")[2])


def fixed_mode_size(mode: B.VideoMode) -> tuple[int, int]:
    w, _, h = mode.label.partition("_")[0].partition("x")
    return int(w), int(h)


def _fps(value: object) -> float:
    rate = float(value)  # type: ignore[arg-type]
    if rate not in RATES:
        raise ValueError(f"fps {value!r} is not an IIDC rate ({', '.join(f'{r:g}' for r in RATES)})")
    return rate


def _iso(value: object) -> int:
    speed = int(str(value).upper().removeprefix("S"))
    if speed not in ISO_SPEEDS:
        raise ValueError(f"iso {value!r} must be one of {', '.join(map(str, ISO_SPEEDS))} (Mbit/s)")
    return speed


def _ints(value: object, n: int, what: str) -> tuple[int, ...]:
    parts = value if isinstance(value, (list, tuple)) else str(value).split(",")
    out = tuple(int(p) for p in parts)
    if len(out) != n or min(out) < 0:
        raise ValueError(f"{what} needs {n} non-negative integers, got {value!r}")
    return out


def _roi(value: object) -> tuple[int, ...]:
    return _ints(value, 4, "roi (left,top,width,height)")


def _white_balance(value: object) -> tuple[int, ...]:
    return _ints(value, 2, "white_balance (u_b,v_r)")


def _coding(value: object) -> B.ColorCoding:
    coding = value if isinstance(value, B.ColorCoding) else B.ColorCoding.__members__.get(str(value).strip().upper())
    if coding not in SUPPORTED:
        raise ValueError(f"coding {value!r} must be one of {', '.join(c.name for c in SUPPORTED)}")
    return coding


# --------------------------------------------------------------------------- the bus budget


@dataclass(frozen=True)
class BandwidthClaim:
    uri: str
    units: int  # dc1394_video_get_bandwidth_usage: allocation units per 125 µs cycle
    what: str  # e.g. "640x480_YUV422 at 30 fps, S400"


class BusBudget:
    """The isochronous budget of each FireWire bus, as seen by this process: the cameras one node
    opens. libdc1394 does not tell which card a camera hangs on, so the ``bus`` option names it."""

    def __init__(self, budget: int = ISO_BUDGET_UNITS):
        self.budget = budget
        self._claims: dict[str, dict[int, BandwidthClaim]] = {}
        self._lock = threading.Lock()

    def claim(self, bus: str, owner: int, claim: BandwidthClaim, cheaper: str) -> None:
        """Take ``claim.units`` on ``bus`` for ``owner`` or raise one line with the figures."""
        with self._lock:
            others = {k: c for k, c in self._claims.get(bus, {}).items() if k != owner}
            used = sum(c.units for c in others.values())
            if used + claim.units > self.budget:
                held = ", ".join(f"{c.uri} holds {c.units} ({c.what})" for c in others.values())
                raise Dc1394ConfigError(
                    f"{claim.uri}: FireWire bus {bus} is over its isochronous budget: this camera needs "
                    f"{claim.units} units ({claim.what}) and {held}: {used + claim.units} > {self.budget}; "
                    f"{cheaper}, or put a camera on another FireWire card (option bus=)")
            self._claims.setdefault(bus, {})[owner] = claim

    def release(self, bus: str, owner: int) -> None:
        with self._lock:
            self._claims.get(bus, {}).pop(owner, None)

    def used(self, bus: str) -> int:
        with self._lock:
            return sum(c.units for c in self._claims.get(bus, {}).values())


BUSES = BusBudget()
_OPENED: set[tuple[int | None, int]] = set()  # cameras this process has had open: later failures are retried
_OPENED_LOCK = threading.Lock()


def _cheaper(units: int, speed: int, fps: float | None) -> str:
    """What to lower, with the figure libdc1394 would give (fixed modes: the packet halves with the rate)."""
    if fps is None:
        return "lower packet_size or the roi (Format7 cost follows the packet size)"
    shift = 2 ** (B.Speed.S1600 - ISO_SPEEDS[speed]) if speed < 1600 else 1
    half = ((units // shift - 3) // 2 + 3) * shift
    lower = [r for r in RATES if r < fps]
    tip = f"lower fps ({max(lower):g} fps needs {half})" if lower else "lower the rate"
    return f"{tip} or choose a smaller mode (MONO8, a Format7 roi)"


# --------------------------------------------------------------------------- the source


@dataclass(frozen=True)
class FeatureSettings:
    """The camera features the user fixed, and when the others (left to the camera's auto loops) lock."""

    given: dict[str, int]  # brightness, exposure, shutter, gain: the camera's own units
    white_balance: tuple[int, ...] | None  # (u_b, v_r), or None: the camera's auto white balance
    lock_at: int  # the frame at which the auto features are locked (-1: never)


@dataclass(frozen=True)
class Dc1394Identity:
    """The camera a source opened, as libdc1394 reports it."""

    guid: int
    unit: int
    vendor: str
    model: str


class Dc1394Source(FrameSource):
    """An IIDC camera through libdc1394: fixed mode and rate (or Format7 ROI), DMA ring of
    ``n_buffers``, features fixed, frames copied out and converted to BGR before the buffer goes back.

    ``Frame.timestamp`` is libdc1394's start-of-frame time (corrected with the bus cycle timer),
    not the dequeue time. When frames queue up, ``read()`` serves the newest (``skipped`` counts
    the others); corrupt frames are dropped (``dropped``); no frame for ``timeout_s`` is a failure.
    """

    OPTIONS = {"mode": video_mode, "fps": _fps, "iso": _iso, "roi": _roi, "packet_size": int, "coding": _coding,
               "shutter": int, "gain": int, "exposure": int, "brightness": int, "white_balance": _white_balance,
               "bayer": bayer_pattern, "n_buffers": int, "timeout_s": float, "lock": bool, "settle_frames": int,
               "bus": str}
    FEATURES = {"brightness": B.Feature.BRIGHTNESS, "exposure": B.Feature.EXPOSURE, "shutter": B.Feature.SHUTTER,
                "gain": B.Feature.GAIN}

    def __init__(self, target: str = "", *, mode: B.VideoMode = B.VideoMode.M640x480_YUV422,
                 fps: float | None = None, iso: int = 400, roi: tuple[int, ...] | None = None,
                 packet_size: int | None = None, coding: B.ColorCoding | None = None, shutter: int | None = None,
                 gain: int | None = None, exposure: int | None = None, brightness: int | None = None,
                 white_balance: tuple[int, ...] | None = None, bayer: str | None = None, n_buffers: int = 8,
                 timeout_s: float = 2.0, lock: bool = True, settle_frames: int = 30, bus: str = "0"):
        self.uri = f"dc1394:{target}"
        self._key = parse_target(target)
        mode = video_mode(mode)
        if mode.is_format7 and fps is not None:
            raise Dc1394ConfigError(f"{self.uri}: a Format7 mode sets its rate through packet_size, not fps")
        if not mode.is_format7 and (roi or packet_size or coding):
            raise Dc1394ConfigError(f"{self.uri}: roi, packet_size and coding are for Format7 modes (mode=FORMAT7_0)")
        if n_buffers < 2 or timeout_s <= 0:
            raise Dc1394ConfigError(f"{self.uri}: n_buffers must be >= 2 and timeout_s > 0")
        self.mode, self.iso, self.bus, self.bayer, self.timeout_s = mode, _iso(iso), bus, bayer, timeout_s
        self.dropped = 0  # corrupt frames
        self.skipped = 0  # complete frames passed over because a newer one was waiting
        self._index = 0
        given = {name: v for name, v in (("brightness", brightness), ("exposure", exposure), ("shutter", shutter),
                                         ("gain", gain)) if v is not None}
        self.features = FeatureSettings(given, white_balance, settle_frames if lock else -1)
        self._ctx = self._cam = None
        self.claim: BandwidthClaim | None = None  # this camera's share of its bus, once claimed
        self._poll: select.poll | None = None  # the capture's descriptor, once capturing
        try:
            self.lib = B.load()
        except B.LibraryMissing as exc:
            raise Dc1394ConfigError(f"{self.uri}: {exc}") from None
        try:
            self._open_camera()
            what = self._configure(fps, roi, packet_size, coding)
            self._set_features()
            self._claim_bandwidth(what)
            self._start(n_buffers)
            if self.features.lock_at == 0:
                self._lock_auto_features()
        except BaseException:
            self.close()
            raise
        with _OPENED_LOCK:
            _OPENED.add(self._key)

    # --- opening
    def _refuse(self, message: str) -> SourceError:
        """A camera this process has had open may come back (retry); one it never had is a set-up error."""
        with _OPENED_LOCK:
            seen = self._key in _OPENED
        return (SourceError if seen else Dc1394ConfigError)(f"{self.uri}: {message}")

    def _call(self, code: int, what: str) -> None:
        """Check a return code: a refused setting is a set-up error; trouble on the bus may pass."""
        try:
            self.lib.check(code, what)
        except B.Dc1394Error as exc:
            if code in B.TRANSIENT_ERRORS:
                raise self._refuse(str(exc)) from None
            raise Dc1394ConfigError(f"{self.uri}: {exc}") from None

    def _open_camera(self) -> None:
        lib = self.lib
        self._ctx = lib.dc1394_new()
        if not self._ctx:
            raise self._refuse(f"libdc1394 cannot start (no FireWire stack?); {NO_CAMERA_HINT}")
        try:
            found = enumerate_ids(lib, self._ctx)
        except B.Dc1394Error as exc:
            raise self._refuse(f"{exc}; {NO_CAMERA_HINT}") from None
        guid, unit = self._key
        if not found:
            raise self._refuse(("" if guid is None else f"no camera with GUID 0x{guid:016x}: ") + NO_CAMERA_HINT)
        if guid is None:
            guid, unit = found[0]
        elif not any(g == guid and unit in (-1, u) for g, u in found):
            listed = ", ".join(f"0x{g:016x}" for g, _ in found)
            raise self._refuse(f"no camera with GUID 0x{guid:016x} among the {len(found)} found ({listed}); "
                               "or this user may not open its /dev/fw* (group video)")
        cam = lib.dc1394_camera_new_unit(self._ctx, guid, unit)
        if not cam:
            raise self._refuse(f"cannot open camera 0x{guid:016x} (unplugged, or no permission on its /dev/fw*?)")
        self._cam = cam
        self.camera = Dc1394Identity(guid, cam.contents.unit, (cam.contents.vendor or b"").decode(errors="replace"),
                                     (cam.contents.model or b"").decode(errors="replace"))
        # A crashed earlier run can leave the camera streaming; modes cannot change while it does.
        self._call(lib.dc1394_video_set_transmission(cam, B.OFF), "transmission off")

    @property
    def bandwidth_units(self) -> int:
        """Allocation units per 125 µs bus cycle this camera's stream takes (0 before it is claimed)."""
        return self.claim.units if self.claim is not None else 0

    def _configure(self, fps: float | None, roi, packet_size: int | None, coding) -> str:
        """Set the mode, rate (or Format7 ROI) and bus speed; returns what the stream is, for messages."""
        lib, cam, mode = self.lib, self._cam, self.mode
        if self.iso >= 800 and not cam.contents.bmode_capable:
            raise Dc1394ConfigError(f"{self.uri}: iso={self.iso} needs a 1394B camera; {self.camera.model} is 1394a "
                                    "(use 400)")
        op = B.OperationMode.B1394 if self.iso >= 800 else B.OperationMode.LEGACY
        self._call(lib.dc1394_video_set_operation_mode(cam, op), "operation mode")
        self._call(lib.dc1394_video_set_iso_speed(cam, ISO_SPEEDS[self.iso]), f"iso speed S{self.iso}")
        modes = supported_modes(lib, cam)
        if mode not in modes:
            raise Dc1394ConfigError(f"{self.uri}: {self.camera.model} does not offer mode {mode.label} "
                                    f"(it offers {', '.join(m.label for m in modes)})")
        self._call(lib.dc1394_video_set_mode(cam, mode), f"mode {mode.label}")
        if mode.is_format7:
            return self._configure_format7(roi, packet_size, coding)
        fps = 15.0 if fps is None else fps  # the paper's rate; two VGA cameras fit one S400 bus
        rates = supported_rates(lib, cam, mode)
        if fps not in rates:
            raise Dc1394ConfigError(f"{self.uri}: {mode.label} runs at {', '.join(f'{r:g}' for r in rates)} fps "
                                    f"on {self.camera.model}, not {fps:g}")
        self._call(lib.dc1394_video_set_framerate(cam, RATES[fps]), f"{fps:g} fps")
        self.fps, self.size, self.coding = fps, fixed_mode_size(mode), fixed_mode_coding(mode)
        return f"{mode.label} at {fps:g} fps, S{self.iso}"

    def _configure_format7(self, roi, packet_size: int | None, coding) -> str:
        lib, cam, mode = self.lib, self._cam, self.mode
        if roi is None:
            w, h = ctypes.c_uint32(), ctypes.c_uint32()
            self._call(lib.dc1394_format7_get_max_image_size(cam, mode, ctypes.byref(w), ctypes.byref(h)),
                       "Format7 maximum size")
            roi = (0, 0, w.value, h.value)
        want = B.QUERY_FROM_CAMERA if coding is None else coding
        self._call(lib.dc1394_format7_set_roi(cam, mode, want, packet_size or B.USE_RECOMMENDED, *roi),
                   f"Format7 roi {','.join(map(str, roi))}")
        got = [ctypes.c_int()] + [ctypes.c_uint32() for _ in range(5)]
        self._call(lib.dc1394_format7_get_roi(cam, mode, *map(ctypes.byref, got)), "Format7 roi")
        code, psize, _, _, w, h = (v.value for v in got)
        if code not in SUPPORTED:
            raise Dc1394ConfigError(f"{self.uri}: {mode.label} delivers {B.ColorCoding(code).name}; "
                                    f"give coding= one of {', '.join(c.name for c in SUPPORTED)}")
        ppf = ctypes.c_uint32()
        self._call(lib.dc1394_format7_get_packets_per_frame(cam, mode, ctypes.byref(ppf)), "packets per frame")
        self.coding, self.size = B.ColorCoding(code), (w, h)
        self.fps = 8000.0 / ppf.value if ppf.value else 0.0  # one packet per 125 µs bus cycle
        return f"{mode.label} {w}x{h} {self.coding.name}, {psize}-byte packets, S{self.iso}"

    def _set_features(self) -> None:
        lib, cam = self.lib, self._cam
        for name, value in self.features.given.items():
            feature = self.FEATURES[name]
            lo, hi = self._feature_range(feature, name)
            if not lo <= value <= hi:
                raise Dc1394ConfigError(f"{self.uri}: {name}={value} is outside {self.camera.model}'s range {lo}..{hi}")
            self._call(lib.dc1394_feature_set_mode(cam, feature, B.FeatureMode.MANUAL), f"{name} manual")
            self._call(lib.dc1394_feature_set_value(cam, feature, value), f"{name}={value}")
        if self.features.white_balance is not None:
            self._feature_range(B.Feature.WHITE_BALANCE, "white_balance")
            self._call(lib.dc1394_feature_set_mode(cam, B.Feature.WHITE_BALANCE, B.FeatureMode.MANUAL),
                       "white balance manual")
            self._call(lib.dc1394_feature_whitebalance_set_value(cam, *self.features.white_balance), "white balance")

    def _feature_range(self, feature: B.Feature, name: str) -> tuple[int, int]:
        present, lo, hi = ctypes.c_int(), ctypes.c_uint32(), ctypes.c_uint32()
        code = self.lib.dc1394_feature_is_present(self._cam, feature, ctypes.byref(present))
        if code != B.SUCCESS or not present.value:
            raise Dc1394ConfigError(f"{self.uri}: {self.camera.model} has no {name} control")
        self._call(self.lib.dc1394_feature_get_boundaries(self._cam, feature, ctypes.byref(lo), ctypes.byref(hi)),
                   f"{name} range")
        return lo.value, hi.value

    def _claim_bandwidth(self, what: str) -> None:
        units = ctypes.c_uint32()
        self._call(self.lib.dc1394_video_get_bandwidth_usage(self._cam, ctypes.byref(units)), "bandwidth usage")
        claim = BandwidthClaim(self.uri, units.value, what)
        fps = None if self.mode.is_format7 else self.fps
        BUSES.claim(self.bus, id(self), claim, _cheaper(units.value, self.iso, fps))
        self.claim = claim

    def _start(self, n_buffers: int) -> None:
        lib, cam = self.lib, self._cam
        code = lib.dc1394_capture_setup(cam, n_buffers, B.CAPTURE_FLAGS_DEFAULT)
        if code == B.NO_BANDWIDTH:
            raise self._refuse(f"capture setup: {lib.error_string(code)}: the bus has fewer than "
                               f"{self.claim.units} units free ({self.claim.what}; another process's cameras?)")
        self._call(code, "capture setup")
        self._poll = select.poll()  # poll, not select.select: no FD_SETSIZE limit on the descriptor
        self._poll.register(lib.dc1394_capture_get_fileno(cam), select.POLLIN | select.POLLPRI)
        self._call(lib.dc1394_video_set_transmission(cam, B.ON), "transmission on")

    # --- frames
    def read(self) -> Frame | None:
        deadline = time.monotonic() + self.timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SourceError(f"{self.uri}: no frame for {self.timeout_s:.1f} s (camera unplugged or bus reset?)")
            events = self._poll.poll(max(1, int(remaining * 1000)))
            if any(ev & (select.POLLERR | select.POLLHUP | select.POLLNVAL) for _, ev in events):
                raise SourceError(f"{self.uri}: the capture device hung up (camera unplugged or bus reset?)")
            if not events:
                continue
            frame = self._dequeue_newest()
            if frame is None:
                continue
            try:
                if self.lib.dc1394_capture_is_frame_corrupt(self._cam, frame):
                    self.dropped += 1
                    continue
                image, stamp_us = self._copy_out(frame.contents), frame.contents.timestamp
            finally:
                self._enqueue(frame)
            out = Frame(image, self._index, stamp_us / 1e6 if stamp_us else time.time())
            self._index += 1
            if self._index == self.features.lock_at:
                self._lock_auto_features()
            return out

    def _dequeue(self):
        frame = ctypes.POINTER(B.VideoFrame)()
        code = self.lib.dc1394_capture_dequeue(self._cam, B.CapturePolicy.POLL, ctypes.byref(frame))
        if code != B.SUCCESS:
            raise SourceError(f"{self.uri}: dequeue: {self.lib.error_string(code)} (camera unplugged or bus reset?)")
        return frame if frame else None

    def _dequeue_newest(self):
        """The newest frame in the ring; older ones go straight back (the node must not work through a queue)."""
        frame = self._dequeue()
        while frame is not None and frame.contents.frames_behind > 0:
            newer = self._dequeue()
            if newer is None:
                break
            self._enqueue(frame)
            self.skipped += 1
            frame = newer
        return frame

    def _enqueue(self, frame) -> None:
        code = self.lib.dc1394_capture_enqueue(self._cam, frame)
        if code != B.SUCCESS:
            raise SourceError(f"{self.uri}: enqueue: {self.lib.error_string(code)}")

    def _copy_out(self, f: B.VideoFrame) -> np.ndarray:
        """The frame as BGR, in memory of our own (the DMA buffer is reused once enqueued)."""
        w, h = int(f.size[0]), int(f.size[1])
        coding = f.color_coding
        stride = int(f.stride) or w * BYTES_PER_PIXEL.get(coding, 1)
        raw = np.frombuffer((ctypes.c_uint8 * (stride * h)).from_address(f.image), np.uint8).reshape(h, stride)
        bayer = self.bayer
        if bayer is None and coding == B.ColorCoding.RAW8:
            bayer = FILTER_NAMES.get(f.color_filter)
        order = f.yuv_byte_order if f.yuv_byte_order in (B.ByteOrder.UYVY, B.ByteOrder.YUYV) else B.ByteOrder.UYVY
        try:
            image = to_bgr(raw, w, coding, byte_order=order, bayer=bayer)
        except ValueError as exc:
            raise SourceError(f"{self.uri}: {exc}") from None
        return image if image.base is None else image.copy()

    def _lock_auto_features(self) -> None:
        """After ``settle_frames``, freeze what the camera's auto loops found (a stable image for the background)."""
        for name, feature in {**self.FEATURES, "white_balance": B.Feature.WHITE_BALANCE}.items():
            if name in self.features.given or (name == "white_balance" and self.features.white_balance is not None):
                continue
            current = ctypes.c_int()
            if self.lib.dc1394_feature_get_mode(self._cam, feature, ctypes.byref(current)) != B.SUCCESS:
                continue  # the camera lacks it
            if current.value == B.FeatureMode.AUTO:
                code = self.lib.dc1394_feature_set_mode(self._cam, feature, B.FeatureMode.MANUAL)
                if code != B.SUCCESS:
                    log.warning("%s: could not lock %s: %s", self.uri, name, self.lib.error_string(code))

    def close(self) -> None:
        lib, cam = getattr(self, "lib", None), self._cam
        if self.claim is not None:
            BUSES.release(self.bus, id(self))
            self.claim = None
        if cam is not None:
            lib.dc1394_video_set_transmission(cam, B.OFF)  # errors ignored: the camera may be gone
            if self._poll is not None:  # capturing
                lib.dc1394_capture_stop(cam)
                self._poll = None
            lib.dc1394_camera_free(cam)
            self._cam = None
        if self._ctx:
            lib.dc1394_free(self._ctx)
            self._ctx = None


# --------------------------------------------------------------------------- queries shared with the listing


def enumerate_ids(lib: B.Lib, ctx) -> list[tuple[int, int]]:
    """(GUID, unit) of every camera libdc1394 can open now."""
    lst = ctypes.POINTER(B.CameraList)()
    lib.check(lib.dc1394_camera_enumerate(ctx, ctypes.byref(lst)), "camera enumeration")
    try:
        return [(lst.contents.ids[i].guid, lst.contents.ids[i].unit) for i in range(lst.contents.num)]
    finally:
        lib.dc1394_camera_free_list(lst)


def supported_modes(lib: B.Lib, cam) -> list[B.VideoMode]:
    modes = B.VideoModes()
    lib.check(lib.dc1394_video_get_supported_modes(cam, ctypes.byref(modes)), "supported modes")
    return [B.VideoMode(m) for m in modes.modes[: modes.num] if m in B.VideoMode._value2member_map_]


def supported_rates(lib: B.Lib, cam, mode: B.VideoMode) -> list[float]:
    rates = B.Framerates()
    lib.check(lib.dc1394_video_get_supported_framerates(cam, mode, ctypes.byref(rates)), "supported rates")
    return [B.Framerate(r).fps for r in rates.framerates[: rates.num] if r in B.Framerate._value2member_map_]
