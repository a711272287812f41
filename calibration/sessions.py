"""A recorded calibration session -> per-camera measurements, through the lab node's scan-line.

Each camera's video is decoded (recordings.session.iter_frames) and reduced to its centre column
by labnode.scanline.CameraProcessor, the same code a live node runs, so calibration sees the
same detector errors the cluster head will. Only frames with a known target position count.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from calibration.errors import NoGroundTruth
from calibration.measurements import CameraMeasurements
from camnet.errors import UserError, read_user_text
from camnet.fields import number_problem, shown
from camnet.scene import Scene
from labnode.config import load_node_config
from labnode.scanline import CameraProcessor, ScanlineConfig
from recordings.session import iter_frames, read_background


@dataclass(frozen=True)
class TimedPlacement:
    """The target at `position` (scene units) from `t_start` to `t_end` (seconds, session clock)."""

    position: np.ndarray
    t_start: float
    t_end: float


MAX_SESSION_SECONDS = 1e7
"""Times in a placements CSV are session seconds in [0, 1e7] (116 days): a larger one is a Unix time
or a unit mix-up (milliseconds)."""
CSV_COLUMNS = ("x", "y", "t_start", "t_end")


def _csv_row(line: str, n: int, src: str) -> TimedPlacement:
    """One `x,y,t_start,t_end` row; errors name the row and the column."""
    parts = [p.strip() for p in line.replace(";", ",").split(",")]
    if len(parts) != 4:
        raise UserError(f"expected 4 numbers x,y,t_start,t_end, got {len(parts)}: {line!r}", source=src,
                        field=f"line {n}")
    vals = []
    for col, text in zip(CSV_COLUMNS, parts):
        try:
            v: float | str = float(text)
        except ValueError:
            v = text  # refused as "must be a number"
        bounds = {"minimum": 0, "maximum": MAX_SESSION_SECONDS, "unit": "session seconds"} if col.startswith("t_") \
            else {}
        reason = number_problem(v, **bounds)
        if reason:
            raise UserError(f"{reason}, got {shown(text)}", source=src, field=f"line {n}, column {col}")
        vals.append(float(v))
    if vals[3] <= vals[2]:
        raise UserError(f"t_end {vals[3]:g} is not after t_start {vals[2]:g}", source=src, field=f"line {n}")
    return TimedPlacement(np.array(vals[:2]), vals[2], vals[3])


def _is_header(line: str) -> bool:
    """A first line whose first field is not a number ("x,y,t_start,t_end"); "1,2,x,4" is a bad row."""
    try:
        float(line.replace(";", ",").split(",")[0])
    except ValueError:
        return True
    return False


def read_placements_csv(path: str | Path, scene: Scene | None = None) -> tuple[TimedPlacement, ...]:
    """`x,y,t_start,t_end` per line (a header line and # comments allowed): where the target stood
    (scene units; inside the scene's room when `scene` is given) and when (session seconds, in
    [0, MAX_SESSION_SECONDS]), for a session recorded live (its frames need not line up across
    cameras). Errors name the file, the line and the column."""
    path = Path(path)
    src = str(path)
    text = read_user_text(path)
    rows: list[tuple[int, TimedPlacement]] = []
    first = True
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        was_first, first = first, False
        if was_first and _is_header(line):
            continue
        rows.append((n, _csv_row(line, n, src)))
    if not rows:
        raise UserError("no placements (lines x,y,t_start,t_end); calibration needs at least 3", source=src)
    if scene is not None:
        for n, tp in rows:
            if not scene.room.contains(tp.position[None], tolerance=1e-2)[0]:
                raise UserError(f"({tp.position[0]:g}, {tp.position[1]:g}) is outside the room of {scene.source} "
                                f"(units {scene.units})", source=src, field=f"line {n}, columns x,y")
    order = sorted(rows, key=lambda r: r[1].t_start)
    for (n0, a), (n1, b) in zip(order, order[1:]):
        if b.t_start < a.t_end:
            raise UserError(f"overlaps line {n0} in time ({b.t_start:g} < {a.t_end:g} s)", source=src,
                            field=f"line {n1}")
    return tuple(r for _, r in rows)


def frame_truth(session, camera_id: str,
                timed: tuple[TimedPlacement, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, 2) with NaN where unknown, placement group (n,)) for one camera's frames.

    From the session's ground truth (frames common to all cameras), or from timed placements
    matched to this camera's own timestamps.
    """
    rec = session.camera(camera_id)
    n = rec.n_frames
    if timed is not None:
        pos = np.full((n, 2), np.nan)
        groups = -1 - np.arange(n)  # frames outside every placement: their own (unused) group
        for j, tp in enumerate(timed):
            on = (rec.timestamps >= tp.t_start) & (rec.timestamps <= tp.t_end)
            pos[on] = tp.position
            groups[on] = j
        return pos, groups
    gt = session.ground_truth
    m = min(n, gt.n_frames)
    pos = np.full((n, 2), np.nan)
    pos[:m] = gt.positions[:m]
    placement = np.full(n, -1)
    placement[:m] = gt.placement[:m]
    groups = np.where(placement >= 0, placement, len(gt.placements) + np.arange(n))
    return pos, groups


def check_session_against_scene(session, scene: Scene, cameras: list[str] | None, scene_path: str,
                                timed: tuple[TimedPlacement, ...] | None = None) -> list[str]:
    """The camera ids to calibrate; refuses a session that does not fit the scene (one line).

    A session without ground truth and no `timed` placements raises `NoGroundTruth` (the command
    says how to give the placements).
    """
    src = str(session.path)
    if not any(cam.n_frames for cam in session.cameras):
        raise UserError("holds no frame (every camera's n_frames = 0: an empty recording): record the session again",
                        source=src, field="cameras")
    if session.ground_truth is None and timed is None:
        raise NoGroundTruth("has no ground truth (target floor positions)", source=src)
    if session.scene is not None and session.scene.units != scene.units:
        raise UserError(f"inconsistent units: the session's ground truth is in {session.scene.units}, "
                        f"the scene {scene_path} in {scene.units}", source=src)
    ids = list(cameras) if cameras else list(session.camera_ids)
    missing_in_session = [c for c in ids if c not in session.camera_ids]
    if missing_in_session:
        raise UserError(f"camera(s) {', '.join(missing_in_session)} not in the session "
                        f"(it has {', '.join(session.camera_ids)})", source=src)
    not_in_scene = [c for c in ids if c not in scene.camera_ids]
    if not_in_scene:
        raise UserError(f"the session's camera(s) {', '.join(not_in_scene)} are not in the scene {scene_path} "
                        f"(it has {', '.join(scene.camera_ids)}); {len(not_in_scene)} of {len(ids)} do not match",
                        source=src)
    if timed is not None:
        positions = np.array([t.position for t in timed])
        frames = sum(int(np.isfinite(frame_truth(session, c, timed)[0][:, 0]).sum()) for c in ids)
        if frames == 0:
            span = [(float(session.camera(c).timestamps[0]), float(session.camera(c).timestamps[-1]))
                    for c in ids if session.camera(c).n_frames]
            lo, hi = (min(a for a, _ in span), max(b for _, b in span)) if span else (0.0, 0.0)
            raise UserError(f"no frame falls in any of the {len(timed)} placements' time ranges (the videos run "
                            f"{lo:.1f}–{hi:.1f} s); need at least 1", source=src)
    else:
        gt = session.ground_truth
        positions = gt.positions[np.all(np.isfinite(gt.positions), axis=1)]
        if not len(positions):
            raise UserError("the ground truth has no frame with a known target position (need at least 1)",
                            source=src)
    inside = scene.room.contains(positions, tolerance=1e-3)
    if inside.mean() < 0.5:
        raise UserError(f"inconsistent units? {int((~inside).sum())} of {len(positions)} ground-truth positions "
                        f"are outside the room of {scene_path} (units {scene.units})", source=src)
    return ids


def scanline_configs(node_configs: list[str] | None) -> dict:
    """Per-camera scan-line settings from lab-node config files (node.toml), as the nodes use them."""
    out = {}
    for path in node_configs or []:
        for spec in load_node_config(path).cameras:
            out[spec.camera_id] = spec.scanline
    return out


def measure_session(session, scene: Scene, camera_ids: list[str], config=None, progress: bool = True,
                    timed: tuple[TimedPlacement, ...] | None = None) -> dict[str, CameraMeasurements]:
    """Run the scan-line over each camera's frames; keep frames with a known target position.

    `config`: one ScanlineConfig for every camera, or a dict camera id -> ScanlineConfig
    (cameras not in it get the defaults).
    """
    out = {}
    total = sum(session.camera(c).n_frames for c in camera_ids)
    with tqdm(total=total, desc="scan-line", unit="frame", file=sys.stderr,
              disable=None if progress else True, leave=False) as bar:
        for cid in camera_ids:
            rec = session.camera(cid)
            positions, groups = frame_truth(session, cid, timed)
            cfg = config.get(cid) if isinstance(config, dict) else config
            proc = CameraProcessor(cfg or ScanlineConfig(), read_background(session, cid))
            cols = np.full(rec.n_frames, np.nan)
            for i, t, img in iter_frames(session, cid):
                r = proc.process(img, i, t)
                if r.seen and r.center_col is not None:
                    cols[i] = r.center_col
                bar.update(1)
            keep = np.flatnonzero(np.all(np.isfinite(positions), axis=1))
            out[cid] = CameraMeasurements(cid, keep, positions[keep], cols[keep], np.isfinite(cols[keep]),
                                          groups[keep])
    return out


def image_size(session, camera_id: str) -> tuple[int, int]:
    """(width, height) in pixels of one camera's video."""
    rec = session.camera(camera_id)
    return rec.width, rec.height
