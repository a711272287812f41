"""`clusterhead simulate`: the paper's simulation study (section 3.1, Fig. 6) and its experiment
set-up (section 3.2, Fig. 9, simulated) as one command (docs/results.md).

The flags become a `SimulationConfig` (`clusterhead.core.simulation`); the scenes run on worker
processes (`clusterhead.offline.simulate`); the table, JSON and plot come from `clusterhead.offline.simulate_report`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from camnet.errors import UserError
from camnet.fields import check_number
from camnet.files import atomic_write_bytes, atomic_write_text
from camnet.presets import PRESETS, preset_scene
from camnet.scene import SELECTION_METHODS, load_scene
from clusterhead.commands.flags import add_metric_arguments, check_quadrature_points, parse_ks, parse_methods
from clusterhead.core.metric import MetricConfig
from clusterhead.core.quadrature import DEFAULT_POINTS
from clusterhead.core.simulation import PRESET_DEFAULTS, SCENE_FILE_DROPS, SimulationConfig
from clusterhead.offline.simulate import run_simulation
from clusterhead.offline.simulate_report import format_report, plot_png, summary_json


def _positive(value: int | None, flag: str) -> None:
    if value is not None:
        check_number(value, flag, integer=True, minimum=1)


def _output_path(path: str | None, flag: str, suffixes: tuple[str, ...]) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise UserError(f"{path}: expected a file name ending in {' or '.join(suffixes)}", source=flag)
    if p.exists() and p.is_dir():
        raise UserError(f"{path} is a directory", source=flag)
    return p


def config_from_args(args: argparse.Namespace) -> SimulationConfig:
    """Validate the flags (UserError: one line, exit 2) and build the configuration."""
    for flag in ("scenes", "drops", "workers"):
        _positive(getattr(args, flag), f"--{flag}")
    check_quadrature_points(args.quadrature_points)
    if args.scene is not None:
        scene = load_scene(args.scene)
        if args.scenes not in (None, 1):
            raise UserError("a scene file is one scene (its own priors); --scenes is for the presets",
                            source="--scenes")
        n = len(scene.cameras)
        ks = parse_ks(args.k, n, flag="--k") if args.k else tuple(range(min(2, n), min(7, n) + 1))
        model = args.occlusion_model or scene.selection.occlusion_model
        points = args.quadrature_points or scene.selection.quadrature_points or DEFAULT_POINTS
        return SimulationConfig(None, scene, 1, args.drops or SCENE_FILE_DROPS, ks, parse_methods(args.methods),
                                args.seed,
                                MetricConfig(model, points))
    scenes, drops, default_ks = PRESET_DEFAULTS[args.preset]
    n = len(preset_scene(args.preset, np.random.default_rng(0)).cameras)
    ks = parse_ks(args.k, n, flag="--k") if args.k else default_ks
    config = MetricConfig(args.occlusion_model or "exact", args.quadrature_points or DEFAULT_POINTS)
    return SimulationConfig(args.preset, None, args.scenes or scenes, args.drops or drops, ks,
                            parse_methods(args.methods), args.seed, config)


def run(args: argparse.Namespace) -> int:
    json_path = _output_path(args.json, "--json", (".json",))
    plot_path = _output_path(args.plot, "--plot", (".png",))
    config = config_from_args(args)
    bar = tqdm(total=config.scenes, desc=f"simulate {config.label}", unit="scene", file=sys.stderr,
               disable=None if not args.quiet else True, leave=False)
    try:
        result = run_simulation(config, args.workers, bar.update)
    finally:
        bar.close()
    summary = summary_json(result)
    if not args.quiet:
        print(format_report(summary))
    if json_path:
        atomic_write_text(json_path, json.dumps(summary, indent=1) + "\n")
    if plot_path:
        atomic_write_bytes(plot_path, plot_png(summary))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate", help="reproduce the paper's simulation study (Fig. 6) or experiment set-up (Fig. 9)",
        description="Monte-Carlo comparison of the selection methods: RMS localization error vs k, "
                    "measured with true geometric occlusions and predicted by the metric.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", choices=PRESETS, help="paper-fig6 (section 3.1) or paper-fig9 (section 3.2 set-up)")
    src.add_argument("--scene", metavar="SCENE.toml", help="your own room: one scene, priors from the file")
    p.add_argument("--scenes", type=int, default=None,
                   help="random scenes (fig6: 20, fig9: 100; a scene file is one scene)")
    p.add_argument("--drops", type=int, default=None,
                   help="target/occluder drops per scene (fig6: 5000, fig9: 1000, scene file: 5000)")
    p.add_argument("--k", default=None, metavar="K",
                   help="subset sizes: 3-9, 2,4,6 or a mix (fig6: 3-9, fig9 and scene files: 2-7)")
    p.add_argument("--methods", default=",".join(SELECTION_METHODS),
                   help=f"comma-separated (default {','.join(SELECTION_METHODS)})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0); same seed, same numbers")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    add_metric_arguments(p)
    p.add_argument("--json", metavar="OUT.json", default=None, help="write the results as JSON")
    p.add_argument("--plot", metavar="OUT.png", default=None, help="write a plot like the paper's Fig. 6")
    p.add_argument("--quiet", action="store_true", help="no table and no progress bar")
    p.set_defaults(func=run)  # flag errors are one line: the dispatcher's parser is camnet.cli.OneLineParser
    return p
