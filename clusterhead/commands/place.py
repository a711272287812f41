"""`clusterhead place SCENE -n N [-k K] -o OUT.toml`: where to mount N cameras so that the
localization the head will run is best on average over where the target may be; writes the scene
with the planned cameras, a PNG of the plan beside it, and prints the expected MSE beside the
baselines'."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from camnet.cli import number, signals_interrupt
from camnet.errors import UserError
from camnet.scene import MIN_FOV_DEG, load_scene
from clusterhead.commands.flags import add_rerun_arguments, checked_exposure, rerun_sink
from clusterhead.core import placement as pl
from clusterhead.core.parallel import available_cpus
from clusterhead.offline.place import (SERIAL, Parallel, PlaceSettings, default_camera_model, evaluate, place,
                                       read_mounts, write_outputs)
from clusterhead.offline.workers import process_pool


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("place", help="plan where to mount N cameras (expected MSE over the target prior)",
                              description="Minimize the expected localization MSE over the scene's target prior "
                                          "(its occluders and priors) for the k cameras the head would choose "
                                          "(docs/math.md, \"Placing the cameras\").")
    p.add_argument("scene", nargs="?", default=None,
                   help="scene file (TOML): the room, occluders and priors; its cameras are a baseline")
    p.add_argument("--evaluate", default=None, metavar="OUT.toml",
                   help="instead: score a plan's cameras as they are over a fresh target sample (the same JSON)")
    p.add_argument("-n", type=number(minimum=1, integer=True), default=None, help="number of cameras to place")
    p.add_argument("-k", type=number(minimum=1, integer=True), default=None,
                   help="cameras the head selects (greedy) at each target position (default: all n)")
    p.add_argument("--mount", default="boundary", metavar="boundary|FILE",
                   help="anywhere on the room's boundary (default), or a file of candidate mounts: one x, y a line")
    p.add_argument("--height", type=number(above=0), default=None,
                   help="the cameras' lens height (scene units; default: the scene's first camera's)")
    p.add_argument("--tilt-deg", type=number(above=-90, maximum=89.999), default=None,
                   help="downward pitch, degrees (default: the scene's first camera's, else 0)")
    p.add_argument("--fov-deg", type=number(minimum=MIN_FOV_DEG, maximum=179.999), default=None,
                   help="horizontal field of view, degrees (default: the scene's first camera's, else 47)")
    p.add_argument("--seed", type=number(minimum=0, integer=True), default=0,
                   help="seed of the target sample and the restarts (default 0)")
    p.add_argument("--restarts", type=number(minimum=1, integer=True), default=3,
                   help="local searches: from the coarse plan, evenly spaced cameras, then perturbations (default 3)")
    p.add_argument("--workers", type=number(minimum=1, integer=True), default=None,
                   help="processes the target samples are split over (default: all cores; the numbers are the same)")
    p.add_argument("-o", "--output", default=None, metavar="OUT.toml",
                   help="the scene with the planned cameras (OUT.png beside it: the plan and its error map)")
    add_rerun_arguments(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.set_defaults(func=run)
    return p


def _mounts(args: argparse.Namespace, scene):
    if args.mount == "boundary":
        return None
    if not Path(args.mount).is_file():
        raise UserError(f"unknown mount {args.mount!r} (expected boundary or a file of candidate mounts)",
                        field="--mount")
    return read_mounts(args.mount, scene)


def _progress_bar(total: int, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm  # optional: no progress bar without it
    except ImportError:
        return None
    return tqdm(total=total, desc="placing", unit="eval", file=sys.stderr, leave=False)


@contextmanager
def _sample_pool(workers: int | None) -> Iterator[Parallel]:
    """The target samples' process pool (one worker: this process)."""
    count = max(1, workers or available_cpus())
    if count == 1:
        yield SERIAL
        return
    with process_pool(count) as pool:
        yield (pool.map, count)


def _check_mode(args: argparse.Namespace) -> None:
    if args.evaluate is not None:
        for given, flag in ((args.scene, "SCENE"), (args.n, "-n"), (args.output, "--output")):
            if given is not None:
                raise UserError("--evaluate OUT.toml scores a plan's own cameras: give it alone", field=flag)
        return
    for given, flag in ((args.scene, "SCENE"), (args.n, "-n"), (args.output, "-o")):
        if given is None:
            raise UserError(f"missing: give {flag} (clusterhead place SCENE -n N -o OUT.toml)", field=flag)


def run_evaluate(args: argparse.Namespace) -> int:
    scene = load_scene(args.evaluate)
    k = args.k if args.k is not None else scene.selection.k
    if k is not None and k > len(scene.cameras):
        raise UserError(f"k = {k} is larger than the {len(scene.cameras)} cameras of {scene.source}", field="-k")
    t0 = time.perf_counter()
    with _sample_pool(args.workers) as parallel:
        report = evaluate(scene, k, args.seed, parallel=parallel).as_json(time.perf_counter() - t0)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['n']} cameras of {scene.source} (k = {report['k']}), {report['target_samples']} fresh "
              f"target samples")
        print(f"  expected MSE    {report['expected_mse']:.4g} ± {report['expected_mse_se']:.2g} {scene.units}^2"
              f"   (RMS {report['expected_rms']:.4g} {scene.units})")
        print(f"  even_boundary   MSE {report['baselines']['even_boundary']:.4g} {scene.units}^2")
    return 0


def run(args: argparse.Namespace) -> int:
    with signals_interrupt():  # SIGTERM and SIGINT (even inherited ignored): the workers stopped, exit 130
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    _check_mode(args)
    if args.evaluate is not None:
        return run_evaluate(args)
    scene = load_scene(args.scene)
    if args.k is not None and args.k > args.n:
        raise UserError(f"k = {args.k} is larger than n = {args.n} (the cameras placed)", field="-k")
    mounts = _mounts(args, scene)
    if mounts is not None and len(mounts) < args.n:
        raise UserError(f"{len(mounts)} candidate mounts cannot hold {args.n} cameras", field="--mount")
    sink = rerun_sink(args)
    if sink is not None:
        checked_exposure(sink, "--rerun")
    model = default_camera_model(scene, None if args.fov_deg is None else math.radians(args.fov_deg), args.height,
                                 None if args.tilt_deg is None else math.radians(args.tilt_deg))
    settings = PlaceSettings(args.n, args.k, mounts, model, args.seed, args.restarts)
    t0 = time.perf_counter()
    out = Path(args.output)
    with _sample_pool(args.workers) as parallel:
        bar = _progress_bar(pl.search_steps(args.n, args.restarts, pl.Mounts(pl.Boundary(scene.room.boundary), mounts)),
                            True)
        try:
            result = place(scene, settings, progress=bar.update if bar is not None else None, parallel=parallel)
        finally:
            if bar is not None:
                bar.close()
        png = write_outputs(result, model, out, sink, parallel)
    report = result.as_json(time.perf_counter() - t0)
    if args.json:
        print(json.dumps(report))
        return 0
    units = report["units"]
    print(f"{report['n']} cameras for {scene.source} (k = {report['k']}), {report['target_samples']} target samples")
    print(f"  plan            MSE {report['expected_mse']:.4g} ± {report['expected_mse_se']:.2g} {units}^2"
          f"   (RMS {report['expected_rms']:.4g} {units})")
    for name, value in report["baselines"].items():
        if value is not None:
            print(f"  {name:<15} MSE {value:.4g} {units}^2   (RMS {math.sqrt(value):.4g} {units})")
    print(f"  wrote {out} and {png}   ({report['elapsed_s']:.1f} s)")
    return 0
