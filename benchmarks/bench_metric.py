"""The metric's numerical quality: quadrature convergence, and the analytic MSE against Monte
Carlo of the same linear estimator under true geometric occlusion, for both occlusion models.

Run: `.venv/bin/python -m benchmarks.bench_metric [--convergence] [--accuracy] [--scenes N]`
(no flag: both, small). Figures go to docs/math.md.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from camnet.presets import paper_fig6_scene, paper_fig9_scene
from clusterhead.blas import limit_blas_threads
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.simulation import empirical_mse

PRESETS = {"paper-fig6": paper_fig6_scene, "paper-fig9": paper_fig9_scene}


def convergence(scenes: int, sizes=(128, 256, 512, 1024, 2048), lattices=((9, 5), (13, 7), (17, 9))) -> None:
    rng = np.random.default_rng(3)
    errs = {(size, lat): [] for size in sizes for lat in lattices}
    for make in PRESETS.values():
        for s in range(scenes):
            scene = make(np.random.default_rng(200 + s))
            room = RoomModel(scene)
            args = (room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
            ref = prepare_metric(*args, MetricConfig(quadrature_points=16384, coarse_nodes=25, pair_nodes=0))
            subsets = [rng.choice(room.n, k, replace=False) for k in (2, 3, 5, 7)]
            truth = [ref.mse(sub) for sub in subsets]
            for size in sizes:
                for coarse, pair in lattices:
                    config = MetricConfig(quadrature_points=size, coarse_nodes=coarse, pair_nodes=pair)
                    m = prepare_metric(*args, config)
                    errs[(size, (coarse, pair))] += [abs(m.mse(sub) / t - 1) for sub, t in zip(subsets, truth)]
    print(f"|MSE / MSE_ref - 1| against 16384 points on a 25x25 lattice; {scenes} scenes per preset x 4 subsets")
    print("fine points | " + " | ".join(f"lattice {c}x{c}, pairs {p}x{p}: mean / p95" for c, p in lattices))
    for size in sizes:
        cells = []
        for lat in lattices:
            e = np.array(errs[(size, lat)])
            cells.append(f"{100 * e.mean():.2f} % / {100 * np.quantile(e, 0.95):.2f} %")
        print(f"{size:11d} | " + " | ".join(cells))


def accuracy(scenes: int, drops: int = 40_000) -> None:
    print(f"analytic MSE / Monte-Carlo MSE of the same estimator ({scenes} scenes x 3 subsets, {drops} drops each)")
    for name, make in PRESETS.items():
        for model in ("exact", "paper"):
            rng = np.random.default_rng(5)
            ratios = []
            for s in range(scenes):
                scene = make(np.random.default_rng(100 + s))
                room = RoomModel(scene)
                metric = prepare_metric(room, scene.target, scene.moving_occluders.priors,
                                        scene.moving_occluders.diameter, MetricConfig(model))
                for _ in range(3):
                    subset = rng.choice(room.n, int(rng.integers(2, 7)), replace=False)
                    ratios.append(metric.mse(subset) / empirical_mse(room, scene, metric, subset, drops, rng))
            r = np.array(ratios)
            print(f"  {name:10s} {model:5s}: mean |ratio - 1| {100 * np.abs(r - 1).mean():5.2f} %, "
                  f"mean ratio {r.mean():.3f}, range {r.min():.3f} .. {r.max():.3f}")


def main(argv=None) -> int:
    limit_blas_threads()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--accuracy", action="store_true")
    ap.add_argument("--scenes", type=int, default=None)
    args = ap.parse_args(argv)
    both = not (args.convergence or args.accuracy)
    if args.convergence or both:
        convergence(args.scenes or (3 if both else 8))
    if args.accuracy or both:
        accuracy(args.scenes or (3 if both else 8))
    return 0


if __name__ == "__main__":
    sys.exit(main())
