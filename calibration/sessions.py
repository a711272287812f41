"""A recorded calibration session -> per-camera measurements, through the lab node's scan-line.

Each camera's video is decoded (recordings.session.iter_frames) and reduced to its centre column
by labnode.scanline.CameraProcessor, the same code a live node runs, so calibration sees the
same detector errors the cluster head will. Only frames with a known target position count.
"""

from __future__ import annotations

import sys

import numpy as np

from calibration.measurements import CameraMeasurements
from clusterhead.errors import UserError
from clusterhead.scene import Scene


def check_session_against_scene(session, scene: Scene, cameras: list[str] | None, scene_path: str,
                                need: str) -> list[str]:
    """The camera ids to calibrate; refuses a session that does not fit the scene (one line)."""
    src = str(session.path)
    if session.ground_truth is None:
        raise UserError(f"has no ground truth (target floor positions); `calibrate {need}` needs a calibration "
                        "session with the target at known points", source=src)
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
    gt = session.ground_truth
    known = np.all(np.isfinite(gt.positions), axis=1)
    if not known.any():
        raise UserError("the ground truth has no frame with a known target position (need at least 1)", source=src)
    inside = scene.room.contains(gt.positions[known], tolerance=1e-3)
    if inside.mean() < 0.5:
        raise UserError(f"inconsistent units? {int((~inside).sum())} of {int(known.sum())} ground-truth positions "
                        f"are outside the room of {scene_path} (units {scene.units})", source=src)
    return ids


def scanline_configs(node_configs: list[str] | None) -> dict:
    """Per-camera scan-line settings from lab-node config files (node.toml), as the nodes use them."""
    from labnode.node import load_node_config

    out = {}
    for path in node_configs or []:
        for spec in load_node_config(path).cameras:
            out[spec.camera_id] = spec.scanline
    return out


def measure_session(session, scene: Scene, camera_ids: list[str], config=None,
                    progress: bool = True) -> dict[str, CameraMeasurements]:
    """Run the scan-line over each camera's frames; keep frames with a known target position.

    `config`: one ScanlineConfig for every camera, or a dict camera id -> ScanlineConfig
    (cameras not in it get the defaults).
    """
    from tqdm import tqdm

    from labnode.scanline import CameraProcessor, ScanlineConfig
    from recordings.session import iter_frames, read_background

    gt = session.ground_truth
    positions = gt.positions
    known = np.all(np.isfinite(positions), axis=1)
    groups = np.where(gt.placement >= 0, gt.placement, len(gt.placements) + np.arange(len(gt.placement)))
    out = {}
    total = sum(session.camera(c).n_frames for c in camera_ids)
    with tqdm(total=total, desc="scan-line", unit="frame", file=sys.stderr,
              disable=None if progress else True, leave=False) as bar:
        for cid in camera_ids:
            rec = session.camera(cid)
            cfg = config.get(cid) if isinstance(config, dict) else config
            proc = CameraProcessor(cfg or ScanlineConfig(), read_background(session, cid))
            cols = np.full(rec.n_frames, np.nan)
            for i, t, img in iter_frames(session, cid):
                r = proc.process(img, i, t)
                if r.seen and r.center_col is not None:
                    cols[i] = r.center_col
                bar.update(1)
            n = min(rec.n_frames, len(known))
            keep = np.flatnonzero(known[:n])
            out[cid] = CameraMeasurements(cid, keep, positions[keep], cols[keep], np.isfinite(cols[keep]),
                                          groups[keep])
    return out


def image_size(session, camera_id: str) -> tuple[int, int]:
    rec = session.camera(camera_id)
    return rec.width, rec.height
