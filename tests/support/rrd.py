"""A saved Rerun recording read back as rows, for tests (rerun 0.41's `rerun.chunk.RrdReader`;
its DataFusion reader needs the `datafusion` package, which camnet does not depend on)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Row:
    """One logged row of one entity: its times (timeline -> value; none when static) and its
    components (`Archetype:field` -> the logged batch)."""

    entity: str
    static: bool
    times: dict
    components: dict


def read_rows(path: str | Path) -> list[Row]:
    """Every row of the recording stored in `path` (the blueprint left out), in file order."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch().to_pydict()
        timelines = set(chunk.timeline_names)
        names = [n for n in batch if n != "rerun.controls.RowId" and n not in timelines]
        for i in range(chunk.num_rows):
            rows.append(Row(chunk.entity_path, chunk.is_static, {t: batch[t][i] for t in timelines},
                            {n: batch[n][i] for n in names if batch[n][i] is not None}))
    return rows


def at(rows: list[Row], entity: str, timeline: str, value) -> list[Row]:
    """The rows of `entity` logged at `timeline` = `value`."""
    return [r for r in rows if r.entity == entity and r.times.get(timeline) == value]


def static(rows: list[Row], entity: str) -> dict:
    """The static components of `entity`, merged."""
    out: dict = {}
    for r in rows:
        if r.entity == entity and r.static:
            out.update(r.components)
    return out


def rgba(packed: int) -> tuple[int, int, int, int]:
    """A Rerun colour component (0xRRGGBBAA) as (r, g, b, a)."""
    return (packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF
