"""camnet lab node: capture frames, reduce each to a scan-line measurement, serve it over zenoh."""

__version__ = "0.1.0"
