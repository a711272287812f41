"""The paper's two set-ups as scenes: the simulated circular room of Fig. 6 and the lab of Fig. 9.

Random parts (priors, and the Fig. 6 static occluders) are drawn from a numpy Generator, so a
seed gives the same scene everywhere.
"""

from __future__ import annotations

import math

import numpy as np

from camnet.scene import (
    Camera,
    GaussianPrior,
    MovingOccluders,
    Room,
    Scene,
    SelectionConfig,
    StaticOccluder,
)
from camnet.polygons import circle_polygon

PRESETS = ("paper-fig6", "paper-fig9")

# Section 3.2 / Fig. 9: 22' x 19' room, origin at the lower-left corner, inches.
FIG9_ROOM = np.array([[0.0, 0.0], [264.0, 0.0], [264.0, 228.0], [0.0, 228.0]])
FIG9_TARGET = GaussianPrior(np.array([163.8, 111.4]), np.array([[35.5, -43.5], [-43.5, 126.5]]))
# The paper's two virtual static occluders are drawn in Fig. 8(a) but not dimensioned: these two
# 2' x 1' boxes sit where the figure shows them, off the target prior.
FIG9_STATIC = (
    np.array([[84.0, 150.0], [108.0, 150.0], [108.0, 162.0], [84.0, 162.0]]),
    np.array([[190.0, 40.0], [214.0, 40.0], [214.0, 52.0], [190.0, 52.0]]),
)


def rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def rotated_cov(eigenvalues: tuple[float, float], angle: float) -> np.ndarray:
    r = rotation(angle)
    cov = r @ np.diag(eigenvalues) @ r.T
    return 0.5 * (cov + cov.T)


def random_occluder_priors(rng: np.random.Generator, n: int, sample_mean,
                           large_eig: float = 100.0, small_eig_range=(1.0, 100.0)) -> tuple[GaussianPrior, ...]:
    """Moving-occluder priors as in section 3.1: random means, larger eigenvalue 100, the smaller
    drawn uniformly from `small_eig_range`, randomly rotated."""
    out = []
    for _ in range(n):
        mean = sample_mean(rng)
        small = rng.uniform(*small_eig_range)
        out.append(GaussianPrior(mean, rotated_cov((large_eig, small), rng.uniform(0, math.pi))))
    return tuple(out)


def perimeter_points(poly: np.ndarray, n: int, offset: float = 0.5) -> np.ndarray:
    """n points evenly spaced along a closed polygon's perimeter, the first at `offset` spacing."""
    edges = np.roll(poly, -1, axis=0) - poly
    lengths = np.linalg.norm(edges, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = (np.arange(n) + offset) * cum[-1] / n
    idx = np.searchsorted(cum, s, side="right") - 1
    t = (s - cum[idx]) / lengths[idx]
    return poly[idx] + t[:, None] * edges[idx]


def paper_fig9_room(sigma_o: float = 1.0, zeta: float = 0.0012, fov_deg: float = 47.0,
                    n_cameras: int = 16) -> tuple[Room, tuple[Camera, ...]]:
    room = Room(FIG9_ROOM.copy(), None, "paper-fig9")
    center = room.center
    cams = []
    for i, p in enumerate(perimeter_points(FIG9_ROOM, n_cameras)):
        d = center - p
        cams.append(Camera(f"cam{i + 1:02d}", p, math.atan2(d[1], d[0]), math.radians(fov_deg), sigma_o, zeta,
                           height=48.0))
    return room, tuple(cams)


def paper_fig9_scene(rng: np.random.Generator | None = None, n_moving: int = 10) -> Scene:
    """The experimental room of section 3.2 with random moving-occluder priors (D = 12 in)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    room, cams = paper_fig9_room()
    margin = 24.0

    def mean(g):
        return np.array([g.uniform(margin, 264 - margin), g.uniform(margin, 228 - margin)])

    priors = random_occluder_priors(rng, n_moving, mean)
    return Scene("inch", room, cams, tuple(StaticOccluder(p.copy(), 36.0) for p in FIG9_STATIC), FIG9_TARGET,
                 MovingOccluders(12.0, priors), SelectionConfig(k=3), "paper-fig9")


def paper_fig6_scene(rng: np.random.Generator | None = None, n_cameras: int = 30, n_moving: int = 10,
                     n_static: int = 3) -> Scene:
    """The simulated room of section 3.1: 30 cameras on a circle of radius 100 facing its centre,
    FOV 60 deg, sigma_o = 5, zeta = 0.01, D = 2, random priors and static occluders."""
    rng = rng if rng is not None else np.random.default_rng(0)
    radius = 100.0
    center = np.zeros(2)
    room = Room(circle_polygon(center, radius), (center, radius), "paper-fig6")
    ang = 2 * np.pi * np.arange(n_cameras) / n_cameras
    cams = tuple(
        Camera(f"cam{i + 1:02d}", radius * np.array([math.cos(a), math.sin(a)]), a + math.pi, math.radians(60.0),
               5.0, 0.01)
        for i, a in enumerate(ang)
    )

    def in_disc(g, r_max):
        r = r_max * math.sqrt(g.uniform())
        a = g.uniform(0, 2 * math.pi)
        return np.array([r * math.cos(a), r * math.sin(a)])

    target = GaussianPrior(in_disc(rng, 50.0), rotated_cov((100.0, 12.5), rng.uniform(0, math.pi)))
    statics = []
    while len(statics) < n_static:
        c = in_disc(rng, 70.0)
        if np.linalg.norm(c - target.mean) < 25.0:
            continue  # keep boxes off the target prior's core so the scene stays informative
        half = np.array([rng.uniform(4, 10), rng.uniform(1.5, 4)])
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        statics.append(StaticOccluder(c + corners @ rotation(rng.uniform(0, math.pi)).T))
    priors = random_occluder_priors(rng, n_moving, lambda g: in_disc(g, 80.0))
    return Scene("inch", room, cams, tuple(statics), target, MovingOccluders(2.0, priors),
                 SelectionConfig(k=3), "paper-fig6")


def preset_scene(name: str, rng: np.random.Generator | None = None) -> Scene:
    if name == "paper-fig6":
        return paper_fig6_scene(rng)
    if name == "paper-fig9":
        return paper_fig9_scene(rng)
    raise ValueError(f"unknown preset {name!r}")
