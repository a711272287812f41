"""camnet lab node: capture frames, reduce each to a scan-line measurement, serve it over zenoh."""

from labnode._version import __version__

__all__ = ["__version__"]
