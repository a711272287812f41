"""`calibrate noise`: the paper's noise model sigma_v^2 = sigma_o^2 + zeta d^2 per camera (or pooled)
from a recorded calibration session, or from a dataset's boxes and ground truth, into the scene.
Run `calibrate pose` first (a session) or `calibrate dataset` (a dataset).

    calibrate noise SESSION --scene SCENE [--pooled] [--bootstrap 300] [--seed 0] [--clip 5] [--plot PNG]
    calibrate noise DATASET [--scene SCENE] [...]      (default scene: the one dataset.toml names)
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from calibration.commands.common import (SessionInputs, emit_json, print_table, scene_camera, seen_frames,
                                         session_inputs, write_scene, writing, written_line)
from calibration.commands.flags import MAX_BOOTSTRAP, MAX_CLIP, add_session_arguments, id_list
from calibration.dataset_fit import box_residuals
from calibration.plots import plot_noise
from calibration.noise import (DEFAULT_BOOTSTRAP, DEFAULT_CLIP, MIN_NOISE_POINTS, CameraResiduals, NoiseFit,
                               camera_residuals, fit_noise)
from camnet.cli import number
from camnet.errors import UserError
from camnet.scene import Scene, load_scene
from recordings.dataset import DATASET_FILE, load_dataset


@dataclass(frozen=True)
class NoiseReport:
    """What `calibrate noise --json` prints (`cameras`: each fit's `NoiseFit.as_dict` plus `edge`)."""

    command: str
    scene: str
    session: str
    written: bool
    units: str
    wrote_pooled: bool
    bootstrap: int
    seed: int
    cameras: list[dict[str, Any]]
    pooled: dict[str, Any]


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("noise", help="sigma_o and zeta of sigma_v^2 = sigma_o^2 + zeta d^2")
    add_session_arguments(s, scene_required=False)
    s.add_argument("--pooled", action="store_true", help="write the pooled fit to every camera")
    s.add_argument("--bootstrap", type=number(0, MAX_BOOTSTRAP, integer=True), default=DEFAULT_BOOTSTRAP,
                   help=f"bootstrap resamples for the 95%% intervals (default {DEFAULT_BOOTSTRAP})")
    s.add_argument("--seed", type=number(0, 2**63 - 1, integer=True), default=0, help="bootstrap seed (default 0)")
    s.add_argument("--clip", type=number(0, MAX_CLIP, unit="sigma_v"), default=DEFAULT_CLIP,
                   help=f"drop residuals beyond this many sigma_v (default {DEFAULT_CLIP:g}; 0 = keep all)")
    s.set_defaults(func=run)
    return s


def _round(x: float) -> float:
    """Six significant digits, as written to the scene."""
    return float(f"{x:.6g}")


def _residuals(cid: str, inputs: SessionInputs) -> CameraResiduals:
    cam, k, m = scene_camera(inputs.scene, cid), inputs.intrinsics[cid], inputs.measurements[cid]
    vis = seen_frames(m, inputs.session, f"the noise fit needs at least {MIN_NOISE_POINTS}")
    return camera_residuals(cid, vis.points, vis.columns, vis.groups, cam, k, inputs.marker_height)


def _updates(fits: list[NoiseFit], pooled: NoiseFit, ids: list[str], use_pooled: bool, source: str) -> dict:
    """The scene's new sigma_o and zeta per camera; all zero is refused (nothing was fitted)."""
    if use_pooled:
        updates = {cid: {"sigma_o": _round(pooled.sigma_o), "zeta": _round(pooled.zeta)} for cid in ids}
    else:
        updates = {f.label: {"sigma_o": _round(f.sigma_o), "zeta": _round(f.zeta)} for f in fits}
    zero = [cid for cid, u in updates.items() if u["sigma_o"] == 0 and u["zeta"] == 0]
    if zero:
        raise UserError(f"camera(s) {', '.join(zero)}: every residual is 0, nothing to fit (need measurements with "
                        "noise)", source=source)
    return updates


def _print(fits: list[NoiseFit], pooled: NoiseFit, edge: dict[str, int], units: str, use_pooled: bool) -> None:
    u = units
    print_table(["camera", f"σo ({u})", "95% CI", "ζ", "95% CI", "points", "meas", "clipped", "edge",
                 f"d range ({u})", f"bias ({u})"],
                [[f.label, f.sigma_o, f"{f.sigma_o_ci[0]:.3g} – {f.sigma_o_ci[1]:.3g}", f.zeta,
                  f"{f.zeta_ci[0]:.3g} – {f.zeta_ci[1]:.3g}", f.n_points, f.n_measurements, f.n_clipped,
                  edge.get(f.label, sum(edge.values())), f"{f.d_range[0]:.0f} – {f.d_range[1]:.0f}", f.bias]
                 for f in fits + [pooled]])
    wide = [f.label for f in fits if f.sigma_o_ci[0] == 0.0 or f.zeta_ci[0] == 0.0]
    if wide and not use_pooled:
        print(f"note: {len(wide)} of {len(fits)} cameras have too few points to tell sigma_o from zeta (an interval "
              f"reaches 0): more placements near and far, or --pooled ({pooled.n_points} points)")


@dataclass(frozen=True)
class _Inputs:
    """What the fit needs of a session or a dataset: the scene and, per camera, its residuals."""

    scene_path: Path
    scene: Scene
    source: str  # the session or dataset folder
    camera_ids: list[str]
    residuals: Callable[[str], CameraResiduals]


def _session(args) -> _Inputs:
    if args.scene is None:
        raise UserError("required with a session (the scene file to update)", source="--scene")
    inputs = session_inputs(args, "noise")
    return _Inputs(inputs.scene_path, inputs.scene, str(inputs.session.path), inputs.camera_ids,
                   lambda cid: _residuals(cid, inputs))


def _dataset(args) -> _Inputs:
    """A dataset: its boxes' centre columns against its ground truth's, through the scene's cameras."""
    for flag, value in (("--placements", args.placements), ("--marker-height", args.marker_height),
                        ("--node-config", args.node_config)):
        if value is not None:
            raise UserError("is for a recorded session; a dataset has its boxes and ground truth", source=flag)
    d = load_dataset(args.session, with_scene=args.scene is None)
    if args.scene is None and d.scene is None:
        raise UserError("names no scene (dataset.toml: scene); pass --scene", source=str(d.path / "dataset.toml"))
    scene_path = Path(args.scene) if args.scene else d.path / d.scene_file
    scene = load_scene(scene_path) if args.scene else d.scene
    ids = id_list(args.cameras) or list(d.camera_ids)
    for cid in ids:
        d.camera_index(cid)
    cams = {cid: scene_camera(scene, cid) for cid in ids}
    h = scene.target_centre_height
    return _Inputs(scene_path, scene, str(d.path), ids, lambda cid: box_residuals(d, cams[cid], str(scene_path), h))


def run(args) -> int:
    inputs = _dataset(args) if (Path(args.session) / DATASET_FILE).is_file() else _session(args)
    source = inputs.source
    residuals, fits = [], []
    for cid in inputs.camera_ids:  # camera by camera: the first camera that cannot be fitted is the one reported
        cr = inputs.residuals(cid)
        residuals.append(cr)
        fits.append(fit_noise(cid, cr.residuals, cr.distances, cr.groups, bootstrap=args.bootstrap, seed=args.seed,
                              source=source, clip=args.clip))
    edge = {cr.camera_id: cr.n_edge for cr in residuals}
    pooled = fit_noise("pooled", np.concatenate([cr.residuals for cr in residuals]),
                       np.concatenate([cr.distances for cr in residuals]),
                       np.concatenate([np.array([f"{cr.camera_id}/{g}" for g in cr.groups]) for cr in residuals]),
                       bootstrap=args.bootstrap, seed=args.seed, source=source, clip=args.clip)
    updates = _updates(fits, pooled, inputs.camera_ids, args.pooled, source)
    if args.plot:
        data = {cr.camera_id: (cr.residuals, cr.distances) for cr in residuals}
        writing(args.plot, lambda: plot_noise(fits + [pooled], data, args.plot, inputs.scene.units, args.clip))
    written = write_scene(inputs.scene_path, updates, args.dry_run)
    if args.json:
        emit_json(NoiseReport("noise", str(inputs.scene_path), source, written, inputs.scene.units, bool(args.pooled),
                              args.bootstrap, args.seed, [dict(f.as_dict(), edge=edge[f.label]) for f in fits],
                              pooled.as_dict()))
        return 0
    _print(fits, pooled, edge, inputs.scene.units, args.pooled)
    print(written_line(written, inputs.scene_path, " (pooled values for every camera)" if args.pooled else ""))
    return 0
