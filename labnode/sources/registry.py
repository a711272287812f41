"""The source registry and URIs: ``scheme:target?option=value&...`` names a source class and its
options. The one place a URI is validated (``labnode run``, node.toml and ``labnode record`` all
come through here).

`SOURCES` is a plain table, scheme -> ("module:Class", how a URI of it is written): a new source
is one line here, and its module is imported only when a URI of its scheme is checked or opened
(so a camera SDK that is not installed costs nothing until it is asked for).
"""

from __future__ import annotations

import importlib

from labnode.sources.base import FrameSource, SourceSettingsError, coerce_options

SOURCES: dict[str, tuple[str, str]] = {
    "file": ("labnode.sources.file:FileSource", "file:PATH"),
    "v4l2": ("labnode.sources.v4l2:V4L2Source", "v4l2:/dev/videoN, v4l2:serial=XXXX"),
    "aravis": ("labnode.sources.aravis:AravisSource", "aravis:DEVICE-ID"),
    "dc1394": ("labnode.firewire:Dc1394Source", "dc1394:guid=0xGUID"),
}


def _usage() -> str:
    forms = [form for _, usage in SOURCES.values() for form in usage.split(", ")]
    return ", ".join(forms[:-1]) + " or " + forms[-1] if len(forms) > 1 else forms[0]


def source_class(scheme: str) -> type[FrameSource]:
    """The class registered for `scheme` (its module imported now)."""
    module, _, name = SOURCES[scheme][0].partition(":")
    return getattr(importlib.import_module(module), name)


def split_uri(uri: str) -> tuple[str, str, dict[str, str]]:
    """``scheme:rest?k=v&k=v`` -> (scheme, rest, options)."""
    scheme, sep, rest = uri.partition(":")
    if not sep or scheme not in SOURCES:
        raise SourceSettingsError(f"source {uri!r}: expected {_usage()}")
    opts: dict[str, str] = {}
    if "?" in rest:
        base, _, query = rest.rpartition("?")
        if query and all("=" in p for p in query.split("&")):
            for part in query.split("&"):
                k, _, v = part.partition("=")
                opts[k] = v
            rest = base
    return scheme, rest, opts


def _resolve(uri: str, opts: dict) -> tuple[type[FrameSource], str, dict]:
    """(source class, the URI's target, checked options)."""
    scheme, rest, uri_opts = split_uri(uri)
    cls = source_class(scheme)
    if cls.TARGET_HINT and not rest:
        raise SourceSettingsError(f"{scheme}: source needs {cls.TARGET_HINT}")
    return cls, rest, coerce_options({**uri_opts, **opts}, cls.OPTIONS, f"{scheme}:")


def open_source(uri: str, **opts) -> FrameSource:
    """Open the source a URI names. Raises SourceSettingsError (never retried) for a bad URI/option, SourceError when
    the source cannot be opened now (missing file, camera unplugged)."""
    cls, rest, checked = _resolve(uri, opts)
    return cls(rest, **checked)


def check_source_uri(uri: str, **opts) -> None:
    """Validate a URI and its options without opening anything (for config checks)."""
    _resolve(uri, opts)


def source_option_kinds(uri: str) -> dict:
    """The option name -> type/converter table of the source a URI names (SourceSettingsError for a bad URI)."""
    scheme, _, _ = split_uri(uri)
    return dict(source_class(scheme).OPTIONS)
