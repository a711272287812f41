"""`clusterhead select SCENE -k K`: the best k cameras for the scene's priors, with the MSE the
metric predicts for them (units²)."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Callable

from camnet.errors import UserError
from camnet.scene import SELECTION_METHODS, Scene, check_k, load_scene
from clusterhead import aot
from clusterhead.commands.flags import add_metric_arguments, check_quadrature_points
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric
from clusterhead.core.quadrature import DEFAULT_POINTS
from clusterhead.core.selection import select


def scene_metric(scene: Scene, model: str | None, points: int | None) -> tuple[RoomModel, Callable[[], Metric]]:
    """The scene's room model and a builder of its metric; the flags override the scene's [selection]."""
    sel = scene.selection
    config = MetricConfig(model or sel.occlusion_model, points or sel.quadrature_points or DEFAULT_POINTS)
    room = RoomModel.from_scene(scene)
    return room, lambda: prepare_metric(room, scene.target, scene.moving_occluders.priors,
                                        scene.moving_occluders.diameter, config)


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("select", help="choose the best k cameras for the scene's priors")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("-k", type=int, default=None, help="number of cameras (default: the scene's [selection] k)")
    p.add_argument("--method", choices=SELECTION_METHODS, default=None)
    add_metric_arguments(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    aot.load()  # one selection: the kernels built ahead of time spare numba's 0.9 s start
    scene = load_scene(args.scene)
    k = args.k if args.k is not None else scene.selection.k
    if k is None:
        raise UserError("missing: give -k K or [selection] k in the scene", source="-k")
    check_k(scene, k)
    method = args.method or scene.selection.method
    check_quadrature_points(args.quadrature_points)
    room, build = scene_metric(scene, args.occlusion_model, args.quadrature_points)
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
