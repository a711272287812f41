"""``aravis:<device-id>``: GenICam cameras (USB3 Vision, GigE Vision) through Aravis 0.8 via
PyGObject, in continuous acquisition into a buffer pool; ``aravis:Fake_1`` is Aravis's fake camera.
Aravis is imported only when such a source is opened or listed."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np

from labnode.sources.base import Frame, FrameSource, SourceError, SourceSettingsError


def import_aravis():
    """The Aravis 0.8 GObject module; raises ImportError with an install hint if missing."""
    try:
        import gi  # PyGObject: only an aravis: source opened or listed needs it

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis  # after the version is required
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
        cam, device_id = _open_camera(Aravis, device_id)
        self.device_id = device_id
        self.uri = f"aravis:{device_id}"
        try:
            self._configure(cam, width, height, fps, pixel_format, exposure_us, gain)
            stream = cam.create_stream(None, None)
            if stream is None:
                raise SourceError(f"{self.uri}: cannot create a stream")
            payload = cam.get_payload()
            for _ in range(max(2, n_buffers)):
                stream.push_buffer(Aravis.Buffer.new_allocate(payload))
            cam.start_acquisition()
        except (SourceError, SourceSettingsError):  # SourceSettingsError: settings the camera does not offer
            raise
        except Exception as exc:  # GLib.Error from the device
            raise SourceError(f"{self.uri}: cannot configure camera: {exc}") from exc
        self._cam = cam
        self._stream = stream
        self._index = 0

    def _configure(self, cam, width: int | None, height: int | None, fps: float | None, pixel_format: str | None,
                   exposure_us: float | None, gain: float | None) -> None:
        """Pixel format, region (pixels), frame rate (Hz), exposure (us) and gain, then read back what
        the camera took (`pixel_format`, `size`, `fps`)."""
        Aravis = self._arv
        cam.set_pixel_format_from_string(self._pixel_format(cam, pixel_format))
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

    def _pixel_format(self, cam, pixel_format: str | None) -> str:
        """The format asked for (SourceSettingsError if the camera lacks it: a configuration error), else
        the first of the preferred ones the camera offers."""
        formats = list(cam.dup_available_pixel_formats_as_strings() or [])
        if pixel_format is None:
            pixel_format = next((f for f in _ARV_FORMAT_PREFERENCE if f in formats), None)
            if pixel_format is None:
                raise SourceError(f"{self.uri}: no supported pixel format among {formats}")
        elif pixel_format not in formats:
            raise SourceSettingsError(f"pixel_format {pixel_format!r} not offered by {self.uri} ({', '.join(formats)})")
        return pixel_format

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


def _open_camera(Aravis, device_id: str):
    """(Aravis camera, its device id): the given one, or the first Aravis finds for ``aravis:``."""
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
            return Aravis.Camera.new(device_id), device_id
        except Exception as exc:  # GLib.Error
            raise SourceError(f"aravis:{device_id}: cannot open camera: {exc}") from exc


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


