"""`clusterhead evaluate SCENE --cameras A,B,C`: the MSE (units²) the metric predicts for a given
camera subset."""

from __future__ import annotations

import argparse
import json
import math

from camnet.errors import UserError
from camnet.scene import load_scene
from clusterhead import aot
from clusterhead.commands.flags import add_metric_arguments, check_quadrature_points
from clusterhead.commands.select import scene_metric


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("evaluate", help="the MSE of a given camera subset")
    p.add_argument("scene")
    p.add_argument("--cameras", required=True, help="comma-separated camera ids")
    add_metric_arguments(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    aot.load()  # one metric: the kernels built ahead of time, as `select` (no numba start)
    scene = load_scene(args.scene)
    ids = [c.strip() for c in args.cameras.split(",") if c.strip()]
    if not ids:
        raise UserError("give at least one camera id", source="--cameras")
    if len(set(ids)) != len(ids):
        raise UserError(f"a camera is listed twice: {args.cameras}", source="--cameras")
    idx = scene.camera_index(ids)
    check_quadrature_points(args.quadrature_points)
    _, build = scene_metric(scene, args.occlusion_model, args.quadrature_points)
    mse = build().mse(idx)
    if args.json:
        print(json.dumps({"cameras": ids, "mse": mse}))
    else:
        print(f"MSE of {', '.join(ids)}: {mse:.4g} {scene.units}^2 (RMS {math.sqrt(mse):.4g} {scene.units})")
    return 0
