"""Frame sources behind one interface, chosen by a URI.

- ``v4l2:/dev/video0``, ``v4l2:0`` or ``v4l2:serial=XXXX``: USB webcams through OpenCV's V4L2
  backend, fixed resolution / frame rate / pixel format, exposure and white balance locked.
- ``aravis:<device-id>`` (or ``aravis:`` for the first device): GenICam cameras through
  Aravis 0.8 via PyGObject, with a stream and a buffer pool. ``aravis:Fake_1`` is
  Aravis's built-in fake camera.
- ``dc1394:guid=0x...`` (or ``dc1394:``): FireWire IIDC cameras through libdc1394 (``labnode.firewire``).
- ``file:PATH``: recorded video through OpenCV, paced at the recorded frame rate or as
  fast as possible, optionally looping.

Options come as keyword arguments (``open_source(uri, loop=True)``) or as a query string
on the URI (``file:run.mp4?loop=true&pace=false``); unknown options are refused.

``read()`` blocks for the next :class:`Frame`, returns ``None`` when a stream has ended
cleanly (end of a non-looping file) and raises :class:`SourceError` when the device fails.
:class:`ResilientSource` turns failures into logged, counted retries with back-off, so
a bad camera never takes the node down.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

log = logging.getLogger(__name__)


class SourceError(RuntimeError):
    """The source failed (cannot open, device gone, read error); it may work after a reopen."""


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # BGR uint8 (H, W, 3)
    index: int  # frame number in the stream: position in the file, or count since the device opened
    timestamp: float  # s, capture time, time.time() clock


class FrameSource:
    """Base class: ``read()``, ``fps``, ``size`` (width, height), ``close()``, context manager."""

    OPTIONS: dict[str, Callable[[object], object]] = {}  # keyword options of the constructor -> type/converter
    uri: str = ""
    fps: float = 0.0
    size: tuple[int, int] = (0, 0)

    def read(self) -> Frame | None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _parse_bool(value: object, name: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"option {name}={value!r} is not a boolean")


def _coerce(opts: dict, spec: dict[str, type], scheme: str) -> dict:
    unknown = set(opts) - set(spec)
    if unknown:
        raise ValueError(f"unknown option(s) for {scheme}: {', '.join(sorted(unknown))} (known: {', '.join(sorted(spec))})")
    out = {}
    for name, value in opts.items():
        kind = spec[name]
        try:
            if kind is bool:
                out[name] = _parse_bool(value, name)
            elif value is None:
                out[name] = None
            else:
                out[name] = kind(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"option {name}={value!r} for {scheme}: {exc}") from exc
    return out


# --------------------------------------------------------------------------- file:


class FileSource(FrameSource):
    """Recorded video through OpenCV. ``pace``: deliver at the recorded frame rate (else as fast
    as decoding goes); ``loop``: start again at the end; ``fps``: override a missing/odd rate."""

    OPTIONS = {"pace": bool, "loop": bool, "fps": float}

    def __init__(self, path: str | os.PathLike, *, pace: bool = True, loop: bool = False, fps: float | None = None):
        self.path = Path(path)
        self.uri = f"file:{path}"
        self.pace = pace
        self.loop = loop
        self._cap = self._open()
        rate = fps or self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(rate) if rate and np.isfinite(rate) and 0 < rate < 1000 else 30.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.size = (int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self._index = 0
        self._t0 = time.monotonic()

    def _open(self) -> cv2.VideoCapture:
        if not self.path.is_file():
            raise SourceError(f"{self.path}: no such video file")
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"{self.path}: OpenCV cannot open this video")
        return cap

    def read(self) -> Frame | None:
        ok, image = self._cap.read()
        if not ok:
            # A file that stops well before its announced length was truncated or damaged.
            if self.frame_count and self._index < self.frame_count - 1:
                raise SourceError(f"{self.path}: read failed at frame {self._index} of {self.frame_count}")
            if self._index == 0:
                raise SourceError(f"{self.path}: no frame could be decoded")
            if not self.loop:
                return None
            self._cap.release()
            self._cap = self._open()
            self._index = 0
            self._t0 = time.monotonic()
            ok, image = self._cap.read()
            if not ok:
                raise SourceError(f"{self.path}: read failed after rewinding")
        if self.pace:
            due = self._t0 + self._index / self.fps
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -1.0:  # fell far behind (suspended, overloaded): do not burst to catch up
                self._t0 = time.monotonic() - self._index / self.fps
        frame = Frame(_to_bgr(image), self._index, time.time())
        self._index += 1
        return frame

    def close(self) -> None:
        self._cap.release()


def _to_bgr(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


# --------------------------------------------------------------------------- v4l2:


def _fourcc(value: object) -> str:
    """A V4L2 pixel format code; checked with the other options, so a config check catches it."""
    text = str(value)
    if len(text) != 4:
        raise ValueError(f"fourcc {text!r} must be 4 characters, e.g. MJPG or YUYV")
    return text


class V4L2Source(FrameSource):
    """A USB webcam through OpenCV's V4L2 backend, with settings fixed for background subtraction.

    Auto-exposure and auto-white-balance run for ``settle_frames`` frames after opening (so the
    image starts well exposed) and are then locked, where the camera allows it.
    """

    OPTIONS = {"width": int, "height": int, "fps": float, "fourcc": _fourcc, "lock": bool, "settle_frames": int,
               "exposure": float}

    def __init__(self, device: str, *, width: int = 640, height: int = 480, fps: float = 30.0, fourcc: str = "MJPG",
                 lock: bool = True, settle_frames: int = 30, exposure: float | None = None):
        fourcc = _fourcc(fourcc)
        self.device = device
        self.uri = f"v4l2:{device}"
        node = resolve_v4l2_device(device)
        self.node = node
        cap = cv2.VideoCapture(int(node) if node.isdigit() else node, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"{node}: cannot open with V4L2 (unplugged, busy, or no permission on the device?)")
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a stale queue
        self._cap = cap
        self.size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or fps)
        if self.size != (width, height):
            log.warning("%s: asked for %dx%d, camera gives %dx%d", node, width, height, *self.size)
        self._lock = lock
        self._settle = settle_frames
        self._exposure = exposure
        self._index = 0
        if lock and settle_frames <= 0:
            self._lock_controls()

    def _lock_controls(self) -> None:
        cap = self._cap
        # V4L2 backend: CAP_PROP_AUTO_EXPOSURE 1 = manual, 3 = aperture priority (auto).
        ok_ae = cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)
        if self._exposure is not None:
            cap.set(cv2.CAP_PROP_EXPOSURE, self._exposure)
        ok_wb = cap.set(cv2.CAP_PROP_AUTO_WB, 0)
        if not (ok_ae and ok_wb):
            log.warning("%s: could not lock %s", self.node,
                        " and ".join(n for n, ok in (("auto-exposure", ok_ae), ("white balance", ok_wb)) if not ok))

    def read(self) -> Frame | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            raise SourceError(f"{self.node}: read failed (camera unplugged or stalled?)")
        if self._lock and self._index == self._settle and self._settle > 0:
            self._lock_controls()
        frame = Frame(_to_bgr(image), self._index, time.time())
        self._index += 1
        return frame

    def close(self) -> None:
        self._cap.release()


def resolve_v4l2_device(device: str, sysfs_root: str | os.PathLike = "/sys") -> str:
    """``/dev/videoN`` or ``N`` as given; ``serial=XXXX`` -> the capture node of that USB camera now."""
    if device.startswith("serial="):
        serial = device.partition("=")[2]
        cams = [c for c in list_cameras(sysfs_root, use_pyusb=False) if c.serial == serial and c.video_nodes]
        if not cams:
            raise SourceError(f"no USB camera with serial {serial!r} has a /dev/video node now (see: labnode list-cameras)")
        return cams[0].video_nodes[0]
    return device


# --------------------------------------------------------------------------- aravis:


def import_aravis():
    """The Aravis 0.8 GObject module; raises ImportError with an install hint if missing."""
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis  # noqa: WPS433
    except (ImportError, ValueError) as exc:
        raise ImportError(
            "Aravis 0.8 via PyGObject is not available "
            "(apt-get install gir1.2-aravis-0.8, and pip install 'camnet[genicam]')"
        ) from exc
    return Aravis


_ARV_LOCK = threading.Lock()  # Aravis device discovery is not thread-safe

_BAYER = {
    "BayerRG8": cv2.COLOR_BayerRGGB2BGR,
    "BayerGR8": cv2.COLOR_BayerGRBG2BGR,
    "BayerGB8": cv2.COLOR_BayerGBRG2BGR,
    "BayerBG8": cv2.COLOR_BayerBGGR2BGR,
}
_ARV_FORMAT_PREFERENCE = ("BGR8", "RGB8", "BayerRG8", "BayerGR8", "BayerGB8", "BayerBG8", "Mono8")


class AravisSource(FrameSource):
    """A GenICam camera through Aravis: continuous acquisition into a pool of ``n_buffers`` buffers.

    Incomplete buffers are dropped and counted; ``max_failures`` in a row (or no frame for
    ``timeout_s``) raise :class:`SourceError` so the wrapper reopens the camera. When frames
    queue up (processing slower than the camera), ``read()`` returns the newest and recycles
    the older buffers (counted in ``skipped``), like a V4L2 capture buffer of one frame.
    """

    OPTIONS = {"width": int, "height": int, "fps": float, "pixel_format": str, "exposure_us": float,
               "gain": float, "n_buffers": int, "timeout_s": float, "max_failures": int}

    def __init__(self, device_id: str = "", *, width: int | None = None, height: int | None = None,
                 fps: float | None = 30.0, pixel_format: str | None = None, exposure_us: float | None = None,
                 gain: float | None = None, n_buffers: int = 8, timeout_s: float = 2.0, max_failures: int = 30):
        Aravis = import_aravis()
        self._arv = Aravis
        self.timeout_s = timeout_s
        self.max_failures = max_failures
        self.dropped = 0  # incomplete buffers
        self.skipped = 0  # complete frames passed over because a newer one was waiting
        with _ARV_LOCK:
            if device_id.startswith("Fake"):
                Aravis.enable_interface("Fake")
            Aravis.update_device_list()
            if not device_id:
                if Aravis.get_n_devices() == 0:
                    raise SourceError("no GenICam camera found (aravis:)")
                device_id = Aravis.get_device_id(0)
            try:
                # Camera.new(None) fails without a default device: always pass the id.
                cam = Aravis.Camera.new(device_id)
            except Exception as exc:  # GLib.Error
                raise SourceError(f"aravis:{device_id}: cannot open camera: {exc}") from exc
        self.device_id = device_id
        self.uri = f"aravis:{device_id}"
        try:
            formats = list(cam.dup_available_pixel_formats_as_strings() or [])
            if pixel_format is None:
                pixel_format = next((f for f in _ARV_FORMAT_PREFERENCE if f in formats), None)
                if pixel_format is None:
                    raise SourceError(f"{self.uri}: no supported pixel format among {formats}")
            elif pixel_format not in formats:
                raise ValueError(f"pixel_format {pixel_format!r} not offered by {self.uri} ({', '.join(formats)})")
            cam.set_pixel_format_from_string(pixel_format)
            if width or height:
                _, _, w0, h0 = _region(cam)
                cam.set_region(0, 0, width or w0, height or h0)
            if fps and cam.is_frame_rate_available():
                cam.set_frame_rate(fps)
            if exposure_us is not None and cam.is_exposure_time_available():
                if cam.is_exposure_auto_available():
                    cam.set_exposure_time_auto(Aravis.Auto.OFF)
                cam.set_exposure_time(exposure_us)
            if gain is not None and cam.is_gain_available():
                if cam.is_gain_auto_available():
                    cam.set_gain_auto(Aravis.Auto.OFF)
                cam.set_gain(gain)
            cam.set_acquisition_mode(Aravis.AcquisitionMode.CONTINUOUS)
            self.pixel_format = cam.get_pixel_format_as_string()
            _, _, w, h = _region(cam)
            self.size = (int(w), int(h))
            self.fps = float(cam.get_frame_rate()) if cam.is_frame_rate_available() else float(fps or 0.0)
            stream = cam.create_stream(None, None)
            if stream is None:
                raise SourceError(f"{self.uri}: cannot create a stream")
            payload = cam.get_payload()
            for _ in range(max(2, n_buffers)):
                stream.push_buffer(Aravis.Buffer.new_allocate(payload))
            cam.start_acquisition()
        except (SourceError, ValueError):  # ValueError: settings the camera does not offer
            raise
        except Exception as exc:  # GLib.Error from the device
            raise SourceError(f"{self.uri}: cannot configure camera: {exc}") from exc
        self._cam = cam
        self._stream = stream
        self._index = 0

    def read(self) -> Frame | None:
        Aravis = self._arv
        failures = 0
        deadline = time.monotonic() + self.timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SourceError(f"{self.uri}: no frame for {self.timeout_s:.1f} s (camera gone?)")
            buf = self._stream.timeout_pop_buffer(int(min(remaining, 0.5) * 1e6))
            if buf is None:
                continue
            # If processing fell behind, serve the newest completed frame, not a stale queue.
            while (newer := self._stream.try_pop_buffer()) is not None:
                self._stream.push_buffer(buf)
                self.skipped += 1
                buf = newer
            try:
                if buf.get_status() != Aravis.BufferStatus.SUCCESS:
                    self.dropped += 1
                    failures += 1
                    if failures >= self.max_failures:
                        raise SourceError(f"{self.uri}: {failures} incomplete buffers in a row")
                    continue
                image = self._convert(buf)
                stamp_ns = buf.get_system_timestamp()
            finally:
                self._stream.push_buffer(buf)
            ts = stamp_ns / 1e9 if stamp_ns else time.time()
            frame = Frame(image, self._index, ts)
            self._index += 1
            return frame

    def _convert(self, buf) -> np.ndarray:
        w, h = buf.get_image_width(), buf.get_image_height()
        data = np.frombuffer(buf.get_data(), dtype=np.uint8)
        fmt = self.pixel_format
        if fmt in ("RGB8", "BGR8"):
            img = data[: w * h * 3].reshape(h, w, 3)
            return cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if fmt == "RGB8" else img.copy()
        img = data[: w * h].reshape(h, w)
        if fmt == "Mono8":
            return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if fmt in _BAYER:
            return cv2.cvtColor(img, _BAYER[fmt])
        raise SourceError(f"{self.uri}: pixel format {fmt} is not supported")

    def close(self) -> None:
        cam = getattr(self, "_cam", None)
        if cam is not None:
            try:
                cam.stop_acquisition()
            except Exception:  # device already gone
                pass
            self._cam = None
            self._stream = None


def _region(cam) -> tuple[int, int, int, int]:
    r = cam.get_region()
    if hasattr(r, "width"):
        return r.x, r.y, r.width, r.height
    return tuple(r)  # type: ignore[return-value]


def list_aravis_devices(include_fake: bool = False) -> list[str]:
    """Device ids Aravis sees (``aravis:<id>``); empty when Aravis is not installed."""
    try:
        Aravis = import_aravis()
    except ImportError:
        return []
    with _ARV_LOCK:
        if include_fake:
            Aravis.enable_interface("Fake")
        Aravis.update_device_list()
        return [Aravis.get_device_id(i) for i in range(Aravis.get_n_devices())]


# --------------------------------------------------------------------------- URIs


def split_uri(uri: str) -> tuple[str, str, dict[str, str]]:
    """``scheme:rest?k=v&k=v`` -> (scheme, rest, options)."""
    scheme, sep, rest = uri.partition(":")
    if not sep or scheme not in ("file", "v4l2", "aravis", "dc1394"):
        raise ValueError(f"source {uri!r}: expected file:PATH, v4l2:/dev/videoN, v4l2:serial=XXXX, aravis:DEVICE-ID "
                         "or dc1394:guid=0xGUID")
    opts: dict[str, str] = {}
    if "?" in rest:
        base, _, query = rest.rpartition("?")
        if query and all("=" in p for p in query.split("&")):
            for part in query.split("&"):
                k, _, v = part.partition("=")
                opts[k] = v
            rest = base
    return scheme, rest, opts


class _SourceClasses(dict):
    def __missing__(self, scheme: str) -> type[FrameSource]:  # dc1394: imported on first use (labnode/firewire)
        if scheme != "dc1394":
            raise KeyError(scheme)
        from labnode.firewire import Dc1394Source
        return Dc1394Source


_SOURCE_CLASSES: dict[str, type[FrameSource]] = _SourceClasses(file=FileSource, v4l2=V4L2Source, aravis=AravisSource)
_EXAMPLE_TARGET = {"file": "a path, e.g. file:recordings/cam0.mp4",
                   "v4l2": "a device, e.g. v4l2:/dev/video0 or v4l2:serial=XXXX"}


def _resolve(uri: str, opts: dict) -> tuple[type[FrameSource], str, dict]:
    """(source class, the URI's target, checked options): the one place a URI is validated."""
    scheme, rest, uri_opts = split_uri(uri)
    if scheme in _EXAMPLE_TARGET and not rest:
        raise ValueError(f"{scheme}: source needs {_EXAMPLE_TARGET[scheme]}")
    cls = _SOURCE_CLASSES[scheme]
    return cls, rest, _coerce({**uri_opts, **opts}, cls.OPTIONS, f"{scheme}:")


def open_source(uri: str, **opts) -> FrameSource:
    """Open the source a URI names. Raises ValueError for a bad URI/option, SourceError when
    the source cannot be opened now (missing file, camera unplugged)."""
    cls, rest, checked = _resolve(uri, opts)
    return cls(rest, **checked)


def check_source_uri(uri: str, **opts) -> None:
    """Validate a URI and its options without opening anything (for config checks)."""
    _resolve(uri, opts)


# --------------------------------------------------------------------------- resilience


@dataclass
class SourceStatus:
    """What a :class:`ResilientSource` has been through (read by the node for logs and info)."""

    state: str = "opening"  # opening | running | failed | ended | stopped
    frames: int = 0
    failures: int = 0
    reopens: int = 0
    last_error: str = ""
    history: list[str] = field(default_factory=list)  # last few errors


class ResilientSource(FrameSource):
    """Opens a source through ``factory`` and keeps it going: a failure is logged and counted,
    the source closed and reopened after a back-off (``backoff_s`` doubling up to
    ``backoff_max_s``; back to ``backoff_s`` once the source has run for 2 s), until ``stop()``. ``read()`` returns None only when stopped or when
    the stream ended cleanly (a non-looping file)."""

    def __init__(self, factory: Callable[[], FrameSource], *, name: str = "source",
                 backoff_s: float = 0.5, backoff_max_s: float = 10.0,
                 on_state: Callable[[str, SourceStatus], None] | None = None):
        self._factory = factory
        self.name = name
        self.uri = name
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.status = SourceStatus()
        self._on_state = on_state
        self._src: FrameSource | None = None
        self._stop = threading.Event()
        self._delay = backoff_s

    @property
    def fps(self) -> float:  # type: ignore[override]
        return self._src.fps if self._src else self._last_fps

    @property
    def size(self) -> tuple[int, int]:  # type: ignore[override]
        return self._src.size if self._src else self._last_size

    _last_fps = 0.0
    _last_size = (0, 0)
    _opened_at = 0.0
    HEALTHY_AFTER_S = 2.0  # back-off resets once a reopened source has run this long

    def _set_state(self, state: str) -> None:
        if state != self.status.state:
            self.status.state = state
            if self._on_state:
                self._on_state(state, self.status)

    def _fail(self, exc: BaseException) -> None:
        st = self.status
        st.failures += 1
        st.last_error = str(exc)
        st.history = (st.history + [f"{time.strftime('%H:%M:%S')} {exc}"])[-10:]
        log.warning("%s: %s; retrying in %.1f s", self.name, exc, self._delay)
        if self._src is not None:
            try:
                self._src.close()
            except Exception:  # noqa: BLE001 - closing a dead device may fail too
                pass
            self._src = None
        self._set_state("failed")
        self._stop.wait(self._delay)
        self._delay = min(self._delay * 2, self.backoff_max_s)

    def read(self) -> Frame | None:
        while not self._stop.is_set():
            if self._src is None:
                try:
                    self._src = self._factory()
                except ValueError:
                    raise  # a configuration error will not fix itself
                except Exception as exc:  # noqa: BLE001 - SourceError, OpenCV/GLib errors
                    self._fail(exc)
                    continue
                self._opened_at = time.monotonic()
                if self.status.frames or self.status.failures:
                    self.status.reopens += 1
                self._last_fps, self._last_size = self._src.fps, self._src.size
                log.info("%s: opened %s (%dx%d @ %.1f fps)", self.name, self._src.uri, *self._src.size, self._src.fps)
            try:
                frame = self._src.read()
            except Exception as exc:  # noqa: BLE001
                self._fail(exc)
                continue
            if frame is None:
                self._set_state("ended")
                return None
            self.status.frames += 1
            if time.monotonic() - self._opened_at >= self.HEALTHY_AFTER_S:
                self._delay = self.backoff_s  # only a source that kept working earns a quick retry
            self._set_state("running")
            return frame
        self._set_state("stopped")
        return None

    def stop(self) -> None:
        """Make a blocked/back-off ``read()`` return None soon (thread-safe)."""
        self._stop.set()

    def close(self) -> None:
        self.stop()
        if self._src is not None:
            self._src.close()
            self._src = None


# --------------------------------------------------------------------------- discovery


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
        import usb.core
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
