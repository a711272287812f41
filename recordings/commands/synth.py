"""``python -m recordings.synth SCENE.toml (--placements N | --grid NXxNY | --points CSV | --trajectory CSV)
--out DIR``: render a synthetic session (docs/recordings.md). Flags become a `FrameSchedule` and
`RenderOptions`; the rendering is recordings.synth.render_session."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from typing import Sequence

import numpy as np

from camnet.errors import UserError
from camnet.scene import load_scene
from recordings.synth import (METRES, RenderOptions, grid_points, placement_plan, prior_placements, read_points,
                              render_session, trajectory_plan)

DESCRIPTION = "Deterministic synthetic sessions: a ray-cast room seen by the scene's pinhole cameras."


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w < 16 or h < 16:
            raise ValueError
        return w, h
    except ValueError:
        raise UserError(f"expected WIDTHxHEIGHT (at least 16x16), got {text!r}", source="--size") from None


def _pair(text: str, flag: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
        if a < 0 or b < 0 or not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError
        return a, b
    except ValueError:
        raise UserError(f"expected two numbers >= 0 like 1.0,0.0012, got {text!r}", source=flag) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m recordings.synth", description=DESCRIPTION)
    p.add_argument("scene", help="scene file the session is rendered from")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--placements", type=int, metavar="N", help="N placements drawn from the scene's target prior")
    what.add_argument("--grid", metavar="NXxNY", help="calibration: the target at a grid of floor points")
    what.add_argument("--points", metavar="CSV", help="calibration: the target at these floor points (x,y per line)")
    what.add_argument("--trajectory", metavar="CSV", help="tracking: the target moves along t,x,y (s, scene units)")
    p.add_argument("--out", required=True, help="new session folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--people", type=int, default=0, help="people walking through the room (real occluders)")
    p.add_argument("--size", default="320x240", help="image size when the scene has no intrinsics")
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--quality", type=int, default=50, help="JPEG quality of the MJPG videos (1-100)")
    p.add_argument("--frames-per-placement", type=int, default=3)
    p.add_argument("--background-frames", type=int, default=10, help="empty-room frames at the start")
    p.add_argument("--repeat", type=int, default=1, help="calibration: visit the points this many times")
    p.add_argument("--margin", type=float, default=None, help="keep placements this far from walls (scene units)")
    p.add_argument("--noise", default="0,0", metavar="SIGMA_O,ZETA",
                   help="inject the paper's measurement noise (scene units, dimensionless)")
    p.add_argument("--marker-diameter", type=float, default=None, help="scene units (default 6 in)")
    p.add_argument("--marker-height", type=float, default=None, help="scene units (default 40 in)")
    p.add_argument("--no-static-occluders", action="store_true",
                   help="leave the scene's static occluders out of the pixels (virtual occluders)")
    p.add_argument("--record-scene", metavar="SCENE.toml",
                   help="write this (nominal) scene into the session and the rendered one as truth.toml")
    return p


def _check_counts(args) -> None:
    for flag, v, lo in (("--fps", args.fps, 1e-9), ("--frames-per-placement", args.frames_per_placement, 1),
                        ("--background-frames", args.background_frames, 0), ("--repeat", args.repeat, 1),
                        ("--people", args.people, 0)):
        if not v >= lo:
            raise UserError(f"must be >= {lo:g}, got {v}", source=flag)
    if not 1 <= args.quality <= 100:
        raise UserError(f"must be in 1..100, got {args.quality}", source="--quality")


def _render_options(args, m: float) -> RenderOptions:
    """The flags as RenderOptions (`m`: scene units per metre; marker flags are in scene units)."""
    sig, zeta = _pair(args.noise, "--noise")
    _check_counts(args)
    opts = RenderOptions(size=_size(args.size), fps=args.fps, quality=args.quality, noise_sigma_o=sig,
                         noise_zeta=zeta, render_static_occluders=not args.no_static_occluders)
    if args.marker_diameter is not None:
        opts = replace(opts, marker_diameter=args.marker_diameter / m)
    if args.marker_height is not None:
        opts = replace(opts, marker_height=args.marker_height / m)
    return opts


def _trajectory(args):
    txy = read_points(args.trajectory, 3)
    if (np.diff(txy[:, 0]) <= 0).any():
        raise UserError("times must increase", source=args.trajectory)
    plan = trajectory_plan(txy[:, 0], txy[:, 1:], args.fps)
    return replace(plan, frame_placement=np.concatenate([np.full(args.background_frames, -1), plan.frame_placement]),
                   positions=np.vstack([np.full((args.background_frames, 2), np.nan), plan.positions]))


def _calibration_points(args, scene, margin: float):
    if args.grid:
        try:
            nx, ny = (int(v) for v in args.grid.lower().split("x"))
            if nx < 1 or ny < 1:
                raise ValueError
        except ValueError:
            raise UserError(f"expected NXxNY like 6x5, got {args.grid!r}", source="--grid") from None
        pts = grid_points(scene, nx, ny, margin)
    else:
        pts = read_points(args.points, 2)
    inside = scene.room.contains(pts)
    if not inside.all():
        raise UserError(f"point {pts[~inside][0].tolist()} is outside the room", source=args.points or "--grid")
    pts = np.vstack([pts if r % 2 == 0 else pts[::-1] for r in range(args.repeat)])
    return placement_plan(pts, args.frames_per_placement, args.background_frames, kind="calibration")


def _schedule(args, scene, m: float):
    """The FrameSchedule the flags ask for."""
    margin = args.margin if args.margin is not None else 0.3 * m
    rng = np.random.default_rng((args.seed, 8))
    if args.placements is not None:
        if args.placements < 1:
            raise UserError(f"must be >= 1, got {args.placements}", source="--placements")
        return placement_plan(prior_placements(scene, args.placements, rng, margin), args.frames_per_placement,
                              args.background_frames)
    if args.trajectory:
        return _trajectory(args)
    return _calibration_points(args, scene, margin)


def _recipe(argv: Sequence[str] | None) -> str:
    """The command, without where it was written, so copies stay identical."""
    argv = list(argv if argv is not None else sys.argv[1:])
    if "--out" in argv:
        i = argv.index("--out")
        del argv[i:i + 2]
    return "python -m recordings.synth " + " ".join(a for a in argv if not a.startswith("--out="))


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scene = load_scene(args.scene)
    m = METRES[scene.units]
    opts = _render_options(args, m)
    plan = _schedule(args, scene, m)
    recorded = load_scene(args.record_scene) if args.record_scene else None
    if recorded is not None and set(recorded.camera_ids) != set(scene.camera_ids):
        raise UserError("must have the same camera ids as the rendered scene", source=args.record_scene)
    s = render_session(args.out, scene, plan, seed=args.seed, people=args.people, opts=opts,
                       recorded_scene=recorded, meta={"recipe": _recipe(argv)})
    print(f"wrote {s.path}: {len(s.cameras)} cameras x {s.n_frames} frames ({s.kind})")
    return 0
