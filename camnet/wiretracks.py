"""The tracked people of an `Estimate` (its optional `tracks`, docs/protocol.md): one record per
person, validated here so that camnet.protocol stays short. Import them through camnet.protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from camnet.wirefields import ProtocolError, _finite, _int, _name_list, _set

MAX_TRACKS = 256
"""An estimate carries at most this many tracks (a room holds far fewer people)."""


def _cov2(value: object, what: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """A 2x2 symmetric positive semi-definite covariance, scene units²."""
    if not isinstance(value, (list, tuple)) or len(value) != 2 or any(
            not isinstance(r, (list, tuple)) or len(r) != 2 for r in value):
        raise ProtocolError(f"{what} must be a 2x2 nested list")
    c = tuple(tuple(_finite(v, f"{what} entry") for v in row) for row in value)
    if abs(c[0][1] - c[1][0]) > 1e-9 * max(1.0, abs(c[0][1])):
        raise ProtocolError(f"{what} must be symmetric")
    if c[0][0] < 0 or c[1][1] < 0 or c[0][0] * c[1][1] - c[0][1] ** 2 < -1e-9 * max(1.0, c[0][0] * c[1][1]):
        raise ProtocolError(f"{what} must be positive semi-definite")
    return c  # type: ignore[return-value]


@dataclass(frozen=True)
class TrackEstimate:
    """One tracked person: a stable `id` (0 is the colour-marked target), floor `mean` (X, Y, scene
    units), `cov` (scene units²) and the cameras whose answers placed it in this tick."""

    id: int
    mean: tuple[float, float]
    cov: tuple[tuple[float, float], tuple[float, float]]
    cameras_seen: tuple[str, ...] = ()

    def __post_init__(self):
        _int(self.id, "track id", minimum=0)
        if not isinstance(self.mean, (list, tuple)) or len(self.mean) != 2:
            raise ProtocolError(f"track {self.id} mean must be [x, y]")
        _set(self, "mean", (_finite(self.mean[0], "track mean x"), _finite(self.mean[1], "track mean y")))
        _set(self, "cov", _cov2(self.cov, f"track {self.id} cov"))
        _set(self, "cameras_seen", _name_list(self.cameras_seen, f"track {self.id} cameras_seen"))

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "mean": list(self.mean), "cov": [list(r) for r in self.cov],
                "cameras_seen": list(self.cameras_seen)}


_TRACK_KEYS = ("id", "mean", "cov", "cameras_seen")


def track_list(value: object, cameras_asked: tuple[str, ...]) -> tuple[TrackEstimate, ...]:
    """`tracks` as records: a list of objects {id, mean, cov, cameras_seen} (unknown keys ignored, as
    the versioning rule says), distinct ids, each one's cameras among `cameras_asked`."""
    if not isinstance(value, (list, tuple)):
        raise ProtocolError("tracks must be a list of {id, mean, cov, cameras_seen} objects")
    if len(value) > MAX_TRACKS:
        raise ProtocolError(f"{len(value)} tracks exceed {MAX_TRACKS}")
    out = []
    for i, t in enumerate(value):
        if isinstance(t, dict):
            missing = [k for k in _TRACK_KEYS[:3] if k not in t]
            if missing:
                raise ProtocolError(f"tracks[{i}] lacks {missing[0]!r}")
            t = TrackEstimate(t["id"], t["mean"], t["cov"], t.get("cameras_seen", ()))
        elif not isinstance(t, TrackEstimate):
            raise ProtocolError(f"tracks[{i}] must be an object with id, mean, cov, cameras_seen")
        if not set(t.cameras_seen) <= set(cameras_asked):
            raise ProtocolError(f"tracks[{i}] cameras_seen must be a subset of cameras_asked")
        out.append(t)
    ids = [t.id for t in out]
    if len(set(ids)) != len(ids):
        raise ProtocolError("tracks ids must be distinct")
    return tuple(out)
