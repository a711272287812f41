"""``v4l2:/dev/videoN``, ``v4l2:N`` or ``v4l2:serial=XXXX``: USB webcams through OpenCV's V4L2
backend, with resolution, rate and format fixed and exposure / white balance locked after settling
(background subtraction needs a stable image)."""

from __future__ import annotations

import logging
import os
import time

import cv2

from labnode.sources.base import Frame, FrameSource, SourceError, opencv_warnings_off, to_bgr
from labnode.sources.usb import list_cameras

log = logging.getLogger("labnode.sources")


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
    TARGET_HINT = "a device, e.g. v4l2:/dev/video0 or v4l2:serial=XXXX"

    def __init__(self, device: str, *, width: int = 640, height: int = 480, fps: float = 30.0, fourcc: str = "MJPG",
                 lock: bool = True, settle_frames: int = 30, exposure: float | None = None):
        fourcc = _fourcc(fourcc)
        self.device = device
        self.uri = f"v4l2:{device}"
        node = resolve_v4l2_device(device)
        self.node = node
        path = f"/dev/video{node}" if node.isdigit() else node
        if not os.path.exists(path):
            raise SourceError(f"{path}: no such device (unplugged? see: labnode list-cameras)")
        with opencv_warnings_off():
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
        frame = Frame(to_bgr(image), self._index, time.time())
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
            raise SourceError(f"no USB camera with serial {serial!r} has a /dev/video node now "
                              "(see: labnode list-cameras)")
        return cams[0].video_nodes[0]
    return device


