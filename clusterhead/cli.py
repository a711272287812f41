"""`clusterhead` command line: select / evaluate here; run, replay and simulate register
themselves from their own modules (`register(subparsers)`)."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time

from camnet.errors import UserError, run_cli

SUBCOMMAND_MODULES = ("clusterhead.simulate", "clusterhead.service", "clusterhead.replay")


def _metric_for(scene, model: str | None, points: int | None):
    from clusterhead.core.geometry import RoomModel
    from clusterhead.core.metric import MetricConfig, prepare_metric
    from clusterhead.core.quadrature import DEFAULT_POINTS

    sel = scene.selection
    config = MetricConfig(model or sel.occlusion_model, points or sel.quadrature_points or DEFAULT_POINTS)
    room = RoomModel.from_scene(scene)
    return room, config, lambda: prepare_metric(room, scene.target, scene.moving_occluders.priors,
                                                scene.moving_occluders.diameter, config)


def _add_metric_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--occlusion-model", choices=("exact", "paper"), default=None,
                   help="moving-occluder model (default: the scene's [selection], else exact)")
    p.add_argument("--quadrature-points", type=int, default=None, help="quadrature size (default: converged)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")


def cmd_select(args) -> int:
    from camnet.scene import check_k, load_scene
    from clusterhead.core.selection import select

    scene = load_scene(args.scene)
    k = args.k if args.k is not None else scene.selection.k
    if k is None:
        raise UserError("missing: give -k K or [selection] k in the scene", source="-k")
    check_k(scene, k)
    method = args.method or scene.selection.method
    check_quadrature_points(args.quadrature_points)
    room, _, build = _metric_for(scene, args.occlusion_model, args.quadrature_points)
    t0 = time.perf_counter()
    result = select(method, build(), k)
    elapsed_ms = (time.perf_counter() - t0) * 1e3
    ids = result.camera_ids(room)
    if args.json:
        print(json.dumps({"method": method, "k": k, "cameras": ids, "mse": result.mse, "elapsed_ms": elapsed_ms}))
    else:
        print(f"{method} selection of {k} of {room.n} cameras in {scene.source}")
        print(f"  cameras   {', '.join(ids)}")
        print(f"  MSE       {result.mse:.4g} {scene.units}^2   (RMS {math.sqrt(result.mse):.4g} {scene.units})")
        print(f"  prior     {float(scene.target.cov.trace()):.4g} {scene.units}^2")
        print(f"  elapsed   {elapsed_ms:.2f} ms")
    return 0


def cmd_evaluate(args) -> int:
    from camnet.scene import load_scene

    scene = load_scene(args.scene)
    ids = [c.strip() for c in args.cameras.split(",") if c.strip()]
    if not ids:
        raise UserError("give at least one camera id", source="--cameras")
    if len(set(ids)) != len(ids):
        raise UserError(f"a camera is listed twice: {args.cameras}", source="--cameras")
    idx = scene.camera_index(ids)
    check_quadrature_points(args.quadrature_points)
    _, _, build = _metric_for(scene, args.occlusion_model, args.quadrature_points)
    mse = build().mse(idx)
    if args.json:
        print(json.dumps({"cameras": ids, "mse": mse}))
    else:
        print(f"MSE of {', '.join(ids)}: {mse:.4g} {scene.units}^2 (RMS {math.sqrt(mse):.4g} {scene.units})")
    return 0


def check_quadrature_points(points: int | None, flag: str = "--quadrature-points") -> None:
    from clusterhead.core.quadrature import MIN_POINTS

    if points is not None and points < MIN_POINTS:
        raise UserError(f"must be >= {MIN_POINTS}, got {points}", source=flag)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="clusterhead", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("select", help="choose the best k cameras for the scene's priors")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("-k", type=int, default=None, help="number of cameras (default: the scene's [selection] k)")
    p.add_argument("--method", choices=("greedy", "optimal", "closest", "uniform"), default=None)
    _add_metric_flags(p)
    p.set_defaults(func=cmd_select)

    p = sub.add_parser("evaluate", help="the MSE of a given camera subset")
    p.add_argument("scene")
    p.add_argument("--cameras", required=True, help="comma-separated camera ids")
    _add_metric_flags(p)
    p.set_defaults(func=cmd_evaluate)

    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def main(argv=None) -> int:
    from clusterhead.blas import limit_blas_threads

    limit_blas_threads()
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
