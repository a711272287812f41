"""The camnet wire contract: zenoh key expressions and the JSON payloads.

This module is the ONE owner of what travels between lab nodes and the cluster head.
Both sides import it; nobody re-spells a key or a field. See docs/protocol.md. (The zenoh
session configuration both sides use, `zenoh_config`, is `camnet.network`'s.)

Payloads are UTF-8 JSON objects carrying ``"v"`` (protocol major version) and ``"type"``.
Every payload is a frozen dataclass that validates itself on construction, so
``from_bytes`` either returns a valid object or raises :class:`ProtocolError`.

Versioning rule: a receiver accepts a payload whose ``v`` equals its own
:data:`PROTOCOL_VERSION` and ignores fields it does not know (a sender may add optional
fields without a version bump); removing, renaming or changing the meaning or unit of a
field bumps ``v``, and a receiver drops payloads of any other ``v``.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, ClassVar

from camnet.protocol_keys import (  # noqa: F401  the keys are part of this contract; import them from here
    KEY_PREFIX, measurement_key, info_key, query_key, clock_key, liveliness_key, head_key, head_wildcard,
    estimate_key, occluders_key, room_keys, node_keys, measurement_wildcard, info_wildcard, query_wildcard,
    liveliness_wildcard, parse_key, camera_id_from_key, room_from_key)
from camnet.wirefields import ProtocolError, _bool, _finite, _int, _name_list, _set, _str, validate_name
from camnet.wiretracks import TrackEstimate, track_list

PROTOCOL_VERSION = 1
"""Major version of the wire format; see the versioning rule in the module docstring."""

MAX_PAYLOAD_BYTES = 1 << 20
"""Payloads larger than this are refused before parsing (1 MiB; a measurement is ~300 B)."""
MAX_MEASUREMENT_BYTES = 64 << 10
"""A measurement larger than this is refused before parsing (64 KiB: 1024 occluder runs fit)."""
MAX_OCCLUDER_RUNS = 1024
"""A measurement carries at most this many occluder runs (a 640-column scan-line has at most 320)."""
MAX_RUNS = 1024
"""A measurement carries at most this many foreground runs in ``runs`` (the same bound)."""


# --------------------------------------------------------------------------- payload base


class _Payload:
    """JSON (de)serialisation shared by all payloads; subclasses validate in ``__post_init__``."""

    TYPE: ClassVar[str] = ""

    def to_dict(self) -> dict[str, Any]:
        d = {"v": PROTOCOL_VERSION, "type": self.TYPE}
        d.update(asdict(self))  # type: ignore[call-overload]
        return d

    def to_bytes(self) -> bytes:
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False).encode("utf-8")

    @classmethod
    def from_dict(cls, d: object):
        if not isinstance(d, dict):
            raise ProtocolError(f"{cls.TYPE} payload must be a JSON object")
        if d.get("v") != PROTOCOL_VERSION:
            raise ProtocolError(f"unsupported protocol version {d.get('v')!r} (this side speaks {PROTOCOL_VERSION})")
        if d.get("type") != cls.TYPE:
            raise ProtocolError(f"expected a {cls.TYPE!r} payload, got type {d.get('type')!r}")
        kwargs = {}
        for f in fields(cls):  # type: ignore[arg-type]
            if f.name in d:
                kwargs[f.name] = d[f.name]
            elif _has_default(f):
                continue
            else:
                raise ProtocolError(f"{cls.TYPE} payload lacks field {f.name!r}")
        try:
            return cls(**kwargs)
        except ProtocolError:
            raise
        except (TypeError, ValueError) as exc:  # e.g. a list where a pair was expected
            raise ProtocolError(f"{cls.TYPE} payload: {exc}") from exc

    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES  # refused before parsing when larger

    @classmethod
    def from_bytes(cls, data: object):
        """Parse and validate; raises :class:`ProtocolError` on anything malformed."""
        return cls.from_dict(_loads(data, cls.MAX_BYTES))


def _has_default(f) -> bool:
    return f.default is not MISSING or f.default_factory is not MISSING  # type: ignore[misc]


def _to_raw_bytes(data: object) -> bytes:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return bytes(data)
    to_bytes = getattr(data, "to_bytes", None)  # zenoh.ZBytes
    if callable(to_bytes):
        return to_bytes()
    raise ProtocolError(f"payload must be bytes, got {type(data).__name__}")


def _loads(data: object, limit: int = MAX_PAYLOAD_BYTES) -> object:
    raw = _to_raw_bytes(data)
    if len(raw) > limit:
        raise ProtocolError(f"payload of {len(raw)} bytes exceeds {limit}")
    try:
        return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ProtocolError(f"payload is not valid UTF-8 JSON: {exc}") from exc


def _reject_constant(name: str):
    raise ProtocolError(f"payload contains {name}, which JSON does not allow")


# --------------------------------------------------------------------------- payloads


@dataclass(frozen=True)
class ForegroundRun:
    """One foreground run of a scan-line: columns ``[start, end)`` (px, end exclusive) and
    ``bottom_row`` (px, full-resolution image row, same pixel convention as ``center_row``): the
    lowest scanned row in which the run's columns are foreground, where a person's feet are;
    ``None`` when unknown (the node's scan rows do not reach the image's bottom). On the wire
    ``[start, end]`` or ``[start, end, bottom_row]``."""

    start: float
    end: float
    bottom_row: float | None = None

    def to_list(self) -> list[float]:
        out = [self.start, self.end]
        if self.bottom_row is not None:
            out.append(self.bottom_row)
        return out


def _occluder_runs(value: object, width: int) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, (list, tuple)):
        raise ProtocolError("occluder_runs must be a list of [start, end] pairs")
    if len(value) > MAX_OCCLUDER_RUNS:
        raise ProtocolError(f"{len(value)} occluder runs exceed {MAX_OCCLUDER_RUNS}")
    runs = []
    for run in value:
        if not isinstance(run, (list, tuple)) or len(run) != 2:
            raise ProtocolError(f"occluder run {run!r} must be a [start, end] pair")
        a = _finite(run[0], "occluder run start")
        b = _finite(run[1], "occluder run end")
        if not 0 <= a < b <= width:
            raise ProtocolError(f"occluder run {run!r} must satisfy 0 <= start < end <= image_width")
        runs.append((a, b))
    return tuple(runs)


def _foreground_runs(value: object, width: int) -> tuple[ForegroundRun, ...]:
    if not isinstance(value, (list, tuple)):
        raise ProtocolError("runs must be a list of [start, end] or [start, end, bottom_row] entries")
    if len(value) > MAX_RUNS:
        raise ProtocolError(f"{len(value)} runs exceed {MAX_RUNS}")
    out = []
    for run in value:
        if isinstance(run, ForegroundRun):
            run = run.to_list() if run.bottom_row is not None else [run.start, run.end]
        if not isinstance(run, (list, tuple)) or len(run) not in (2, 3):
            raise ProtocolError(f"run {run!r} must be [start, end] or [start, end, bottom_row]")
        a = _finite(run[0], "run start")
        b = _finite(run[1], "run end")
        if not 0 <= a < b <= width:
            raise ProtocolError(f"run {list(run)!r} must satisfy 0 <= start < end <= image_width")
        bottom = None if len(run) == 2 or run[2] is None else _finite(run[2], "run bottom_row", minimum=-0.5)
        out.append(ForegroundRun(a, b, bottom))
    return tuple(out)


@dataclass(frozen=True)
class Measurement(_Payload):
    """One camera's scan-line result for one frame (published every frame; answer to a query).

    ``center_col`` is the target's centre in full-resolution image columns (pixel centres at
    integer values, so 0 is the middle of the leftmost pixel), sub-pixel, ``None`` when not seen.
    ``occluder_runs`` are the other foreground runs as ``(start, end)`` columns, end exclusive.
    ``center_row`` (optional, px, same pixel convention as ``center_col``): the image row of the
    target's centre when the node knows it, ``None`` otherwise (always ``None`` when not seen). It
    is left out of the JSON when ``None``, so a node that does not send it speaks v1 as before.
    """

    TYPE: ClassVar[str] = "measurement"
    MAX_BYTES: ClassVar[int] = MAX_MEASUREMENT_BYTES

    room: str
    camera_id: str
    frame_index: int
    timestamp: float  # s, capture time on the node's time.time() clock
    seen: bool
    center_col: float | None  # px
    width_px: float  # px, width of the target run (0 when not seen)
    image_width: int  # px
    occluder_runs: tuple[tuple[float, float], ...] = ()
    node_version: str = ""
    blind: bool = False  # the node knows this camera cannot see now (ROI outside the image, a covered lens)
    center_row: float | None = None  # px, the target centre's image row when known; None: unknown
    runs: tuple[ForegroundRun, ...] | None = None  # every foreground run; None: the node does not send them

    def __post_init__(self):
        validate_name(self.room, "room")
        validate_name(self.camera_id, "camera id")
        _int(self.frame_index, "frame_index", minimum=0)
        if self.runs is not None:
            _set(self, "runs", _foreground_runs(self.runs, _int(self.image_width, "image_width", minimum=1)))
        if self.center_row is not None:
            if not self.seen:
                raise ProtocolError("center_row must be null when seen is false")
            _set(self, "center_row", _finite(self.center_row, "center_row", minimum=-0.5))
        _finite(self.timestamp, "timestamp", minimum=0.0)
        _bool(self.seen, "seen")
        width = _int(self.image_width, "image_width", minimum=1)
        if self.seen:
            if self.center_col is None:
                raise ProtocolError("center_col must be a number when seen is true")
            c = _finite(self.center_col, "center_col")
            if not -0.5 <= c <= width - 0.5:
                raise ProtocolError(f"center_col {c} is outside the image (width {width})")
            _set(self, "center_col", c)
        elif self.center_col is not None:
            raise ProtocolError("center_col must be null when seen is false")
        _set(self, "width_px", _finite(self.width_px, "width_px", minimum=0.0))
        _set(self, "occluder_runs", _occluder_runs(self.occluder_runs, width))
        _bool(self.blind, "blind")
        _set(self, "node_version", _str(self.node_version, "node_version", max_len=64))
        _set(self, "timestamp", float(self.timestamp))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["occluder_runs"] = [list(r) for r in self.occluder_runs]
        if d["center_row"] is None:
            del d["center_row"]  # unknown: the v1 payload of a node that measures no row
        if self.runs is None:
            del d["runs"]  # not sent: the v1 payload of a node that only sends occluder_runs
        else:
            d["runs"] = [r.to_list() for r in self.runs]
        return d


@dataclass(frozen=True)
class NodeInfo(_Payload):
    """What a camera is: answer on :func:`info_key`."""

    TYPE: ClassVar[str] = "info"

    room: str
    camera_id: str
    resolution: tuple[int, int]  # (width, height) px
    source: str  # the source URI, e.g. "v4l2:serial=ABC123"
    fps: float  # frames/s the source delivers (nominal), 0 if unknown
    version: str  # labnode version
    hostname: str
    scanline: dict[str, Any] = field(default_factory=dict)  # ScanlineConfig in effect (informative)
    foot_rows: bool | None = None  # do the scan rows reach the image's bottom (runs' bottom rows known)? None: not said
    pan_change_deg: float | None = None  # degrees the camera turned (as theta: + left) since its view reference
    tilt_change_deg: float | None = None  # degrees it tilted (as tilt: + down) since then; None: not checked

    def __post_init__(self):
        validate_name(self.room, "room")
        validate_name(self.camera_id, "camera id")
        res = self.resolution
        if not isinstance(res, (list, tuple)) or len(res) != 2:
            raise ProtocolError("resolution must be [width, height]")
        _set(self, "resolution", (_int(res[0], "resolution width", minimum=1),
                                  _int(res[1], "resolution height", minimum=1)))
        _str(self.source, "source")
        _set(self, "fps", _finite(self.fps, "fps", minimum=0.0))
        _str(self.version, "version", max_len=64)
        _str(self.hostname, "hostname", max_len=255)
        if not isinstance(self.scanline, dict):
            raise ProtocolError("scanline must be an object")
        if self.foot_rows is not None:
            _bool(self.foot_rows, "foot_rows")
        if (self.pan_change_deg is None) != (self.tilt_change_deg is None):
            raise ProtocolError("pan_change_deg and tilt_change_deg come together")
        for name in ("pan_change_deg", "tilt_change_deg"):
            if getattr(self, name) is not None:
                _set(self, name, _finite(getattr(self, name), name, minimum=-180.0))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["resolution"] = list(self.resolution)
        for name in ("foot_rows", "pan_change_deg", "tilt_change_deg"):
            if d[name] is None:
                del d[name]  # not said: the v1 payload of an older node (or one without a view reference)
        return d


@dataclass(frozen=True)
class MeasurementRequest(_Payload):
    """Query payload on :func:`query_key`: the frame nearest ``timestamp`` (s), else the latest.

    ``max_dt`` (s), when given, makes the node answer with an error instead of a measurement
    farther than that from ``timestamp`` (e.g. the ring buffer no longer holds that time).
    An empty query payload means "latest".
    """

    TYPE: ClassVar[str] = "measurement_request"

    timestamp: float | None = None
    max_dt: float | None = None

    def __post_init__(self):
        if self.timestamp is not None:
            _set(self, "timestamp", _finite(self.timestamp, "timestamp", minimum=0.0))
        if self.max_dt is not None:
            _set(self, "max_dt", _finite(self.max_dt, "max_dt", minimum=0.0))


@dataclass(frozen=True)
class ErrorReply(_Payload):
    """Payload of a zenoh error reply (``Query.reply_err``) from a node."""

    TYPE: ClassVar[str] = "error"

    code: str  # "no_frame" | "too_far" | "bad_request"
    message: str

    def __post_init__(self):
        _str(self.code, "code", max_len=64)
        _str(self.message, "message")


@dataclass(frozen=True)
class Estimate(_Payload):
    """The cluster head's target estimate for one tick, published on :func:`estimate_key`."""

    TYPE: ClassVar[str] = "estimate"

    room: str
    tick: int
    timestamp: float  # s, time.time() of the measurements used
    mean: tuple[float, float]  # floor (X, Y) in scene units
    cov: tuple[tuple[float, float], tuple[float, float]]  # scene units^2, symmetric PSD
    cameras_asked: tuple[str, ...]
    cameras_seen: tuple[str, ...]
    method: str  # localization method, e.g. "linear", "bayes", "prior"
    tracks: tuple[TrackEstimate, ...] | None = None  # everyone tracked (camnet.wiretracks); None: not sent

    def __post_init__(self):
        validate_name(self.room, "room")
        _int(self.tick, "tick", minimum=0)
        _set(self, "timestamp", _finite(self.timestamp, "timestamp", minimum=0.0))
        if not isinstance(self.mean, (list, tuple)) or len(self.mean) != 2:
            raise ProtocolError("mean must be [x, y]")
        _set(self, "mean", (_finite(self.mean[0], "mean x"), _finite(self.mean[1], "mean y")))
        c = self.cov
        if not isinstance(c, (list, tuple)) or len(c) != 2 or any(
                not isinstance(r, (list, tuple)) or len(r) != 2 for r in c):
            raise ProtocolError("cov must be a 2x2 nested list")
        cov = tuple(tuple(_finite(v, "cov entry") for v in row) for row in c)
        if abs(cov[0][1] - cov[1][0]) > 1e-9 * max(1.0, abs(cov[0][1])):
            raise ProtocolError("cov must be symmetric")
        determinant = cov[0][0] * cov[1][1] - cov[0][1] ** 2
        if cov[0][0] < 0 or cov[1][1] < 0 or determinant < -1e-9 * max(1.0, cov[0][0] * cov[1][1]):
            raise ProtocolError("cov must be positive semi-definite")
        _set(self, "cov", cov)
        asked = _name_list(self.cameras_asked, "cameras_asked")
        seen = _name_list(self.cameras_seen, "cameras_seen")
        if not set(seen) <= set(asked):
            raise ProtocolError("cameras_seen must be a subset of cameras_asked")
        _set(self, "cameras_asked", asked)
        _set(self, "cameras_seen", seen)
        _str(self.method, "method", max_len=64)
        if self.tracks is not None:
            _set(self, "tracks", track_list(self.tracks, asked))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["mean"] = list(self.mean)
        d["cov"] = [list(r) for r in self.cov]
        d["cameras_asked"] = list(self.cameras_asked)
        d["cameras_seen"] = list(self.cameras_seen)
        if self.tracks is None:
            del d["tracks"]  # not sent: the v1 payload of a head that tracks one target
        else:
            d["tracks"] = [t.to_dict() for t in self.tracks]
        return d


@dataclass(frozen=True)
class OccluderPriors(_Payload):
    """Gaussian priors of the moving occluders (people), from a tracker other than the head.

    Published on :func:`occluders_key`; the cluster head selects with the latest one it received.
    ``means`` in scene units, ``covs`` 2x2 symmetric positive definite in scene units^2.
    """

    TYPE: ClassVar[str] = "occluder_priors"

    room: str
    timestamp: float  # s, time.time() the priors refer to
    means: tuple[tuple[float, float], ...]
    covs: tuple[tuple[tuple[float, float], tuple[float, float]], ...]

    def __post_init__(self):
        validate_name(self.room, "room")
        _set(self, "timestamp", _finite(self.timestamp, "timestamp", minimum=0.0))
        if not isinstance(self.means, (list, tuple)) or not isinstance(self.covs, (list, tuple)):
            raise ProtocolError("means and covs must be lists")
        if len(self.means) != len(self.covs):
            raise ProtocolError(f"{len(self.means)} means but {len(self.covs)} covs")
        means, covs = [], []
        for i, (m, c) in enumerate(zip(self.means, self.covs)):
            if not isinstance(m, (list, tuple)) or len(m) != 2:
                raise ProtocolError(f"means[{i}] must be [x, y]")
            if not isinstance(c, (list, tuple)) or len(c) != 2 or any(
                    not isinstance(r, (list, tuple)) or len(r) != 2 for r in c):
                raise ProtocolError(f"covs[{i}] must be a 2x2 nested list")
            cov = tuple(tuple(_finite(v, f"covs[{i}] entry") for v in row) for row in c)
            a, b, d = cov[0][0], cov[0][1], cov[1][1]
            if abs(b - cov[1][0]) > 1e-9 * max(1.0, abs(b)) or a <= 0 or a * d - b * b <= 0:
                raise ProtocolError(f"covs[{i}] must be symmetric positive definite")
            means.append((_finite(m[0], f"means[{i}] x"), _finite(m[1], f"means[{i}] y")))
            covs.append(cov)
        _set(self, "means", tuple(means))
        _set(self, "covs", tuple(covs))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["means"] = [list(m) for m in self.means]
        d["covs"] = [[list(r) for r in c] for c in self.covs]
        return d


@dataclass(frozen=True)
class ClockReply(_Payload):
    """A node's answer on :func:`clock_key`: when the query arrived and when the answer left, on the
    node's own clock (s since the epoch). With its own send and receive times t0 and t3 the head
    gets the offset ((t1 - t0) + (t2 - t3)) / 2 and the round trip (t3 - t0) - (t2 - t1), as NTP does."""

    TYPE: ClassVar[str] = "clock"

    receive_time: float
    send_time: float

    def __post_init__(self):
        _set(self, "receive_time", _finite(self.receive_time, "receive_time", minimum=0.0))
        _set(self, "send_time", _finite(self.send_time, "send_time", minimum=0.0))
        if self.send_time < self.receive_time:
            raise ProtocolError("send_time must not be before receive_time")


PAYLOAD_TYPES: dict[str, type[_Payload]] = {
    cls.TYPE: cls for cls in (Measurement, NodeInfo, MeasurementRequest, ErrorReply, Estimate, OccluderPriors,
                              ClockReply)
}


def decode(data: object) -> _Payload:
    """Parse any camnet payload by its ``type`` field."""
    d = _loads(data)
    if not isinstance(d, dict):
        raise ProtocolError("payload must be a JSON object")
    cls = PAYLOAD_TYPES.get(d.get("type"))  # type: ignore[arg-type]
    if cls is None:
        raise ProtocolError(f"unknown payload type {d.get('type')!r}")
    return cls.from_dict(d)


def parse_request(payload: object | None, parameters: object = None) -> MeasurementRequest:
    """The request carried by a query: its JSON payload, else selector parameters
    ``?timestamp=<s>;max_dt=<s>``, else "latest"."""
    if payload is not None:
        raw = _to_raw_bytes(payload)
        if raw.strip():
            return MeasurementRequest.from_bytes(raw)
    params = str(parameters or "")
    if not params:
        return MeasurementRequest()
    values: dict[str, float] = {}
    for part in params.split(";"):
        if not part:
            continue
        name, _, value = part.partition("=")
        if name not in ("timestamp", "max_dt"):
            raise ProtocolError(f"unknown query parameter {name!r}")
        try:
            values[name] = float(value)
        except ValueError as exc:
            raise ProtocolError(f"query parameter {name}={value!r} is not a number") from exc
    return MeasurementRequest(**values)
