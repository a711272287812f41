"""A ctypes binding of the few libdc1394 2.2 (soname 25) functions the node needs.

Every struct layout, enum value and prototype is copied from the installed headers
(``/usr/include/dc1394/*.h``, Debian's libdc1394-dev 2.2.6); the tests compile a C program
against those headers and compare each offset and value, so a drift is caught, not guessed.

The library is loaded on first use (:func:`load`), never at import: ``import labnode`` must work
on a PC without libdc1394. ``CAMNET_LIBDC1394`` names another file to load (the tests' fake).
"""

from __future__ import annotations

import ctypes
import logging
import os
import threading
from ctypes import POINTER, Structure, c_char_p, c_int, c_int32, c_uint16, c_uint32, c_uint64, c_void_p
from enum import IntEnum

log = logging.getLogger(__name__)

LIBRARY = "libdc1394.so.25"
ENV_LIBRARY = "CAMNET_LIBDC1394"


class LibraryMissing(ImportError):
    """libdc1394 cannot be loaded (not installed, or CAMNET_LIBDC1394 names a bad file)."""


# --------------------------------------------------------------------------- enums (types.h, video.h, ...)


class VideoMode(IntEnum):  # dc1394video_mode_t (types.h)
    M160x120_YUV444 = 64
    M320x240_YUV422 = 65
    M640x480_YUV411 = 66
    M640x480_YUV422 = 67
    M640x480_RGB8 = 68
    M640x480_MONO8 = 69
    M640x480_MONO16 = 70
    M800x600_YUV422 = 71
    M800x600_RGB8 = 72
    M800x600_MONO8 = 73
    M1024x768_YUV422 = 74
    M1024x768_RGB8 = 75
    M1024x768_MONO8 = 76
    M800x600_MONO16 = 77
    M1024x768_MONO16 = 78
    M1280x960_YUV422 = 79
    M1280x960_RGB8 = 80
    M1280x960_MONO8 = 81
    M1600x1200_YUV422 = 82
    M1600x1200_RGB8 = 83
    M1600x1200_MONO8 = 84
    M1280x960_MONO16 = 85
    M1600x1200_MONO16 = 86
    EXIF = 87
    FORMAT7_0 = 88
    FORMAT7_1 = 89
    FORMAT7_2 = 90
    FORMAT7_3 = 91
    FORMAT7_4 = 92
    FORMAT7_5 = 93
    FORMAT7_6 = 94
    FORMAT7_7 = 95

    @property
    def label(self) -> str:
        """The name users write: ``640x480_YUV422``, ``FORMAT7_0``."""
        return self.name.removeprefix("M")

    @property
    def is_format7(self) -> bool:
        return self >= VideoMode.FORMAT7_0


VIDEO_MODE_NUM = 32
VIDEO_MODE_FORMAT7_NUM = 8


class ColorCoding(IntEnum):  # dc1394color_coding_t (types.h)
    MONO8 = 352
    YUV411 = 353
    YUV422 = 354
    YUV444 = 355
    RGB8 = 356
    MONO16 = 357
    RGB16 = 358
    MONO16S = 359
    RGB16S = 360
    RAW8 = 361
    RAW16 = 362


COLOR_CODING_NUM = 11


class ColorFilter(IntEnum):  # dc1394color_filter_t (types.h): the Bayer tile of RAW modes
    RGGB = 512
    GBRG = 513
    GRBG = 514
    BGGR = 515


class ByteOrder(IntEnum):  # dc1394byte_order_t (types.h)
    UYVY = 800
    YUYV = 801


class Speed(IntEnum):  # dc1394speed_t (video.h)
    S100 = 0
    S200 = 1
    S400 = 2
    S800 = 3
    S1600 = 4
    S3200 = 5


class Framerate(IntEnum):  # dc1394framerate_t (video.h)
    R1_875 = 32
    R3_75 = 33
    R7_5 = 34
    R15 = 35
    R30 = 36
    R60 = 37
    R120 = 38
    R240 = 39

    @property
    def fps(self) -> float:
        return 1.875 * 2 ** (self - Framerate.R1_875)


FRAMERATE_NUM = 8


class OperationMode(IntEnum):  # dc1394operation_mode_t (video.h)
    LEGACY = 480
    B1394 = 481  # DC1394_OPERATION_MODE_1394B


class CapturePolicy(IntEnum):  # dc1394capture_policy_t (capture.h)
    WAIT = 672
    POLL = 673


CAPTURE_FLAGS_DEFAULT = 0x00000004  # capture.h: channel and bandwidth allocation


class Feature(IntEnum):  # dc1394feature_t (control.h), the ones the node sets
    BRIGHTNESS = 416
    EXPOSURE = 417
    WHITE_BALANCE = 419
    SHUTTER = 423
    GAIN = 424


class FeatureMode(IntEnum):  # dc1394feature_mode_t (control.h)
    MANUAL = 736
    AUTO = 737
    ONE_PUSH_AUTO = 738


class LogType(IntEnum):  # dc1394log_t (log.h)
    ERROR = 768
    WARNING = 769
    DEBUG = 770


SUCCESS = 0  # dc1394error_t (log.h); the other codes are negative
FAILURE = -1
NO_BANDWIDTH = -8
FUNCTION_NOT_SUPPORTED = -3
# Codes of a bus or device in trouble (generic failure, not initialised, no ISO channel or bandwidth,
# ioctl, raw1394); the others (INVALID_*, out of range, not supported, Format7 flags) refuse a setting.
TRANSIENT_ERRORS = frozenset({-1, -4, -7, -8, -9, -12})
QUERY_FROM_CAMERA = -1  # format7.h: special values of dc1394_format7_set_roi's arguments
USE_RECOMMENDED = -3
FALSE, TRUE = 0, 1  # dc1394bool_t
OFF, ON = 0, 1  # dc1394switch_t


# --------------------------------------------------------------------------- structs


class Dc1394Camera(Structure):  # dc1394camera_t (camera.h); camnet.scene.Camera is the scene file's
    _fields_ = [
        ("guid", c_uint64),
        ("unit", c_int),
        ("unit_spec_ID", c_uint32),
        ("unit_sw_version", c_uint32),
        ("unit_sub_sw_version", c_uint32),
        ("command_registers_base", c_uint32),
        ("unit_directory", c_uint32),
        ("unit_dependent_directory", c_uint32),
        ("advanced_features_csr", c_uint64),
        ("PIO_control_csr", c_uint64),
        ("SIO_control_csr", c_uint64),
        ("strobe_control_csr", c_uint64),
        ("format7_csr", c_uint64 * VIDEO_MODE_FORMAT7_NUM),
        ("iidc_version", c_int),
        ("vendor", c_char_p),
        ("model", c_char_p),
        ("vendor_id", c_uint32),
        ("model_id", c_uint32),
        ("bmode_capable", c_int),
        ("one_shot_capable", c_int),
        ("multi_shot_capable", c_int),
        ("can_switch_on_off", c_int),
        ("has_vmode_error_status", c_int),
        ("has_feature_error_status", c_int),
        ("max_mem_channel", c_int),
        ("flags", c_uint32),
    ]


class CameraId(Structure):  # dc1394camera_id_t (camera.h)
    _fields_ = [("unit", c_uint16), ("guid", c_uint64)]


class CameraList(Structure):  # dc1394camera_list_t (camera.h)
    _fields_ = [("num", c_uint32), ("ids", POINTER(CameraId))]


class VideoFrame(Structure):  # dc1394video_frame_t (video.h)
    _fields_ = [
        ("image", c_void_p),  # unsigned char *: a void pointer, so ctypes does not stop at a 0 byte
        ("size", c_uint32 * 2),
        ("position", c_uint32 * 2),
        ("color_coding", c_int),
        ("color_filter", c_int),
        ("yuv_byte_order", c_uint32),
        ("data_depth", c_uint32),
        ("stride", c_uint32),
        ("video_mode", c_int),
        ("total_bytes", c_uint64),
        ("image_bytes", c_uint32),
        ("padding_bytes", c_uint32),
        ("packet_size", c_uint32),
        ("packets_per_frame", c_uint32),
        ("timestamp", c_uint64),  # µs since the epoch, start of frame, from the bus cycle timer
        ("frames_behind", c_uint32),
        ("camera", POINTER(Dc1394Camera)),
        ("id", c_uint32),
        ("allocated_image_bytes", c_uint64),
        ("little_endian", c_int),
        ("data_in_padding", c_int),
    ]


class VideoModes(Structure):  # dc1394video_modes_t (types.h)
    _fields_ = [("num", c_uint32), ("modes", c_int * VIDEO_MODE_NUM)]


class Framerates(Structure):  # dc1394framerates_t (video.h)
    _fields_ = [("num", c_uint32), ("framerates", c_int * FRAMERATE_NUM)]


class ColorCodings(Structure):  # dc1394color_codings_t (types.h)
    _fields_ = [("num", c_uint32), ("codings", c_int * COLOR_CODING_NUM)]


STRUCTS = {"dc1394camera_t": Dc1394Camera, "dc1394camera_id_t": CameraId, "dc1394camera_list_t": CameraList,
           "dc1394video_frame_t": VideoFrame, "dc1394video_modes_t": VideoModes,
           "dc1394framerates_t": Framerates, "dc1394color_codings_t": ColorCodings}


# --------------------------------------------------------------------------- prototypes

_cam = POINTER(Dc1394Camera)
_u32p = POINTER(c_uint32)
_err = c_int  # dc1394error_t
LOG_HANDLER = ctypes.CFUNCTYPE(None, c_int, c_char_p, c_void_p)

PROTOTYPES: dict[str, tuple[object, list]] = {
    "dc1394_new": (c_void_p, []),
    "dc1394_free": (None, [c_void_p]),
    "dc1394_camera_enumerate": (_err, [c_void_p, POINTER(POINTER(CameraList))]),
    "dc1394_camera_free_list": (None, [POINTER(CameraList)]),
    "dc1394_camera_new_unit": (_cam, [c_void_p, c_uint64, c_int]),
    "dc1394_camera_free": (None, [_cam]),
    "dc1394_video_get_supported_modes": (_err, [_cam, POINTER(VideoModes)]),
    "dc1394_video_get_supported_framerates": (_err, [_cam, c_int, POINTER(Framerates)]),
    "dc1394_video_set_mode": (_err, [_cam, c_int]),
    "dc1394_video_set_framerate": (_err, [_cam, c_int]),
    "dc1394_video_set_operation_mode": (_err, [_cam, c_int]),
    "dc1394_video_set_iso_speed": (_err, [_cam, c_int]),
    "dc1394_video_set_transmission": (_err, [_cam, c_int]),
    "dc1394_video_get_transmission": (_err, [_cam, POINTER(c_int)]),
    "dc1394_video_get_bandwidth_usage": (_err, [_cam, _u32p]),
    "dc1394_format7_get_max_image_size": (_err, [_cam, c_int, _u32p, _u32p]),
    "dc1394_format7_get_color_codings": (_err, [_cam, c_int, POINTER(ColorCodings)]),
    "dc1394_format7_set_roi": (_err, [_cam, c_int, c_int, c_int32, c_int32, c_int32, c_int32, c_int32]),
    "dc1394_format7_get_roi": (_err, [_cam, c_int, POINTER(c_int), _u32p, _u32p, _u32p, _u32p, _u32p]),
    "dc1394_format7_get_packets_per_frame": (_err, [_cam, c_int, _u32p]),
    "dc1394_capture_setup": (_err, [_cam, c_uint32, c_uint32]),
    "dc1394_capture_stop": (_err, [_cam]),
    "dc1394_capture_get_fileno": (c_int, [_cam]),
    "dc1394_capture_dequeue": (_err, [_cam, c_int, POINTER(POINTER(VideoFrame))]),
    "dc1394_capture_enqueue": (_err, [_cam, POINTER(VideoFrame)]),
    "dc1394_capture_is_frame_corrupt": (c_int, [_cam, POINTER(VideoFrame)]),
    "dc1394_feature_is_present": (_err, [_cam, c_int, POINTER(c_int)]),
    "dc1394_feature_get_boundaries": (_err, [_cam, c_int, _u32p, _u32p]),
    "dc1394_feature_get_mode": (_err, [_cam, c_int, POINTER(c_int)]),
    "dc1394_feature_set_mode": (_err, [_cam, c_int, c_int]),
    "dc1394_feature_set_value": (_err, [_cam, c_int, c_uint32]),
    "dc1394_feature_whitebalance_set_value": (_err, [_cam, c_uint32, c_uint32]),
    "dc1394_error_get_string": (c_char_p, [c_int]),
    "dc1394_log_register_handler": (_err, [c_int, LOG_HANDLER, c_void_p]),
}


@LOG_HANDLER
def _log_handler(kind: int, message: bytes | None, _user) -> None:
    """libdc1394 prints its errors to stderr; route them into the node's log (one line each)."""
    text = (message or b"").decode(errors="replace").strip()
    log.log(logging.WARNING if kind == LogType.ERROR else logging.DEBUG, "libdc1394: %s", text)


class Lib:
    """One loaded libdc1394 with its prototypes declared; call functions as attributes."""

    def __init__(self, path: str):
        try:
            cdll = ctypes.CDLL(path)
        except OSError as exc:
            raise LibraryMissing(f"libdc1394 is not available ({exc}; apt-get install libdc1394-25)") from None
        self.path = path
        self._cdll = cdll
        for name, (restype, argtypes) in PROTOTYPES.items():
            try:
                fn = getattr(cdll, name)
            except AttributeError:
                raise LibraryMissing(f"{path} lacks {name}: not libdc1394 2.2 (soname 25)") from None
            fn.restype, fn.argtypes = restype, argtypes
            setattr(self, name, fn)
        for kind in (LogType.ERROR, LogType.WARNING):  # debug messages stay off (one per frame)
            cdll.dc1394_log_register_handler(kind, _log_handler, None)

    def error_string(self, code: int) -> str:
        text = self.dc1394_error_get_string(code)
        return text.decode(errors="replace") if text else f"error {code}"

    def check(self, code: int, what: str) -> None:
        """Raise :class:`Dc1394Error` unless ``code`` is DC1394_SUCCESS."""
        if code != SUCCESS:
            raise Dc1394Error(code, what, self.error_string(code))


class Dc1394Error(RuntimeError):
    """A libdc1394 call returned an error code (its own text in the message)."""

    def __init__(self, code: int, what: str, text: str):
        super().__init__(f"{what}: {text}")
        self.code = code


_LOADED: dict[str, Lib] = {}
_LOAD_LOCK = threading.Lock()


def library_path() -> str:
    return os.environ.get(ENV_LIBRARY) or LIBRARY


def load(path: str | None = None) -> Lib:
    """The library at ``path`` (default: ``$CAMNET_LIBDC1394`` or libdc1394.so.25), loaded once."""
    path = path or library_path()
    with _LOAD_LOCK:
        if path not in _LOADED:
            _LOADED[path] = Lib(path)
        return _LOADED[path]
