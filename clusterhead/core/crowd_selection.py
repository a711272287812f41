"""K cameras for several people at once: minimize the sum over people of the paper's occlusion-aware
MSE, each person's prior a track's prediction and every other track its moving occluder.

Built on the metric's public API (clusterhead.core.metric: `prepare_metric`, `Metric.mse`): one
metric per person, the sum evaluated subset by subset. Greedy adds the camera that lowers the sum
most; `optimal` enumerates every subset (exact, for the small N of a real room); `static` is the
paper's single-target selection for the scene's `[target]` prior, fixed for the whole run. With one
track the sum is that track's MSE, the paper's objective.
"""

from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np

from camnet.scene import GaussianPrior
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric
from clusterhead.core.selection import select

CROWD_SELECTORS = ("greedy", "static", "optimal")


def crowd_metrics(room: RoomModel, priors: Sequence[GaussianPrior], diameter: float,
                  config: MetricConfig) -> list[Metric]:
    """One metric per person: its prior as the target, the others as its moving occluders."""
    return [prepare_metric(room, p, [q for j, q in enumerate(priors) if j != i], diameter, config)
            for i, p in enumerate(priors)]


def summed_mse(metrics: Sequence[Metric], subset: Sequence[int]) -> float:
    """Σ over people of MSE(subset) (units²)."""
    return float(sum(m.mse(list(subset)) for m in metrics))


def greedy_sum(metrics: Sequence[Metric], n_cameras: int, k: int) -> tuple[int, ...]:
    """Add, k times, the camera that lowers the summed MSE the most."""
    chosen: list[int] = []
    for _ in range(k):
        rest = [j for j in range(n_cameras) if j not in chosen]
        costs = [summed_mse(metrics, chosen + [j]) for j in rest]
        chosen.append(rest[int(np.argmin(costs))])
    return tuple(chosen)


def optimal_sum(metrics: Sequence[Metric], n_cameras: int, k: int) -> tuple[int, ...]:
    """The exact minimum of the summed MSE over every k-subset (C(N, k) evaluations)."""
    best = min(itertools.combinations(range(n_cameras), k), key=lambda s: summed_mse(metrics, s))
    return tuple(best)


def static_cameras(room: RoomModel, target: GaussianPrior, k: int, config: MetricConfig) -> tuple[int, ...]:
    """The paper's greedy for one target with the scene's prior and no moving occluder: fixed cameras."""
    return tuple(select("greedy", prepare_metric(room, target, [], 0.0, config), k).cameras)
