"""Scene builders shared by the clusterhead tests, and the Monte-Carlo reference they check the
metric against (`clusterhead.offline.simulate.empirical_mse`)."""

from __future__ import annotations

import math

import numpy as np

from camnet.scene import Camera, GaussianPrior, MovingOccluders, Room, Scene, StaticOccluder
from clusterhead.core.simulation import empirical_mse  # noqa: F401  (the Monte-Carlo reference)


def ring_scene(n: int = 8, radius: float = 100.0, fov_deg: float = 179.0, sigma_o: float = 2.0, zeta: float = 0.001,
               target_cov=((100.0, 20.0), (20.0, 40.0)), occluders=(), diameter: float = 0.0, statics=(),
               target_mean=(0.0, 0.0)) -> Scene:
    """n cameras evenly on a circle, facing its centre."""
    center = np.zeros(2)
    from camnet.polygons import circle_polygon

    room = Room(circle_polygon(center, radius), (center, radius), "ring")
    cams = []
    for i in range(n):
        ang = 2 * math.pi * i / n
        cams.append(Camera(f"c{i}", radius * np.array([math.cos(ang), math.sin(ang)]), ang + math.pi,
                           math.radians(fov_deg), sigma_o, zeta))
    target = GaussianPrior(np.array(target_mean, float), np.array(target_cov, float))
    return Scene("inch", room, tuple(cams), tuple(StaticOccluder(np.array(p, float)) for p in statics), target,
                 MovingOccluders(diameter, tuple(occluders)), source="ring")
