"""What a node serves (`CameraSpec`, `NodeConfig`) and its file, node.toml (docs/labnode.md).

node.toml is read through `camnet.fields.FieldReader`, as the scene and session files are: every
value is checked for type, finiteness and range, and a bad one is refused in one line naming the
file and the dotted key (`camnet.errors.UserError`, exit code 2). The ranges of the scan-line
parameters stay with `ScanlineConfig`, which owns them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from camnet import protocol as P
from camnet.errors import UserError, read_user_toml
from camnet.fields import FieldReader, number_problem, shown
from camnet.view_reference import load_view_reference
from labnode.scanline import ScanlineConfig
from labnode.sources import check_source_uri, source_option_kinds


@dataclass(frozen=True)
class CameraSpec:
    """One camera served by the node."""

    camera_id: str
    source: str  # URI, see labnode.sources
    source_options: dict[str, Any] = field(default_factory=dict)
    scanline: ScanlineConfig = field(default_factory=ScanlineConfig)
    background_image: str | None = None  # optional image of the empty scene (else learned)
    reference: str | None = None  # its view reference file (camnet.view_reference): the node watches for a bump

    def __post_init__(self):
        P.validate_name(self.camera_id, "camera id")


RING_SIZE_RANGE = (1, 100_000)  # per camera (55 min at 30 fps, ~30 MB: a replay keeps a whole session)
BACKOFF_MIN_S = 0.05  # s: the shortest retry delay (a zero back-off would flood the log)
BACKOFF_MAX_S = 3600.0  # s: the longest
_RANGES = {"ring_size": {"integer": True, "minimum": RING_SIZE_RANGE[0], "maximum": RING_SIZE_RANGE[1]},
           **{name: {"minimum": BACKOFF_MIN_S, "maximum": BACKOFF_MAX_S, "unit": "s"}
              for name in ("backoff_s", "backoff_max_s")}}
"""NodeConfig's numbers, as `camnet.fields.number_problem` checks them (node.toml's reader and the flags too)."""


@dataclass(frozen=True)
class NodeConfig:
    """A node's cameras and network; defaults are those of node.toml (docs/labnode.md)."""

    cameras: tuple[CameraSpec, ...]
    room: str = "lab"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    ring_size: int = 64  # measurements kept per camera for nearest-timestamp queries (~2 s at 30 fps)
    backoff_s: float = 0.5  # s, first retry delay after a source failure, doubling...
    backoff_max_s: float = 10.0  # s, ...up to this
    keys: Path | None = None  # the lab's keys folder: one TLS identity per camera (camnet.keys)
    insecure: bool = False  # accept an open link beyond loopback without keys (warned at every start)
    client: bool = False  # zenoh client mode: reach the head only through the routers in `connect`
    log_measurements: Path | None = None  # folder of measurement logs, one <camera>.jsonl each (labnode.mlog)
    # how the user gave the network settings (labnode run's flags), so the node's refusal and INSECURE
    # warning say them so (camnet.network.NetworkSettings.words); node.toml's keys are the settings' names
    network_words: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        P.validate_name(self.room, "room")
        ids = [c.camera_id for c in self.cameras]
        if not ids:
            raise ValueError("a node needs at least one camera")
        if len(set(ids)) != len(ids):
            raise ValueError(f"camera ids must be unique, got {ids}")
        for name, bounds in _RANGES.items():
            reason = number_problem(getattr(self, name), **bounds)
            if reason:
                raise ValueError(f"{name} {reason}, got {shown(getattr(self, name))}")
        if self.backoff_max_s < self.backoff_s:
            raise ValueError(f"backoff_max_s ({self.backoff_max_s:g} s) must be >= backoff_s ({self.backoff_s:g} s)")
        for name in ("multicast_scouting", "insecure", "client"):  # a truthy "false" must not turn them on
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("keys", "log_measurements"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, Path(getattr(self, name)))


# --------------------------------------------------------------------------- node.toml

NETWORK_WORDS = {"keys": 'keys = "DIR"', "insecure": "insecure = true"}
"""node.toml's keys are the network settings' own names (camnet.network.SETTINGS); the two a refusal
suggests setting are said with a value, as a user writes them in the file."""

TOP_KEYS = ("room", "connect", "listen", "multicast_scouting", "ring_size", "backoff_s", "backoff_max_s",
            "keys", "insecure", "client", "log_measurements", "scanline", "camera")
CAMERA_KEYS = ("id", "source", "options", "scanline", "background", "reference")
_SCANLINE_DEFAULTS = {f.name: f.default for f in fields(ScanlineConfig)}


class NodeFileReader(FieldReader):
    """node.toml's checks: endpoint lists, paths relative to the file, scan-line value types (a
    boolean is FieldReader's: a truthy "false" or 1 never turns a switch on)."""

    def endpoints(self, value: Any, key: str) -> tuple[str, ...]:
        if not isinstance(value, list) or not all(isinstance(e, str) for e in value):
            raise self.fail(key, "must be a list of endpoint strings")
        return tuple(value)

    def scanline_types(self, table: Mapping[str, Any], key: str) -> None:
        """Each known scan-line value has the type of its default: integers where the default is
        one (2.5 rows is refused, never truncated), finite numbers, lists of integers of the right
        length for the row range and colour bounds; ranges and unknown names are ScanlineConfig's."""
        for name, value in table.items():
            default = _SCANLINE_DEFAULTS.get(name, None)
            where = f"{key}.{name}"
            if isinstance(default, bool):
                self.boolean(value, where)
            elif isinstance(default, int):
                self.integer(value, where)
            elif isinstance(default, float):
                self.number(value, where)
            elif name in _SCANLINE_LISTS:
                self.int_list(value, where, _SCANLINE_LISTS[name])

    def option_types(self, options: Mapping[str, Any], kinds: Mapping[str, Any], key: str) -> None:
        """In a TOML file a number option is a TOML number and a switch a TOML boolean (a URI's
        options are text and converted; a file's must not change type silently)."""
        for name, value in options.items():
            kind, where = kinds.get(name), f"{key}.{name}"
            if kind is bool:
                self.boolean(value, where)
            elif kind is int:
                self.integer(value, where)
            elif kind is float:
                self.number(value, where)

    def int_list(self, value: Any, key: str, length: int) -> list[int]:
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(key, f"must be a list of {length} integers, got {value!r}")
        for i, v in enumerate(value):
            self.integer(v, f"{key}[{i}]")
        return value


_SCANLINE_LISTS = {"roi_rows": 2, "target_hsv_low": 3, "target_hsv_high": 3}


def load_node_config(path: str | Path, *, overrides: dict[str, Any] | None = None) -> NodeConfig:
    """Read ``node.toml`` (see docs/labnode.md); raises camnet.errors.UserError naming the field.

    `overrides` (plain values from the command line) replace the file's top-level settings.
    """
    path = Path(path)
    src = str(path)
    reader = NodeFileReader(src)
    data = read_user_toml(path)
    reader.keys(data, "", TOP_KEYS)
    base_scan = reader.table(data.get("scanline", {}), "scanline")
    reader.scanline_types(base_scan, "scanline")
    cams_raw = data.get("camera", [])
    if not isinstance(cams_raw, list) or not cams_raw:
        raise reader.fail("camera", "at least one [[camera]] table is required")
    cameras = tuple(_read_camera(reader, c, f"camera[{i}]", base_scan, path.parent) for i, c in enumerate(cams_raw))
    settings = {**_read_settings(reader, data, path.parent), **(overrides or {})}
    try:
        return NodeConfig(cameras=cameras, **settings)
    except (TypeError, ValueError) as exc:
        raise UserError(str(exc), source=src) from None


def _read_settings(reader: NodeFileReader, data: Mapping[str, Any], base_dir: Path) -> dict[str, Any]:
    """The top-level settings the file gives (the rest keep NodeConfig's defaults)."""
    out: dict[str, Any] = {}
    if "room" in data:
        out["room"] = _name(reader, reader.string(data["room"], "room"), "room", "room")
    for key in ("multicast_scouting", "insecure", "client"):
        if key in data:
            out[key] = reader.boolean(data[key], key)
    if "ring_size" in data:
        out["ring_size"] = reader.integer(data["ring_size"], "ring_size", minimum=RING_SIZE_RANGE[0],
                                          maximum=RING_SIZE_RANGE[1])
    for key in ("backoff_s", "backoff_max_s"):
        if key in data:
            out[key] = reader.number(data[key], key, minimum=BACKOFF_MIN_S, maximum=BACKOFF_MAX_S, unit="s")
    if "backoff_s" in out and "backoff_max_s" in out and out["backoff_max_s"] < out["backoff_s"]:
        raise reader.fail("backoff_max_s",
                          f"must be >= backoff_s ({out['backoff_s']:g} s), got {out['backoff_max_s']:g}")
    for key in ("connect", "listen"):
        if key in data:
            out[key] = reader.endpoints(data[key], key)
    for key in ("keys", "log_measurements"):  # folders, relative to the file
        if key in data:
            out[key] = base_dir / reader.string(data[key], key)
    return out


def _name(reader: NodeFileReader, name: str, key: str, what: str) -> str:
    """A room or camera id (a zenoh key chunk), or one line naming the file and its key."""
    try:
        return P.validate_name(name, what)
    except P.ProtocolError as exc:
        raise reader.fail(key, str(exc)) from None


def _read_camera(reader: NodeFileReader, c: Any, where: str, base_scan: Mapping[str, Any],
                 base_dir: Path) -> CameraSpec:
    """One [[camera]] table; relative paths (file: sources, background) are relative to the file."""
    c = reader.table(c, where)
    reader.keys(c, where, CAMERA_KEYS)
    camera_id = _name(reader, reader.string(reader.require(c, where, "id"), f"{where}.id"), f"{where}.id", "camera id")
    source = reader.string(reader.require(c, where, "source"), f"{where}.source")
    own_scan = reader.table(c.get("scanline", {}), f"{where}.scanline")
    reader.scanline_types(own_scan, f"{where}.scanline")
    try:
        scan = ScanlineConfig.from_dict({**base_scan, **own_scan})
    except (TypeError, ValueError) as exc:
        raise reader.fail(f"{where}.scanline", str(exc)) from None
    if source.startswith("file:") and not Path(source[5:].split("?")[0]).is_absolute():
        source = f"file:{(base_dir / source[5:]).as_posix()}"
    background = None
    if "background" in c:
        if not isinstance(c["background"], str):
            raise reader.fail(f"{where}.background", "must be a path (a string)")
        background = str(base_dir / c["background"])
        if not Path(background).is_file():
            raise reader.fail(f"{where}.background", f"no such file {background}")
    reference = _read_reference(reader, c, where, base_dir, camera_id)
    options = dict(reader.table(c.get("options", {}), f"{where}.options"))
    try:
        reader.option_types(options, source_option_kinds(source), f"{where}.options")
        check_source_uri(source, **options)
        return CameraSpec(camera_id, source, options, scan, background, reference)
    except ValueError as exc:
        raise reader.fail(where, str(exc)) from None


def _read_reference(reader: NodeFileReader, c: Mapping[str, Any], where: str, base_dir: Path,
                    camera_id: str) -> str | None:
    """The camera's view reference file (relative to node.toml), read now so a bad one stops the start."""
    if "reference" not in c:
        return None
    path = base_dir / reader.string(c["reference"], f"{where}.reference")
    if not path.is_file():
        raise reader.fail(f"{where}.reference", f"no such file {path}")
    ref = load_view_reference(path)
    if ref.camera_id != camera_id:
        raise reader.fail(f"{where}.reference", f"{path} is camera {ref.camera_id!r}'s reference, not {camera_id!r}'s")
    return str(path)
