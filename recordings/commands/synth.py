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

from camnet.cli import OneLineParser, check_range, number
from camnet.errors import UserError
from camnet.images import budget_reason
from camnet.scene import load_scene
from recordings.session.model import MAX_FPS, MAX_FRAMES, MAX_MARKER_M
from recordings.synth import (METRES, RenderOptions, grid_points, placement_plan, prior_placements, read_points,
                              render_session, trajectory_plan, walkers_plan)

DESCRIPTION = "Deterministic synthetic sessions: a ray-cast room seen by the scene's pinhole cameras."


MAX_PLACEMENTS = 100_000
MAX_PEOPLE = 100  # people walking in one room
MAX_GRID_SIDE = 1000


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w < 16 or h < 16:
            raise ValueError
    except ValueError:
        raise UserError(f"expected WIDTHxHEIGHT (at least 16x16), got {text!r}", source="--size") from None
    reason = budget_reason(w, h)
    if reason:
        raise UserError(reason, source="--size")
    return w, h


def _pair(text: str, flag: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
        if a < 0 or b < 0 or not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError
    except ValueError:
        raise UserError(f"expected two finite numbers >= 0 like 1.0,0.0012, got {text!r}", source=flag) from None
    if b > 1:
        raise UserError(f"zeta must be <= 1 (a noise as large as the distance), got {b:g}", source=flag)
    return a, b


def build_parser() -> argparse.ArgumentParser:
    """The flags; every number is checked for type, finiteness and range (camnet.cli)."""
    p = OneLineParser(prog="python -m recordings.synth", description=DESCRIPTION)
    p.add_argument("scene", help="scene file the session is rendered from")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--placements", type=number(1, MAX_PLACEMENTS, integer=True), metavar="N",
                      help="N placements drawn from the scene's target prior")
    what.add_argument("--grid", metavar="NXxNY", help="calibration: the target at a grid of floor points")
    what.add_argument("--points", metavar="CSV", help="calibration: the target at these floor points (x,y per line)")
    what.add_argument("--trajectory", metavar="CSV", help="tracking: the target moves along t,x,y (s, scene units)")
    what.add_argument("--walkers", type=number(1, MAX_PEOPLE + 1, integer=True), metavar="N",
                      help="several people: N walkers with their own paths for --seconds, the last wearing the "
                           "target colour round its waist (the target), the others the session's people")
    p.add_argument("--seconds", type=number(above=0, maximum=3600, unit="s"), default=10.0,
                   help="with --walkers: the session's length (default 10)")
    p.add_argument("--out", required=True, help="new session folder")
    p.add_argument("--seed", type=number(0, 2**63 - 1, integer=True), default=0)
    p.add_argument("--people", type=number(0, MAX_PEOPLE, integer=True), default=0,
                   help="people walking through the room (real occluders)")
    p.add_argument("--size", default="320x240", help="image size when the scene has no intrinsics")
    p.add_argument("--fps", type=number(above=0, maximum=MAX_FPS, unit="frames/s"), default=15.0)
    p.add_argument("--quality", type=number(1, 100, integer=True), default=50,
                   help="JPEG quality of the MJPG videos (1-100)")
    p.add_argument("--frames-per-placement", type=number(1, 10_000, integer=True), default=3)
    p.add_argument("--background-frames", type=number(0, 100_000, integer=True), default=10,
                   help="empty-room frames at the start")
    p.add_argument("--repeat", type=number(1, 1000, integer=True), default=1,
                   help="calibration: visit the points this many times")
    p.add_argument("--margin", type=number(0, unit="scene units"), default=None,
                   help="keep placements this far from walls (scene units)")
    p.add_argument("--noise", default="0,0", metavar="SIGMA_O,ZETA",
                   help="inject the paper's measurement noise (scene units, dimensionless)")
    p.add_argument("--marker-diameter", type=number(above=0, unit="scene units"), default=None,
                   help="scene units (default 6 in)")
    p.add_argument("--marker-height", type=number(above=0, unit="scene units"), default=None,
                   help="scene units (default 40 in)")
    p.add_argument("--no-static-occluders", action="store_true",
                   help="leave the scene's static occluders out of the pixels (virtual occluders)")
    p.add_argument("--record-scene", metavar="SCENE.toml",
                   help="write this (nominal) scene into the session and the rendered one as truth.toml")
    return p


def _check_lengths(args, scene, m: float) -> None:
    """Lengths a room can hold (`m`: scene units per metre): the marker within MAX_MARKER_M, the
    margin below half the room's smaller side (else no point can be placed and the draw never ends)."""
    top = MAX_MARKER_M * m
    for flag, v in (("--marker-diameter", args.marker_diameter), ("--marker-height", args.marker_height)):
        if v is not None:
            check_range(v, flag, maximum=top, unit=scene.units)
    if args.margin is not None:
        half = float(np.ptp(scene.room.boundary, axis=0).min()) / 2
        if args.margin >= half:
            raise UserError(f"{args.margin:g} {scene.units} leaves no floor in a room {2 * half:g} {scene.units} "
                            "across", source="--margin")
    sigma_o = _pair(args.noise, "--noise")[0]
    check_range(sigma_o, "--noise", maximum=top, unit=f"sigma_o, {scene.units}")


def _check_frames(n: int, fps: float) -> None:
    """A session no camera could record is refused before its schedule is built (MAX_FRAMES per camera)."""
    if n > MAX_FRAMES:
        raise UserError(f"the placements, --repeat and --background-frames ask for {n} frames per camera "
                        f"({n / fps / 3600:.1f} h at {fps:g} fps), more than a session holds ({MAX_FRAMES})",
                        source="--frames-per-placement")


def _render_options(args, m: float) -> RenderOptions:
    """The flags as RenderOptions (`m`: scene units per metre; marker flags are in scene units)."""
    sig, zeta = _pair(args.noise, "--noise")
    opts = RenderOptions(size=_size(args.size), fps=args.fps, quality=args.quality, noise_sigma_o=sig,
                         noise_zeta=zeta, render_static_occluders=not args.no_static_occluders,
                         marked_walker=args.walkers is not None)
    if args.marker_diameter is not None:
        opts = replace(opts, marker_diameter=args.marker_diameter / m)
    if args.marker_height is not None:
        opts = replace(opts, marker_height=args.marker_height / m)
    return opts


def _trajectory(args, scene):
    txy = read_points(args.trajectory, 3)
    if (np.diff(txy[:, 0]) <= 0).any():
        i = int(np.argmax(np.diff(txy[:, 0]) <= 0)) + 1
        raise UserError(f"row {i + 1}: time {txy[i, 0]:g} s is not after the previous: times must increase",
                        source=args.trajectory)
    inside = scene.room.contains(txy[:, 1:], tolerance=1e-2)
    if not inside.all():
        i = int(np.argmax(~inside))
        raise UserError(f"row {i + 1}: point {txy[i, 1:].tolist()} is outside the room ({scene.units})",
                        source=args.trajectory)
    n = (txy[-1, 0] - txy[0, 0]) * args.fps
    if n > MAX_FRAMES:
        raise UserError(f"spans {txy[-1, 0] - txy[0, 0]:g} s: {n:.3g} frames at {args.fps:g} fps, more than a "
                        f"session holds ({MAX_FRAMES})", source=args.trajectory)
    plan = trajectory_plan(txy[:, 0], txy[:, 1:], args.fps)
    return replace(plan, frame_placement=np.concatenate([np.full(args.background_frames, -1), plan.frame_placement]),
                   positions=np.vstack([np.full((args.background_frames, 2), np.nan), plan.positions]))


def _calibration_points(args, scene, margin: float):
    if args.grid:
        try:
            nx, ny = (int(v) for v in args.grid.lower().split("x"))
            if not (1 <= nx <= MAX_GRID_SIDE and 1 <= ny <= MAX_GRID_SIDE):
                raise ValueError
        except ValueError:
            raise UserError(f"expected NXxNY like 6x5 (1 to {MAX_GRID_SIDE} each), got {args.grid!r}",
                            source="--grid") from None
        pts = grid_points(scene, nx, ny, margin)
    else:
        pts = read_points(args.points, 2)
    if not len(pts):
        raise UserError(f"no grid point is {margin:g} {scene.units} from the walls", source="--grid")
    inside = scene.room.contains(pts)
    if not inside.all():
        i = int(np.argmax(~inside))
        raise UserError(f"row {i + 1}: point {pts[i].tolist()} is outside the room ({scene.units})",
                        source=args.points or "--grid")
    _check_frames(args.background_frames + len(pts) * args.repeat * args.frames_per_placement, args.fps)
    pts = np.vstack([pts if r % 2 == 0 else pts[::-1] for r in range(args.repeat)])
    return placement_plan(pts, args.frames_per_placement, args.background_frames, kind="calibration")


def _schedule(args, scene, m: float):
    """The FrameSchedule the flags ask for."""
    margin = args.margin if args.margin is not None else 0.3 * m
    rng = np.random.default_rng((args.seed, 8))
    if args.placements is not None:
        _check_frames(args.background_frames + args.placements * args.frames_per_placement, args.fps)
        return placement_plan(prior_placements(scene, args.placements, rng, margin), args.frames_per_placement,
                              args.background_frames)
    if args.trajectory:
        return _trajectory(args, scene)
    if args.walkers is not None:
        n = int(round(args.seconds * args.fps))
        _check_frames(n, args.fps)
        return walkers_plan(scene, args.walkers, max(n, 1), args.seed, _render_options(args, m))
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
    _check_lengths(args, scene, m)
    opts = _render_options(args, m)
    plan = _schedule(args, scene, m)
    recorded = load_scene(args.record_scene) if args.record_scene else None
    if recorded is not None and set(recorded.camera_ids) != set(scene.camera_ids):
        raise UserError("must have the same camera ids as the rendered scene", source=args.record_scene)
    if args.walkers is not None and args.people:
        raise UserError("with --walkers every person is a walker: leave --people out", source="--people")
    people = args.walkers - 1 if args.walkers is not None else args.people
    s = render_session(args.out, scene, plan, seed=args.seed, people=people, opts=opts,
                       recorded_scene=recorded, meta={"recipe": _recipe(argv)})
    print(f"wrote {s.path}: {len(s.cameras)} cameras x {s.n_frames} frames ({s.kind})")
    return 0
