"""`clusterhead score DATASET`: the head's selectors and localizers scored on an annotated dataset,
one target at a time (the protocol: `clusterhead.core.scoring`; docs/results.md, "WILDTRACK").

Lengths on the command line and in the output are centimetres, whatever the scene's units.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from camnet.cli import number, signals_interrupt
from camnet.errors import UserError
from camnet.files import atomic_write_bytes
from camnet.scene import METRES_PER_UNIT
from clusterhead.commands.flags import add_metric_arguments, check_quadrature_points, parse_ks
from clusterhead.core.fusion import LOCALIZERS
from clusterhead.core.metric import MetricConfig
from clusterhead.core.quadrature import DEFAULT_POINTS
from clusterhead.core.scoring import SEEN_MODES, SELECTORS, Protocol, ScoreInputError
from clusterhead.offline.score import format_table, frame_people, load_inputs, plot_png, run_score, summary_json

DEFAULT_KS = (2, 3, 4)


def parse_names(text: str, allowed: tuple[str, ...], flag: str) -> tuple[str, ...]:
    """'a,b' -> the names in the order given, without repeats, each one of `allowed`."""
    out: list[str] = []
    for name in (p.strip() for p in str(text).split(",")):
        if not name:
            continue
        if name not in allowed:
            raise UserError(f"unknown name {name!r} (expected some of {', '.join(allowed)})", source=flag)
        if name not in out:
            out.append(name)
    if not out:
        raise UserError(f"give at least one of {', '.join(allowed)}", source=flag)
    return tuple(out)


def protocol_from_args(args: argparse.Namespace, scene) -> Protocol:
    """The flags as a `Protocol` in the scene's units (UserError: one line naming the flag)."""
    to_scene = 0.01 / METRES_PER_UNIT[scene.units]  # cm -> scene units
    check_quadrature_points(args.quadrature_points)
    n = len(scene.cameras)
    ks = parse_ks(args.k, n, flag="-k") if args.k else tuple(k for k in DEFAULT_KS if k <= n) or (n,)
    model = args.occlusion_model or scene.selection.occlusion_model
    points = args.quadrature_points or scene.selection.quadrature_points or DEFAULT_POINTS
    return Protocol(args.prior_sd * to_scene, args.occluder_sd * to_scene, args.occluder_diameter * to_scene,
                    parse_names(args.selectors, SELECTORS, "--selectors"), ks,
                    parse_names(args.localizers, LOCALIZERS, "--localizers"), args.seen, args.seed,
                    MetricConfig(model, points), target_height(scene))


def target_height(scene) -> float | None:
    """The height of the box centres the cameras report: the scene's `[target] height`, else the
    cameras' mean height (`Scene.target_centre_height`, as the head takes it)."""
    return scene.target_centre_height


def _plot_path(path: str | None) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise UserError(f"{path}: expected a file name ending in .png", source="--plot")
    if p.is_dir():
        raise UserError(f"{path} is a directory", source="--plot")
    return p


def run(args: argparse.Namespace) -> int:
    with signals_interrupt():  # SIGTERM and SIGINT (even inherited ignored): the workers stopped, exit 130
        return _run(args)


def _run(args: argparse.Namespace) -> int:

    plot_path = _plot_path(args.plot)
    dataset, scene = load_inputs(args.dataset, args.scene)
    protocol = protocol_from_args(args, scene)
    frames = frame_people(dataset, scene)
    if args.frames is not None:
        frames = frames[:args.frames]
    title = f"{Path(args.dataset).name}: {len(frames)} frames, seed {args.seed}"
    bar = tqdm(total=len(frames), desc="score", unit="frame", file=sys.stderr,
               disable=True if args.quiet else None, leave=False)
    try:
        result = run_score(scene, frames, protocol, args.workers, bar.update)
    except ScoreInputError as exc:
        raise UserError(str(exc), source=args.dataset) from None
    finally:
        bar.close()
    summary = summary_json(result)
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print(format_table(summary, title))
        print(f"({result.elapsed_s:.1f} s on {result.workers} worker{'s' if result.workers != 1 else ''})")
    if plot_path:
        atomic_write_bytes(plot_path, plot_png(summary, title))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "score", help="score the selectors and localizers on an annotated dataset (e.g. WILDTRACK)",
        description="Each annotated person of each frame is the target in turn, the others its moving "
                    "occluders; every selector picks k cameras, the picked cameras report their box "
                    "centres, each localizer estimates the position. Lengths in cm.")
    p.add_argument("dataset", metavar="DATASET", help="a dataset folder (calibrate dataset writes one)")
    p.add_argument("--scene", default=None, metavar="SCENE.toml", help="the scene (default DATASET/scene.toml)")
    p.add_argument("--prior-sd", type=number(above=0, unit="cm"), default=50.0,
                   help="the target prior N(truth + e, s²I), e ~ N(0, s²I): s in cm (default 50)")
    p.add_argument("--seed", type=number(minimum=0, integer=True), default=0,
                   help="random seed of the priors' offsets (default 0)")
    p.add_argument("--occluder-sd", type=number(above=0, unit="cm"), default=30.0,
                   help="every other person is a moving occluder N(truth, sd²I): sd in cm (default 30)")
    p.add_argument("--occluder-diameter", type=number(minimum=0, unit="cm"), default=50.0,
                   help="the moving occluders' diameter, cm (default 50)")
    p.add_argument("--selectors", default=",".join(SELECTORS),
                   help=f"comma-separated, of {','.join(SELECTORS)} (default all of them; 'all': every camera)")
    p.add_argument("-k", "--k", default=None, metavar="K",
                   help="subset sizes: 2,3,4 or 2-4 (default 2,3,4, those the scene has cameras for)")
    p.add_argument("--seen", choices=SEEN_MODES, default="boxes",
                   help="who reports: a camera with the person's box (boxes, default); geometric: and no other "
                        "person's disc crosses its floor sight line")
    p.add_argument("--localizers", default=",".join(LOCALIZERS),
                   help=f"comma-separated, of {','.join(LOCALIZERS)} (default all three)")
    p.add_argument("--frames", type=number(minimum=1, integer=True), default=None,
                   help="score only the first N annotated frames")
    p.add_argument("--workers", type=number(minimum=1, integer=True), default=None,
                   help="processes (default: all cores)")
    add_metric_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--plot", metavar="OUT.png", default=None, help="write RMS against k per selector as a PNG")
    p.add_argument("--quiet", action="store_true", help="no table and no progress bar")
    p.set_defaults(func=run)
    return p
