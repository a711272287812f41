"""What every frame source shares: the `Frame`, the `FrameSource` interface, `SourceError`, and the
checking of a source's keyword options (so a bad option is a configuration error, found before
anything is opened)."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator

import cv2
import numpy as np

from camnet.errors import PermanentError
from camnet.fields import number_problem


class SourceError(RuntimeError):
    """The source failed (cannot open, device gone, read error); it may work after a reopen."""


class SourceSettingsError(PermanentError, ValueError):
    """A URI, option or setting the source refuses (an unknown option, a pixel format the camera
    lacks): never retried, the node stops that camera. A ValueError too: it is a bad value."""


@dataclass(frozen=True)
class Frame:
    """One captured image with its position in the stream and its capture time."""

    image: np.ndarray  # BGR uint8 (H, W, 3)
    index: int  # frame number in the stream: position in the file, or count since the device opened
    timestamp: float  # s, capture time, time.time() clock


class FrameSource:
    """Base class: ``read()``, ``fps``, ``size`` (width, height), ``close()``, context manager."""

    OPTIONS: dict[str, Callable[[object], object]] = {}  # keyword options of the constructor -> type/converter
    TARGET_HINT: str = ""  # what must follow "scheme:" (empty: the target may be omitted)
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


def parse_bool(value: object, name: str) -> bool:
    """An option's boolean from a URI query string or a TOML value."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise SourceSettingsError(f"option {name}={value!r} is not a boolean")


OPTION_RANGES: dict[str, tuple[float, float, bool]] = {
    # option: (low, high, low exclusive); units as the sources document them (docs/labnode.md)
    "fps": (0.0, 1000.0, True),  # frames/s
    "width": (1, 65535, False),  # px
    "height": (1, 65535, False),  # px
    "exposure_us": (0.0, 1e8, True),  # us
    "gain": (0.0, 1e6, False),
    "n_buffers": (1, 1024, False),
    "timeout_s": (0.0, 3600.0, True),  # s
    "max_failures": (1, 1_000_000, False),
    "settle_frames": (0, 10_000, False),
}
"""The documented range of the numeric source options every scheme shares by name: a value outside
it is a configuration error (negative or NaN frame rates must not become a default silently)."""


def check_option_range(name: str, value: object) -> None:
    """A numeric option must be finite and, when `OPTION_RANGES` names it, in its range (in
    `camnet.fields.number_problem`'s words, as every file and flag)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    low, high, open_low = OPTION_RANGES.get(name, (None, None, False))
    reason = number_problem(value, minimum=None if open_low else low, above=low if open_low else None, maximum=high)
    if reason:
        raise ValueError(reason)


def coerce_options(opts: dict, spec: dict[str, Callable[[object], object]], scheme: str) -> dict:
    """`opts` converted by the source class's `OPTIONS`, numbers in their documented range
    (`OPTION_RANGES`); SourceSettingsError naming an unknown or bad option."""
    unknown = set(opts) - set(spec)
    if unknown:
        raise SourceSettingsError(f"unknown option(s) for {scheme}: {', '.join(sorted(unknown))} "
                                  f"(known: {', '.join(sorted(spec))})")
    out = {}
    for name, value in opts.items():
        kind = spec[name]
        try:
            if kind is bool:
                out[name] = parse_bool(value, name)
            elif value is None:
                out[name] = None
            else:
                out[name] = kind(value)
            check_option_range(name, out[name])
        except (TypeError, ValueError, OverflowError) as exc:
            raise SourceSettingsError(f"option {name}={value!r} for {scheme} {exc}") from exc
    return out


def to_bgr(image: np.ndarray) -> np.ndarray:
    """A decoded image as 3-channel BGR (grey and BGRA are converted), what the scan-line takes."""
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


@contextmanager
def opencv_warnings_off() -> Iterator[None]:
    """OpenCV's own WARN lines off while a capture opens ("backend is generally available but can't be
    used to capture by name"): they repeat, less clearly, the one-line SourceError the source raises."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(min(level, cv2.utils.logging.LOG_LEVEL_ERROR))
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)
