"""The scene's `[people]` section: the body model of the people in the room (a vertical cylinder,
clusterhead.core.people) and the multi-target tracker's settings (clusterhead.core.tracks).

camnet.scene reads and writes it through these helpers (the section is the scene file's; this
module only keeps scene.py short). Lengths are scene units; the defaults are given in metres and
converted, and were fitted on WILDTRACK's even half (docs/results.md, "Several people").
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from camnet.fields import FieldReader

DEFAULTS_M = {"radius": 0.18, "height": 1.83, "gate": 1.5, "accel_sigma": 0.15, "speed_sigma": 1.0}
"""Default lengths in metres (`accel_sigma` in m/s², `speed_sigma` in m/s)."""
DEFAULT_COUNTS = {"birth_hits": 2, "death_misses": 3}


@dataclass(frozen=True)
class PeopleModel:
    """A person: a vertical cylinder of `radius` and `height` (scene units) standing on the floor.
    Tracks are born after `birth_hits` detections in a row and die after `death_misses` frames
    without one; a detection farther than `gate` (scene units) from a track's prediction (a
    Mahalanobis gate of that size) is never that track's; `accel_sigma` (scene units/s²) is the
    constant-velocity model's white acceleration; `speed_sigma` (scene units/s) a new track's speed
    spread per axis (a walker's)."""

    radius: float
    height: float
    birth_hits: int
    death_misses: int
    gate: float
    accel_sigma: float
    speed_sigma: float


def default_people(metres_per_unit: float) -> PeopleModel:
    """The defaults in a scene whose unit is `metres_per_unit` metres."""
    lengths = {k: v / metres_per_unit for k, v in DEFAULTS_M.items()}
    return PeopleModel(**lengths, **DEFAULT_COUNTS)


def read_people(r: FieldReader, data: Any, metres_per_unit: float) -> PeopleModel:
    """`[people]`: every key optional (its default otherwise); one-line errors name the key."""
    table: Mapping[str, Any] = r.table(data, "people")
    names = [f.name for f in fields(PeopleModel)]
    r.keys(table, "people", names)
    base = default_people(metres_per_unit)
    values: dict[str, Any] = {}
    for name in names:
        if name not in table:
            values[name] = getattr(base, name)
        elif name in DEFAULT_COUNTS:
            values[name] = r.integer(table[name], f"people.{name}", minimum=1, maximum=1000)
        else:
            values[name] = r.number(table[name], f"people.{name}", positive=True)
    if values["height"] <= values["radius"]:
        raise r.fail("people.height", f"{values['height']:g} must exceed the radius {values['radius']:g}")
    return PeopleModel(**values)


def people_lines(model: PeopleModel | None, fmt) -> list[str]:
    """The section as TOML lines (`fmt` formats a number as the scene writer does); none when not given."""
    if model is None:
        return []
    out = ["", "[people]"]
    for f in fields(PeopleModel):
        v = getattr(model, f.name)
        out.append(f"{f.name} = {v}" if isinstance(v, int) else f"{f.name} = {fmt(v)}")
    return out
