"""Frame sources behind one interface, chosen by a URI.

- ``v4l2:/dev/video0``, ``v4l2:0`` or ``v4l2:serial=XXXX``: USB webcams through OpenCV's V4L2
  backend, fixed resolution / frame rate / pixel format, exposure and white balance locked.
- ``aravis:<device-id>`` (or ``aravis:`` for the first device): GenICam cameras through
  Aravis 0.8 via PyGObject, with a stream and a buffer pool. ``aravis:Fake_1`` is
  Aravis's built-in fake camera.
- ``file:PATH``: recorded video through OpenCV, paced at the recorded frame rate or as
  fast as possible, optionally looping.

Options come as keyword arguments (``open_source(uri, loop=True)``) or as a query string
on the URI (``file:run.mp4?loop=true&pace=false``); unknown options are refused.

``read()`` blocks for the next :class:`Frame`, returns ``None`` when a stream has ended
cleanly (end of a non-looping file) and raises :class:`SourceError` when the device fails.
:class:`ResilientSource` turns failures into logged, counted retries with back-off, so
a bad camera never takes the node down.

Modules: `base` (Frame, FrameSource, SourceError, option checks), `registry` (the scheme table,
URIs, `open_source`), `file`, `v4l2`, `aravis` (one per kind of source), `resilient` (retries),
`usb` (discovery). A new source: a module here and one line in `registry.SOURCES`.
"""

from labnode.sources.aravis import AravisSource, import_aravis, list_aravis_devices
from labnode.sources.base import Frame, FrameSource, SourceError, SourceSettingsError
from labnode.sources.file import FileSource
from labnode.sources.registry import (SOURCES, check_source_uri, open_source, source_class, source_option_kinds,
                                      split_uri)
from labnode.sources.resilient import ResilientSource, SourceStatus
from labnode.sources.usb import UsbCamera, list_cameras
from labnode.sources.v4l2 import V4L2Source, resolve_v4l2_device

__all__ = [
    "SOURCES", "AravisSource", "FileSource", "Frame", "FrameSource", "ResilientSource", "SourceError",
    "SourceSettingsError", "SourceStatus", "UsbCamera", "V4L2Source", "check_source_uri", "source_option_kinds",
    "import_aravis", "list_aravis_devices",
    "list_cameras", "open_source", "resolve_v4l2_device", "source_class", "split_uri",
]
