"""Keeping a source going: failures are logged and counted, and the source is reopened after a
back-off, so a camera that fails while the node runs never takes the node down (the first open,
`ResilientSource.open`, is not retried: the node refuses to start without it)."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from camnet.errors import PermanentError
from labnode.sources.base import Frame, FrameSource

log = logging.getLogger("labnode.sources")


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
    ``backoff_max_s``; back to ``backoff_s`` once the source has run for 2 s), until ``stop()``.
    ``read()`` returns None only when stopped or when the stream ended cleanly (a non-looping file)."""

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
                    self._opened(self._factory())
                except PermanentError:
                    raise  # a setting the source refuses will not fix itself
                except Exception as exc:  # noqa: BLE001 - SourceError, OpenCV/GLib errors
                    self._fail(exc)
                    continue
            try:
                frame = self._src.read()
            except PermanentError:
                raise  # what the source found will not fix itself (an empty video)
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

    def open(self) -> None:
        """Open the source now, once, raising whatever stops it (no retry): a node opens every camera
        before it announces any, so a camera that was never there is the user's to fix at start-up.
        Failures after this are retried by `read()`."""
        if self._src is None:
            self._opened(self._factory(), say=False)  # said by log_opened, once the node serves it

    def _opened(self, src: FrameSource, say: bool = True) -> None:
        self._src = src
        self._opened_at = time.monotonic()
        if self.status.frames or self.status.failures:
            self.status.reopens += 1
        self._last_fps, self._last_size = src.fps, src.size
        if say:
            self.log_opened()

    def log_opened(self) -> None:
        if self._src is not None:
            log.info("%s: opened %s (%dx%d @ %.1f fps)", self.name, self._src.uri, *self._src.size, self._src.fps)

    def stop(self) -> None:
        """Make a blocked/back-off ``read()`` return None soon (thread-safe)."""
        self._stop.set()

    def close(self) -> None:
        self.stop()
        if self._src is not None:
            self._src.close()
            self._src = None


