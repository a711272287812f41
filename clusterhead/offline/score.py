"""`clusterhead score`'s edge: a dataset and its scene read, every frame scored by
`clusterhead.core.scoring` on a pool of worker processes, and the result as JSON, a table and a PNG.

Each target's random stream is seeded by (seed, frame, person) (`scoring.target_rng`), so the
numbers depend on the seed only, not on the number of workers or how the frames are chunked.
"""

from __future__ import annotations

import io
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from camnet.errors import UserError
from camnet.scene import METRES_PER_UNIT, Scene, load_scene
from clusterhead.core.geometry import RoomModel
from clusterhead.core.scoring import ALL, AnnotatedPerson, Protocol, Tally, score_frame, summarize
from clusterhead.offline.workers import map_in_pool
from recordings.dataset import DATASET_FILE, load_dataset

CHUNK_FRAMES = 4  # frames per task: small enough for a smooth progress bar, large enough to amortize


def cm_per_unit(units: str) -> float:
    """Centimetres in one scene unit."""
    return METRES_PER_UNIT[units] / 0.01


@dataclass(frozen=True)
class FrameTask:
    """Frames to score: (frame number, its people) each."""

    frames: tuple[tuple[int, tuple[AnnotatedPerson, ...]], ...]


@dataclass(frozen=True)
class ScoreResult:
    protocol: Protocol
    units: str  # the scene's
    tally: Tally
    frames: int
    elapsed_s: float  # wall time, s
    workers: int


# ============================================================================ inputs


def load_inputs(dataset_dir: str | Path, scene_path: str | Path | None) -> tuple[Any, Scene]:
    """The dataset and its scene (default: the one its dataset.toml names), or one line saying why not."""
    dataset = load_dataset(dataset_dir, with_scene=scene_path is None)
    if scene_path is not None:
        return dataset, load_scene(scene_path)
    if dataset.scene is None:
        raise UserError("names no scene file: give the scene with --scene SCENE.toml",
                        source=str(Path(dataset_dir) / DATASET_FILE), field="scene")
    return dataset, dataset.scene


def frame_people(dataset, scene: Scene) -> list[tuple[int, tuple[AnnotatedPerson, ...]]]:
    """The dataset's frames as the scorer's people: boxes by scene camera index, positions in the
    scene's units. A dataset camera the scene does not have is an error (its boxes would be lost)."""
    index = {c.id: i for i, c in enumerate(scene.cameras)}
    missing = [c for c in dataset.camera_ids if c not in index]
    if missing:
        raise UserError(f"the scene has no camera {', '.join(map(repr, missing))} of the dataset "
                        f"(scene cameras: {', '.join(index)})", source=scene.source, field="cameras")
    for cam in dataset.cameras:
        intr = scene.cameras[index[cam.camera_id]].intrinsics
        if intr is not None and (intr.width, intr.height) != (cam.width, cam.height):
            raise UserError(f"camera {cam.camera_id!r}: the boxes are in {cam.width}x{cam.height} images but the "
                            f"scene's intrinsics are for {intr.width}x{intr.height}", source=scene.source,
                            field="cameras")
    to_scene = METRES_PER_UNIT[dataset.units] / METRES_PER_UNIT[scene.units]
    cams = [index[c] for c in dataset.camera_ids]
    out = []
    for f, number in enumerate(dataset.frames):
        rows = dataset.rows_of(f)
        people = []
        for r in range(rows.start, rows.stop):
            boxes = {cams[c]: tuple(float(v) for v in dataset.boxes[r, c])
                     for c in range(len(cams)) if not np.isnan(dataset.boxes[r, c, 0])}
            position = np.asarray(dataset.positions[r], float) * to_scene
            people.append(AnnotatedPerson(int(dataset.person[r]), position, boxes))
        out.append((int(number), tuple(people)))
    return out


# ============================================================================ the run


_WORKER: dict[str, Any] = {}


def _worker_init(scene: Scene, protocol: Protocol) -> None:
    _WORKER["room"] = RoomModel.from_scene(scene)
    _WORKER["protocol"] = protocol


def _score_task(task: FrameTask) -> tuple[Tally, int]:
    return _score_frames(_WORKER["room"], _WORKER["protocol"], task), len(task.frames)


def _score_frames(room: RoomModel, protocol: Protocol, task: FrameTask) -> Tally:
    tally = Tally()
    for number, people in task.frames:
        tally.add(score_frame(room, people, number, protocol), len(people))
    return tally


def run_score(scene: Scene, frames: Sequence[tuple[int, tuple[AnnotatedPerson, ...]]], protocol: Protocol,
              workers: int | None = None, progress: Callable[[int], None] | None = None) -> ScoreResult:
    """Score every frame on `workers` processes (default: all cores; 1: in this process);
    `progress(n)` is called as frames finish. Spawned workers: a script needs the main guard."""
    t0 = time.perf_counter()
    tasks = [FrameTask(tuple(frames[i:i + CHUNK_FRAMES])) for i in range(0, len(frames), CHUNK_FRAMES)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    tally = Tally()
    if workers == 1:
        room = RoomModel.from_scene(scene)
        for task in tasks:
            tally.merge(_score_frames(room, protocol, task))
            if progress:
                progress(len(task.frames))
    else:
        _run_pool(scene, protocol, tasks, workers, tally, progress)
    return ScoreResult(protocol, scene.units, tally, len(frames), time.perf_counter() - t0, workers)


def _run_pool(scene: Scene, protocol: Protocol, tasks: list[FrameTask], workers: int, tally: Tally,
              progress: Callable[[int], None] | None) -> None:
    def done(result: tuple[Tally, int]) -> None:
        if progress:
            progress(result[1])

    results = map_in_pool(_score_task, tasks, workers, initializer=_worker_init, initargs=(scene, protocol),
                          on_done=done)
    for part, _ in results:  # in frame order, whatever finished first: the same sums, bit for bit
        tally.merge(part)


# ============================================================================ reports


def summary_json(result: ScoreResult) -> dict[str, Any]:
    """`score --json`'s one object: lengths in cm whatever the scene's units."""
    rows = summarize(result.tally, result.protocol, cm_per_unit(result.units))
    return {"units": "cm", "targets": int(result.tally.targets), "rows": rows}


def format_table(summary: dict[str, Any], title: str = "") -> str:
    """RMS per selector against k, one block per localizer (the median and the fallbacks beside)."""
    rows = summary["rows"]
    selectors = list(dict.fromkeys(r["selector"] for r in rows))
    localizers = list(dict.fromkeys(r["localizer"] for r in rows))
    ks = sorted({r["k"] for r in rows if r["selector"] != ALL})
    at = {(r["selector"], r["k"], r["localizer"]): r for r in rows}
    lines = [title] if title else []
    seen = rows[0]["seen"] if rows else "boxes"
    lines.append(f"{summary['targets']} targets, seen: {seen}; RMS [cm] (median, fallbacks: targets with < 2 reports)")
    for loc in localizers:
        lines.append(f"\n{loc}")
        named = [s for s in selectors if s != ALL]
        lines.append((" k  " + "".join(f"{s:<22}" for s in named)).rstrip())
        for k in ks:
            cells = []
            for s in named:
                r = at.get((s, k, loc))
                cells.append(f"{_cell(r):<22}")
            lines.append(f"{k:>2}  " + "".join(cells).rstrip())
        for key, r in at.items():
            if key[0] == ALL and key[2] == loc:
                lines.append(f"all {r['k']} cameras: {_cell(r)}")
    return "\n".join(lines)


def _cell(row: dict | None) -> str:
    if row is None or row["rms"] is None:
        return "-"
    return f"{row['rms']:.1f} ({row['median']:.1f}, {row['fallbacks']})"


COLORS = {"greedy": "tab:blue", "optimal": "black", "closest": "tab:red", "uniform": "tab:green"}
MARKERS = {"greedy": "o", "optimal": "s", "closest": "^", "uniform": "v"}


def plot_png(summary: dict[str, Any], title: str = "") -> bytes:
    """RMS against k per selector (as docs/results-fig9.png), one panel per localizer; `all`
    cameras a dashed line."""
    import matplotlib  # ~0.3 s to import: only when a plot is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    rows = summary["rows"]
    localizers = list(dict.fromkeys(r["localizer"] for r in rows))
    selectors = [s for s in dict.fromkeys(r["selector"] for r in rows) if s != ALL]
    fig, axes = plt.subplots(1, max(len(localizers), 1), figsize=(4.6 * max(len(localizers), 1), 4.2),
                             squeeze=False)
    top = max([r["rms"] for r in rows if r["rms"] is not None] + [1.0])
    for ax, loc in zip(axes[0], localizers):
        for s in selectors:
            pts = sorted((r["k"], r["rms"]) for r in rows if r["selector"] == s and r["localizer"] == loc)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=s, color=COLORS.get(s),
                    marker=MARKERS.get(s, "o"), markersize=5, linewidth=1.5,
                    linestyle="--" if s == "optimal" else "-", zorder=3 if s == "greedy" else 2)
        for r in rows:
            if r["selector"] == ALL and r["localizer"] == loc:
                ax.axhline(r["rms"], color="gray", linestyle="--", linewidth=1, label=f"all {r['k']} cameras")
        ax.set_title(f"{loc} localizer", fontsize=10)
        ax.set_xlabel("number of selected cameras k")
        ax.set_ylabel(f"RMS localization error [{summary['units']}]")
        ax.set_ylim(0, 1.08 * top)
        ks = sorted({r["k"] for r in rows if r["selector"] != ALL})
        if ks:
            ax.set_xticks(ks)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    seen = rows[0]["seen"] if rows else "boxes"
    fig.suptitle(f"{title + ': ' if title else ''}{summary['targets']} targets, seen: {seen} "
                 "(optimal dashed: under greedy where they agree)", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
