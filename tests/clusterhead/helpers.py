"""Scene builders and a Monte-Carlo reference shared by the clusterhead tests."""

from __future__ import annotations

import math

import numpy as np

from clusterhead.geometry import RoomModel, true_visibility
from clusterhead.metric import Metric, solve_psd
from clusterhead.scene import Camera, GaussianPrior, MovingOccluders, Room, Scene, StaticOccluder


def ring_scene(n: int = 8, radius: float = 100.0, fov_deg: float = 179.0, sigma_o: float = 2.0, zeta: float = 0.001,
               target_cov=((100.0, 20.0), (20.0, 40.0)), occluders=(), diameter: float = 0.0, statics=(),
               target_mean=(0.0, 0.0)) -> Scene:
    """n cameras evenly on a circle, facing its centre."""
    center = np.zeros(2)
    from clusterhead.scene import circle_polygon

    room = Room(circle_polygon(center, radius), (center, radius), "ring")
    cams = []
    for i in range(n):
        ang = 2 * math.pi * i / n
        cams.append(Camera(f"c{i}", radius * np.array([math.cos(ang), math.sin(ang)]), ang + math.pi,
                           math.radians(fov_deg), sigma_o, zeta))
    target = GaussianPrior(np.array(target_mean, float), np.array(target_cov, float))
    return Scene("inch", room, tuple(cams), tuple(StaticOccluder(np.array(p, float)) for p in statics), target,
                 MovingOccluders(diameter, tuple(occluders)), source="ring")


def empirical_mse(room: RoomModel, scene: Scene, metric: Metric, subset, drops: int, rng: np.random.Generator) -> float:
    """MSE of the metric's own linear estimator with true geometric occlusion (Monte Carlo)."""
    idx = np.asarray(subset, int)
    tgt = scene.target
    x = rng.multivariate_normal(tgt.mean, tgt.cov, drops)
    priors = scene.moving_occluders.priors
    if priors:
        occ = np.stack([rng.multivariate_normal(p.mean, p.cov, drops) for p in priors], axis=1)
    else:
        occ = np.zeros((drops, 0, 2))
    seen = true_visibility(room, x, occ, scene.moving_occluders.diameter, idx)
    a = room.cameras.a[idx]
    noise = rng.standard_normal((drops, len(idx))) * np.sqrt(metric.noise_variance[idx])
    offsets = x - tgt.mean
    z = seen * (offsets @ a.T + noise)
    gain = solve_psd(metric.z_covariance(idx), metric.cross_covariance(idx))
    estimate = (z - metric.z_mean_offset(idx)) @ gain
    return float(((estimate - offsets) ** 2).sum(1).mean())
