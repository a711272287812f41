"""Deterministic synthetic sessions: a ray-cast room seen by the scene's pinhole cameras.

    python -m recordings.synth SCENE.toml (--placements N | --grid NXxNY | --points CSV | --trajectory CSV)
        --out DIR [--seed S] [--people N] [--size WxH] [--noise SIGMA_O,ZETA] ...

Every camera is a pinhole at its scene pose (position, theta, height, tilt, intrinsics with lens
distortion; `Intrinsics.from_fov` when the scene has none) looking at a room with textured walls,
floor and ceiling. The target is a small green sphere (team colour convention) on a thin tripod;
static occluders (those marked real) are boxes; optional people are cylinders with heads. Frames
get vignetting, exposure flicker, sensor noise and JPEG (MJPG) compression. All randomness comes
from `numpy.random.default_rng((seed, stream, ...))`, so a seed gives the same bytes on the same
numpy/OpenCV build. `target_views(session)` gives, per frame and camera, where the target was drawn
and whether it was in view and unoccluded (for tests and the cluster head's replay).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from camnet.errors import UserError, run_cli
from camnet.scene import (METRES_PER_UNIT, Camera, Intrinsics, Scene, load_scene, parse_scene, point_in_polygon,
                               save_scene, scene_to_toml)

from camnet.conventions import TARGET_BGR
from recordings.session import GroundTruth, Person, Session, SessionWriter, load_session

METRES = {unit: 1 / metres for unit, metres in METRES_PER_UNIT.items()}  # scene units per metre
TRUTH_FILE = "truth.toml"


@dataclass(frozen=True)
class RenderOptions:
    """Lengths in metres (converted to scene units), so a scene in any unit looks the same."""

    size: tuple[int, int] = (320, 240)  # (width, height) when a camera has no intrinsics
    fps: float = 15.0
    quality: int = 50  # JPEG quality of the MJPG video (small enough to keep sessions in git)
    supersample: int = 3  # rays per pixel side
    marker_diameter: float = 0.1524  # 6 in: >= 6 px across at 8 m on a 320-px-wide webcam
    marker_height: float = 1.016  # 40 in, centre of the marker above the floor
    default_camera_height: float = 1.2192  # 48 in, when the scene gives none
    ceiling: float = 2.75
    person_height: float = 1.72
    person_diameter: float | None = None  # None: the scene's moving-occluder diameter, else 0.3 m
    person_speed: float = 0.9  # m/s
    noise_sigma_o: float = 0.0  # injected measurement noise (paper's model), scene units
    noise_zeta: float = 0.0
    sensor_noise: float = 1.6  # DN, plus shot noise
    flicker: float = 0.012  # relative exposure flicker (std)
    render_static_occluders: bool = True


@dataclass(frozen=True)
class Plan:
    """What happens in the session: the target position per frame (NaN: no target)."""

    kind: str  # "placements" | "calibration" | "tracking"
    placements: np.ndarray  # (P, 2)
    frame_placement: np.ndarray  # (F,)
    positions: np.ndarray  # (F, 2)


# ---------------------------------------------------------------------------- plans


def placement_plan(placements: np.ndarray, frames_per_placement: int, background_frames: int,
                   kind: str = "placements") -> Plan:
    placements = np.asarray(placements, float).reshape(-1, 2)
    fp = np.concatenate([np.full(background_frames, -1),
                         np.repeat(np.arange(len(placements)), frames_per_placement)]).astype(np.int64)
    gt = GroundTruth.from_placements(placements, fp)
    return Plan(kind, placements, fp, gt.positions)


def prior_placements(scene: Scene, n: int, rng: np.random.Generator, margin: float) -> np.ndarray:
    """n draws from the scene's target prior, redrawn when closer than `margin` to a wall."""
    out = []
    while len(out) < n:
        p = rng.multivariate_normal(scene.target.mean, scene.target.cov)
        if _inside_with_margin(scene, p, margin):
            out.append(p)
    return np.array(out)


def grid_points(scene: Scene, nx: int, ny: int, margin: float) -> np.ndarray:
    lo = scene.room.boundary.min(axis=0) + margin
    hi = scene.room.boundary.max(axis=0) - margin
    xs, ys = np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny)
    pts = np.array([[x, y] for y in ys for x in xs])
    return pts[[_inside_with_margin(scene, p, margin * 0.99) for p in pts]]


def trajectory_plan(times: np.ndarray, xy: np.ndarray, fps: float) -> Plan:
    n = int(math.floor((times[-1] - times[0]) * fps)) + 1
    t = times[0] + np.arange(n) / fps
    pos = np.column_stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])])
    return Plan("tracking", np.zeros((0, 2)), np.full(n, -1, np.int64), pos)


def _inside_with_margin(scene: Scene, p: np.ndarray, margin: float) -> bool:
    from camnet.scene import distance_to_polygon_edges

    b = scene.room.boundary
    return bool(point_in_polygon(p[None], b)[0] and distance_to_polygon_edges(p[None], b)[0] >= margin)


# ---------------------------------------------------------------------------- cameras


@dataclass(frozen=True)
class PinholeCamera:
    """A camera's full projection model (world: floor x, y and z up; OpenCV camera frame)."""

    camera: Camera
    intrinsics: Intrinsics
    centre: np.ndarray  # (3,) world position of the optical centre
    R: np.ndarray  # (3, 3) world -> camera rotation (rows: camera x right, y down, z forward)

    @property
    def K(self) -> np.ndarray:
        return self.intrinsics.matrix

    @property
    def dist(self) -> np.ndarray:
        return np.asarray(self.intrinsics.distortion, float)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) with lens distortion, and depth along the optical axis (N,)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        depth = (pts - self.centre) @ self.R[2]
        rvec, _ = cv2.Rodrigues(self.R)
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, -self.R @ self.centre, self.K, self.dist)
        return uv.reshape(-1, 2), depth

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit world directions (N, 3) of the rays through distorted pixel positions (N, 2)."""
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
        xy = cv2.undistortPoints(np.ascontiguousarray(uv, np.float64).reshape(-1, 1, 2), self.K, self.dist,
                                 None, None, None, crit).reshape(-1, 2)
        d = np.column_stack([xy, np.ones(len(xy))]) @ self.R
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def camera_rotation(theta: float, tilt: float) -> np.ndarray:
    x = np.array([math.sin(theta), -math.cos(theta), 0.0])
    z = np.array([math.cos(tilt) * math.cos(theta), math.cos(tilt) * math.sin(theta), -math.sin(tilt)])
    return np.array([x, np.cross(z, x), z])


def complete_scene(scene: Scene, opts: RenderOptions) -> Scene:
    """The scene with every camera's height and intrinsics filled in with what is rendered."""
    m = METRES[scene.units]
    cams = []
    for c in scene.cameras:
        intr = c.intrinsics or Intrinsics.from_fov(opts.size[0], opts.size[1], c.fov)
        cams.append(replace(c, height=c.height if c.height is not None else opts.default_camera_height * m,
                            intrinsics=intr))
    return replace(scene, cameras=tuple(cams))


def pinhole(cam: Camera) -> PinholeCamera:
    assert cam.intrinsics is not None and cam.height is not None
    centre = np.array([cam.position[0], cam.position[1], cam.height], float)
    return PinholeCamera(cam, cam.intrinsics, centre, camera_rotation(cam.theta, cam.tilt))


# ---------------------------------------------------------------------------- world and ray casting


@dataclass(frozen=True)
class Box:
    polygon: np.ndarray  # (K, 2)
    height: float
    bgr: tuple[float, float, float]


@dataclass(frozen=True)
class Sphere:
    centre: np.ndarray  # (3,)
    radius: float
    bgr: tuple[float, float, float]


@dataclass(frozen=True)
class Rod:
    """A thin cylinder between two points (no caps)."""

    p0: np.ndarray
    p1: np.ndarray
    radius: float
    bgr: tuple[float, float, float]


@dataclass(frozen=True)
class Column:
    """A vertical cylinder with a top cap; colour by height (people's clothes)."""

    xy: np.ndarray
    radius: float
    top: float
    bands: tuple[tuple[float, tuple[float, float, float]], ...]  # (z upper bound, bgr), increasing


class Room3D:
    """Static geometry and textures of a scene's room (scene units)."""

    def __init__(self, scene: Scene, opts: RenderOptions, seed: int, boxes: Sequence[Box] = ()):
        self.scene, self.opts = scene, opts
        self.m = METRES[scene.units]
        self.ceiling = opts.ceiling * self.m
        self.boundary = scene.room.boundary
        self.boxes = tuple(boxes)
        edges = np.roll(self.boundary, -1, axis=0) - self.boundary
        self.edge_len = np.linalg.norm(edges, axis=1)
        self.lo = self.boundary.min(axis=0)
        self.hi = self.boundary.max(axis=0)
        rng = np.random.default_rng((seed, 7))
        self.texel = 0.0125 * self.m  # 1.25 cm texels
        self.floor_tex = _floor_texture(rng, self.hi - self.lo, self.texel, self.m)
        self.wall_tex = _wall_texture(rng, float(self.edge_len.sum()), self.ceiling, self.texel, self.m)
        self.ceil_tex = _ceiling_texture(rng, self.hi - self.lo, self.texel, self.m)
        c = scene.room.center
        span = self.hi - self.lo
        self.lights = np.array([c + np.array([dx, dy]) * span * 0.28 for dx in (-1, 1) for dy in (-1, 1)])

    def trace(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth t (N,) and colour (N, 3) float BGR of the static room along rays o + t d."""
        n = len(d)
        t = np.full(n, np.inf)
        col = np.zeros((n, 3), np.float32)
        # floor and ceiling
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
            tc = np.where(d[:, 2] > 0, (self.ceiling - o[2]) / d[:, 2], np.inf)
        # walls
        tw, s_wall = _ray_polyline(o, d, self.boundary, closed=True)
        zw = o[2] + tw * d[:, 2]
        tw = np.where((zw >= 0) & (zw <= self.ceiling), tw, np.inf)
        surface = np.argmin(np.column_stack([tf, tc, tw]), axis=1)
        t = np.minimum(np.minimum(tf, tc), tw)
        hit = o + t[:, None] * d
        # texture lookups
        for k, (tex, uvf) in enumerate(((self.floor_tex, lambda p, s: (p[:, 0] - self.lo[0], p[:, 1] - self.lo[1])),
                                        (self.ceil_tex, lambda p, s: (p[:, 0] - self.lo[0], p[:, 1] - self.lo[1])),
                                        (self.wall_tex, lambda p, s: (s, self.ceiling - p[:, 2])))):
            sel = np.flatnonzero((surface == k) & np.isfinite(t))
            if len(sel):
                tu, tv = uvf(hit[sel], s_wall[sel])
                col[sel] = _sample(tex, tu / self.texel, tv / self.texel)
        col *= self.illumination(hit, surface)[:, None]
        for box in self.boxes:
            tb, shade = _ray_box(o, d, box)
            closer = tb < t
            t = np.where(closer, tb, t)
            col[closer] = np.asarray(box.bgr, np.float32) * shade[closer, None]
        return t, col

    def illumination(self, p: np.ndarray, surface: np.ndarray) -> np.ndarray:
        """Soft ceiling lights: brighter under them, walls brighter high up."""
        sig = 0.22 * float(np.ptp(self.boundary, axis=0).max())
        dd = ((p[:, None, :2] - self.lights[None]) ** 2).sum(-1)
        light = np.exp(-dd / (2 * sig * sig)).sum(1)
        base = np.where(surface == 2, 0.72 + 0.12 * p[:, 2] / self.ceiling, 0.70)
        base = np.where(surface == 1, 0.85, base)
        return (base + 0.22 * np.clip(light, 0, 1.5)).astype(np.float32)


def _sample(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    n = len(u)
    cols = 4096  # remap wants maps narrower than SHRT_MAX
    pad = (-n) % cols
    mx = np.concatenate([np.asarray(u, np.float32), np.zeros(pad, np.float32)]).reshape(-1, cols)
    my = np.concatenate([np.asarray(v, np.float32), np.zeros(pad, np.float32)]).reshape(-1, cols)
    out = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1, 3)[:n].astype(np.float32)


def _ray_polyline(o: np.ndarray, d: np.ndarray, poly: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Nearest t > 0 where rays cross the vertical planes of polygon edges; and arc length s there."""
    a = poly
    b = np.roll(poly, -1, axis=0) if closed else poly[1:]
    a = a[: len(b)]
    e = b - a  # (K, 2)
    elen = np.linalg.norm(e, axis=1)
    start = np.concatenate([[0.0], np.cumsum(elen)[:-1]])
    dx, dy = d[:, 0:1], d[:, 1:2]
    den = dx * e[None, :, 1] - dy * e[None, :, 0]  # cross(d, e)
    wx, wy = a[None, :, 0] - o[0], a[None, :, 1] - o[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * e[None, :, 1] - wy * e[None, :, 0]) / den
        s = (wx * dy - wy * dx) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (s >= 0) & (s <= 1)
    t = np.where(ok, t, np.inf)
    k = np.argmin(t, axis=1)
    rows = np.arange(len(d))
    return t[rows, k], start[k] + s[rows, k] * elen[k]


def _ray_box(o: np.ndarray, d: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    t_side, _ = _ray_polyline(o, d, box.polygon, closed=True)
    z = o[2] + t_side * d[:, 2]
    t_side = np.where((z >= 0) & (z <= box.height), t_side, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.where(d[:, 2] < 0, (box.height - o[2]) / d[:, 2], np.inf)
    t_top = np.where(t_top > 0, t_top, np.inf)
    fin = np.isfinite(t_top)
    if fin.any():
        hit = o[:2] + t_top[fin, None] * d[fin, :2]
        inside = point_in_polygon(hit, box.polygon)
        tt = t_top[fin]
        tt[~inside] = np.inf
        t_top[fin] = tt
    t = np.minimum(t_side, t_top)
    shade = np.where(t_top <= t_side, 0.95, 0.62 + 0.2 * np.abs(d[:, 0])).astype(np.float32)
    return t, shade


def _ray_sphere(o, d, s: Sphere) -> tuple[np.ndarray, np.ndarray]:
    oc = o - s.centre
    b = d @ oc
    c = oc @ oc - s.radius ** 2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    t = np.where((disc > 0) & (t > 0), t, np.inf)
    n = (o + np.where(np.isfinite(t), t, 0)[:, None] * d - s.centre) / s.radius
    light = np.array([0.3, 0.2, 0.93])
    shade = 0.78 + 0.22 * np.clip(n @ light, 0, 1)
    return t, shade.astype(np.float32)


def _ray_rod(o, d, r: Rod) -> np.ndarray:
    axis = r.p1 - r.p0
    length = np.linalg.norm(axis)
    u = axis / length
    w = o - r.p0
    dp = d - (d @ u)[:, None] * u
    wp = w - (w @ u) * u
    a = (dp * dp).sum(1)
    b = 2 * dp @ wp
    c = wp @ wp - r.radius ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    along = (w @ u) + t * (d @ u)
    return np.where((disc > 0) & (t > 0) & (along >= 0) & (along <= length), t, np.inf)


def _ray_column(o, d, col: Column) -> tuple[np.ndarray, np.ndarray]:
    wx, wy = o[0] - col.xy[0], o[1] - col.xy[1]
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (d[:, 0] * wx + d[:, 1] * wy)
    c = wx * wx + wy * wy - col.radius ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
        z = o[2] + t * d[:, 2]
        t = np.where((disc > 0) & (t > 0) & (z >= 0) & (z <= col.top), t, np.inf)
        tcap = np.where(d[:, 2] < 0, (col.top - o[2]) / d[:, 2], np.inf)
    hx, hy = o[0] + tcap * d[:, 0] - col.xy[0], o[1] + tcap * d[:, 1] - col.xy[1]
    tcap = np.where((tcap > 0) & (hx * hx + hy * hy <= col.radius ** 2), tcap, np.inf)
    return np.minimum(t, tcap), np.where(tcap < t, col.top, o[2] + np.where(np.isfinite(t), t, 0) * d[:, 2])


def trace_objects(o: np.ndarray, d: np.ndarray, objects: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of the dynamic objects: depth (N,) and colour (N, 3)."""
    n = len(d)
    t = np.full(n, np.inf)
    col = np.zeros((n, 3), np.float32)
    for obj in objects:
        if isinstance(obj, Sphere):
            ti, shade = _ray_sphere(o, d, obj)
            ci = np.asarray(obj.bgr, np.float32)[None] * shade[:, None]
        elif isinstance(obj, Rod):
            ti = _ray_rod(o, d, obj)
            ci = np.broadcast_to(np.asarray(obj.bgr, np.float32), (n, 3))
        else:
            ti, z = _ray_column(o, d, obj)
            ci = np.zeros((n, 3), np.float32)
            lower = -np.inf
            for upper, bgr in obj.bands:
                ci[(z > lower) & (z <= upper)] = bgr
                lower = upper
            ci *= (0.8 + 0.2 * np.abs(d[:, 1:2])).astype(np.float32)
        closer = ti < t
        t = np.where(closer, ti, t)
        col[closer] = ci[closer]
    return t, col


# ---------------------------------------------------------------------------- textures


def _noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Smooth value noise in [-1, 1] of `shape`, with about `cells` random values across it."""
    g = rng.uniform(-1, 1, (max(2, cells[0]), max(2, cells[1]))).astype(np.float32)
    return cv2.resize(g, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _floor_texture(rng, span, texel, m) -> np.ndarray:
    h, w = int(math.ceil(span[1] / texel)) + 2, int(math.ceil(span[0] / texel)) + 2
    tile = 0.6 * m / texel  # 60 cm carpet tiles
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    ti = (xx // tile).astype(int), (yy // tile).astype(int)
    tone = rng.uniform(-1, 1, (int(h // tile) + 2, int(w // tile) + 2)).astype(np.float32)[ti[1], ti[0]]
    grain = _noise(rng, (h, w), (h // 24, w // 24)) * 0.4 + _noise(rng, (h, w), (h // 80 + 2, w // 80 + 2))
    seam = ((xx % tile) < 1.0) | ((yy % tile) < 1.0)
    base = np.array([118, 112, 104], np.float32)  # grey-blue carpet (BGR)
    img = base[None, None] * (1 + 0.04 * tone[..., None] + 0.06 * grain[..., None])
    img[seam] *= 0.9
    return np.clip(img, 0, 255).astype(np.float32)


def _wall_texture(rng, perimeter, ceiling, texel, m) -> np.ndarray:
    h, w = int(math.ceil(ceiling / texel)) + 2, int(math.ceil(perimeter / texel)) + 2
    yy = np.arange(h, dtype=np.float32)[:, None] * texel  # distance below the ceiling
    z = ceiling - yy
    paint = np.array([178, 192, 203], np.float32)  # warm off-white (BGR)
    img = np.empty((h, w, 3), np.float32)
    img[:] = paint * (1 + 0.02 * _noise(rng, (h, w), (h // 30, w // 30))[..., None]
                      + 0.03 * _noise(rng, (h, w), (h // 80 + 2, w // 80 + 2))[..., None])
    board = (z < 0.10 * m)[:, 0]
    img[board] = np.array([60, 72, 92], np.float32)  # brown skirting
    rail = ((z > 0.90 * m) & (z < 0.93 * m))[:, 0]
    img[rail] *= 0.85
    # red, blue, orange, purple, white, grey, tan, pink: no greens, no teal or yellow, and nothing
    # dark, whose JPEG colour ringing could fall into the target's range (H 45-75, S >= 100, V >= 60)
    palette = [(70, 70, 180), (160, 100, 70), (60, 130, 220), (140, 90, 140), (200, 200, 200), (110, 110, 110),
               (100, 135, 170), (160, 120, 210)]
    x = 0.0
    while True:
        x += rng.uniform(0.6, 1.8) * m
        kind = rng.integers(0, 3)
        width = (0.9 if kind == 0 else rng.uniform(0.4, 1.2)) * m
        if x + width > perimeter - 0.3 * m:
            break
        c0, c1 = int(x / texel), int((x + width) / texel)
        if kind == 0:  # a door
            r0, r1 = int((ceiling - 2.05 * m) / texel), int((ceiling - 0.0) / texel)
            img[r0:r1, c0:c1] = np.array([70, 100, 140], np.float32) * (
                1 + 0.04 * _noise(rng, (r1 - r0, c1 - c0), (3, 20))[..., None])
            img[r0:r1, c0:c0 + 3] *= 0.6
            img[r0:r1, c1 - 3:c1] *= 0.6
        else:  # a poster or board with blocks of colour
            top = rng.uniform(0.4, 0.9) * m
            ph = rng.uniform(0.5, 1.0) * m
            r0, r1 = int(top / texel), int((top + ph) / texel)
            img[r0:r1, c0:c1] = palette[rng.integers(0, len(palette))]
            for _ in range(int(rng.integers(2, 6))):
                a0 = int(rng.integers(r0, max(r0 + 1, r1 - 8)))
                b0 = int(rng.integers(c0, max(c0 + 1, c1 - 8)))
                img[a0:a0 + int(rng.integers(6, 30)), b0:b0 + int(rng.integers(6, 30))] = palette[
                    rng.integers(0, len(palette))]
            img[r0:r0 + 2, c0:c1] = img[r1 - 2:r1, c0:c1] = 85
            img[r0:r1, c0:c0 + 2] = img[r0:r1, c1 - 2:c1] = 85
        x += width
    return np.clip(img, 0, 255).astype(np.float32)


def _ceiling_texture(rng, span, texel, m) -> np.ndarray:
    h, w = int(math.ceil(span[1] / texel)) + 2, int(math.ceil(span[0] / texel)) + 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    tile = 0.6 * m / texel
    img = np.empty((h, w, 3), np.float32)
    img[:] = np.array([205, 208, 210], np.float32) * (1 + 0.03 * _noise(rng, (h, w), (h // 40, w // 40)))[..., None]
    img[((xx % (2 * tile)) < 1.5) | ((yy % (2 * tile)) < 1.5)] *= 0.9
    return np.clip(img, 0, 255)


# ---------------------------------------------------------------------------- the renderer


class CameraRenderer:
    """Renders one camera: the static background once, then the dynamic objects per frame."""

    def __init__(self, room: Room3D, cam: PinholeCamera, supersample: int):
        self.room, self.cam, self.S = room, cam, supersample
        w, h = cam.intrinsics.width, cam.intrinsics.height
        self.w, self.h = w, h
        offs = (np.arange(supersample) + 0.5) / supersample - 0.5
        self.sub = np.array([(du, dv) for dv in offs for du in offs])  # (S*S, 2)
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        n = supersample * supersample
        # Every sub-pixel ray and its static depth, kept so frames only trace the moving objects.
        self.ray_dirs = np.empty((h * w * n, 3))
        self.static_depth = np.empty(h * w * n)
        rows = []
        for r0 in range(0, h, 16):  # bands keep the temporaries small
            pix = np.column_stack([uu[r0:r0 + 16].ravel(), vv[r0:r0 + 16].ravel()])
            d = self._rays(pix)
            t, col = self.room.trace(cam.centre, d)
            sl = slice(r0 * w * n, r0 * w * n + len(d))
            self.ray_dirs[sl], self.static_depth[sl] = d, t
            rows.append(col.reshape(len(pix), -1, 3).mean(1).reshape(-1, w, 3))
        self.background = np.concatenate(rows).astype(np.float32)  # float BGR, before vignetting
        cx, cy = cam.intrinsics.cx, cam.intrinsics.cy
        r2 = ((uu - cx) ** 2 + (vv - cy) ** 2) / (cx * cx + cy * cy)
        self.vignette = (1.0 - 0.22 * r2).astype(np.float32)

    def _rays(self, pix: np.ndarray) -> np.ndarray:
        uv = (pix[:, None, :] + self.sub[None]).reshape(-1, 2)
        return self.cam.rays(uv)

    def render(self, objects: Sequence, bboxes: Sequence[np.ndarray]) -> np.ndarray:
        """Float BGR image (before noise) with `objects` drawn over the background."""
        img = self.background.copy()
        mask = np.zeros((self.h, self.w), bool)
        for pts in bboxes:
            box = self._bbox(pts)
            if box is not None:
                u0, v0, u1, v1 = box
                mask[v0:v1, u0:u1] = True
        vs, us = np.nonzero(mask)
        if len(us):
            n = self.S * self.S
            rays = ((vs * self.w + us)[:, None] * n + np.arange(n)[None]).ravel()
            d = self.ray_dirs[rays]
            t_static = self.static_depth[rays]
            t_obj, col = trace_objects(self.cam.centre, d, objects)
            cover = (t_obj < t_static).reshape(-1, n)
            frac = cover.mean(1)
            obj_col = (col.reshape(-1, n, 3) * cover[..., None]).sum(1) / np.maximum(cover.sum(1), 1)[:, None]
            bg = img[vs, us]
            img[vs, us] = bg * (1 - frac[:, None]) + obj_col * frac[:, None]
        return img * self.vignette[..., None]

    def _bbox(self, pts: np.ndarray):
        uv, depth = self.cam.project(pts)
        if (depth <= 1e-6).all():
            return None
        if (depth <= 1e-6).any():
            return 0, 0, self.w, self.h
        u0, v0 = np.floor(uv.min(0)).astype(int) - 3
        u1, v1 = np.ceil(uv.max(0)).astype(int) + 4
        u0, v0 = max(u0, 0), max(v0, 0)
        u1, v1 = min(u1, self.w), min(v1, self.h)
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, v0, u1, v1


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def tripod_objects(xy: np.ndarray, opts: RenderOptions, m: float, leg_angle: float) -> tuple[list, np.ndarray]:
    """The target: a green sphere on a thin dark tripod; and the corners of its bounding box."""
    r = opts.marker_diameter / 2 * m
    zc = opts.marker_height * m
    leg_top = 0.28 * m
    foot = 0.16 * m
    grey = (48, 48, 52)
    objs: list = [Sphere(np.array([xy[0], xy[1], zc]), r, TARGET_BGR),
                  Rod(np.array([xy[0], xy[1], 0.02 * m]), np.array([xy[0], xy[1], zc - 0.6 * r]), 0.009 * m, grey)]
    for k in range(3):
        a = leg_angle + 2 * math.pi * k / 3
        objs.append(Rod(np.array([xy[0], xy[1], leg_top]),
                        np.array([xy[0] + foot * math.cos(a), xy[1] + foot * math.sin(a), 0.0]), 0.007 * m, grey))
    lo = np.array([xy[0] - foot, xy[1] - foot, 0.0])
    hi = np.array([xy[0] + foot, xy[1] + foot, zc + r])
    return objs, _box_corners(lo, hi)


# No greens, teals, yellows or near-blacks (see the wall palette).
SHIRTS = ((70, 70, 170), (160, 100, 70), (60, 120, 210), (140, 80, 140), (210, 210, 210), (100, 100, 100),
          (90, 115, 150), (150, 110, 200), (110, 80, 180))
TROUSERS = ((100, 75, 60), (85, 85, 85), (100, 90, 80), (130, 90, 60))
SKIN = ((120, 150, 200), (80, 110, 160), (60, 80, 120))


def person_objects(xy: np.ndarray, diameter: float, height: float, look: tuple[int, int, int],
                   m: float) -> tuple[list, np.ndarray]:
    head_r = 0.11 * m
    top = height - 2 * head_r
    col = Column(np.asarray(xy, float), diameter / 2, top,
                 ((0.85 * m, TROUSERS[look[1] % len(TROUSERS)]), (top, SHIRTS[look[0] % len(SHIRTS)])))
    head = Sphere(np.array([xy[0], xy[1], height - head_r]), head_r, SKIN[look[2] % len(SKIN)])
    r = diameter / 2
    return [col, head], _box_corners(np.array([xy[0] - r, xy[1] - r, 0.0]), np.array([xy[0] + r, xy[1] + r, height]))


def people_paths(scene: Scene, n_people: int, n_frames: int, fps: float, speed: float, diameter: float,
                 rng: np.random.Generator) -> np.ndarray:
    """(F, M, 2) smooth random-waypoint walks inside the room."""
    out = np.zeros((n_frames, n_people, 2))
    margin = diameter
    for k in range(n_people):
        def waypoint():
            while True:
                p = rng.uniform(scene.room.boundary.min(0), scene.room.boundary.max(0))
                if _inside_with_margin(scene, p, margin):
                    return p
        pos, goal = waypoint(), waypoint()
        v = speed * rng.uniform(0.7, 1.2) / fps
        for f in range(n_frames):
            delta = goal - pos
            dist = float(np.linalg.norm(delta))
            if dist < v:
                pos, goal = goal, waypoint()
            else:
                pos = pos + delta / dist * v
            out[f, k] = pos
    return out


def sigma_v(sigma_o: float, zeta: float, d: np.ndarray) -> np.ndarray:
    """The paper's measurement noise std: sqrt(sigma_o^2 + zeta d^2) at distance d."""
    return np.sqrt(sigma_o ** 2 + zeta * np.asarray(d) ** 2)


def render_session(out: str | Path, scene: Scene, plan: Plan, *, seed: int = 0, people: int = 0,
                   opts: RenderOptions = RenderOptions(), recorded_scene: Scene | None = None,
                   meta: dict | None = None, progress: bool = True,
                   only_cameras: Sequence[str] | None = None) -> Session:
    """Render `plan` through `scene`'s cameras into a session folder at `out`.

    `scene` is the truth the pixels are rendered from. `recorded_scene` (e.g. a nominal scene for
    a calibration session) is what the session's scene.toml says; when given, the truth is
    written beside it as truth.toml. `only_cameras` renders a subset whose videos are
    byte-identical to the same cameras of the full session (random streams are per camera).
    """
    out = Path(out)
    # Render exactly what the written scene file says (its numbers are rounded when written).
    scene = parse_scene(scene_to_toml(complete_scene(scene, opts)), scene.source)
    if recorded_scene is not None:
        recorded_scene = parse_scene(scene_to_toml(recorded_scene), recorded_scene.source)
    m = METRES[scene.units]
    F = len(plan.frame_placement)
    C = len(scene.cameras)
    cams = [pinhole(c) for c in scene.cameras]
    real = tuple(range(len(scene.static_occluders))) if opts.render_static_occluders else ()
    boxes = [Box(scene.static_occluders[i].polygon, scene.static_occluders[i].height or opts.ceiling * m,
                 (92, 100, 118)) for i in real]
    room = Room3D(scene, opts, seed, boxes)

    # Injected measurement noise: an offset along each camera's a_i (the paper's v_i).
    offsets = np.zeros((F, C))
    if opts.noise_sigma_o > 0 or opts.noise_zeta > 0:
        g = np.random.default_rng((seed, 2))
        z = g.standard_normal((F, C))
        for j, c in enumerate(scene.cameras):
            d = np.linalg.norm(plan.positions - c.position, axis=1)
            offsets[:, j] = np.where(np.isfinite(d), z[:, j] * sigma_v(opts.noise_sigma_o, opts.noise_zeta,
                                                                         np.nan_to_num(d)), 0.0)
    diameter = opts.person_diameter * m if opts.person_diameter else (
        scene.moving_occluders.diameter if scene.moving_occluders.diameter > 0 else 0.3 * m)
    walkers = people_paths(scene, people, F, opts.fps, opts.person_speed * m, diameter,
                           np.random.default_rng((seed, 3))) if people else np.zeros((F, 0, 2))
    looks = np.random.default_rng((seed, 4)).integers(0, 1000, (people, 3))
    leg_angles = np.random.default_rng((seed, 5)).uniform(0, 2 * math.pi, max(len(plan.placements), 1))

    chosen = [j for j, c in enumerate(scene.cameras) if only_cameras is None or c.id in only_cameras]
    if only_cameras is not None and len(chosen) != len(set(only_cameras)):
        raise UserError(f"unknown camera in {list(only_cameras)}", source=scene.source, field="cameras")
    noisy = bool(offsets.any())
    gt = GroundTruth(plan.positions, plan.frame_placement, plan.placements, opts.marker_height * m,
                     opts.marker_diameter * m,
                     opts.noise_sigma_o if noisy else None, opts.noise_zeta if noisy else None,
                     offsets[:, chosen] if noisy else None,
                     tuple(Person(walkers[:, k].copy(), diameter, opts.person_height * m) for k in range(people)),
                     real)
    written_scene = recorded_scene if recorded_scene is not None else scene
    meta = dict(meta or {})
    meta.setdefault("generator", "recordings.synth")
    meta.setdefault("seed", seed)
    ts = np.arange(F) / opts.fps
    with SessionWriter(out, fps=opts.fps, kind=plan.kind, scene=written_scene, quality=opts.quality,
                       sync_every_frames=None, sync_every_seconds=None, meta=meta) as w:
        if recorded_scene is not None:
            save_scene(scene, out / TRUTH_FILE, header="the true scene this session was rendered from")
        w.set_ground_truth(gt)
        bar = _progress(len(chosen) * F, progress, f"render {out.name}")
        for j, (cam, pc) in enumerate(zip(scene.cameras, cams)):
            if j not in chosen:
                continue
            rend = CameraRenderer(room, pc, opts.supersample)
            w.add_camera(cam.id, pc.intrinsics.width, pc.intrinsics.height)
            noise_rng = np.random.default_rng((seed, 1, j))
            clean = np.clip(np.rint(rend.background * rend.vignette[..., None]), 0, 255).astype(np.uint8)
            w.set_background(cam.id, clean, jpeg_quality=95)  # a clean plate, as averaging many frames gives
            gains = 1.0 + opts.flicker * (np.random.default_rng((seed, 6, j)).standard_normal(F)
                                          + 0.8 * np.sin(2 * np.pi * ts * 0.37 + j))
            for f in range(F):
                objects, bboxes = [], []
                if np.isfinite(plan.positions[f]).all():
                    xy = plan.positions[f] + offsets[f, j] * cam.a
                    pi = plan.frame_placement[f]
                    ob, bb = tripod_objects(xy, opts, m, float(leg_angles[pi if pi >= 0 else 0]))
                    objects += ob
                    bboxes.append(bb)
                for k in range(people):
                    ob, bb = person_objects(walkers[f, k], diameter, opts.person_height * m, tuple(looks[k]), m)
                    objects += ob
                    bboxes.append(bb)
                img = rend.render(objects, bboxes) if objects else rend.background * rend.vignette[..., None]
                w.write(cam.id, _finish(img, noise_rng, opts, gains[f]), float(ts[f]))
                bar.update(1)
        bar.close()
    return load_session(out)


def _finish(img: np.ndarray, rng: np.random.Generator, opts: RenderOptions, gain: float) -> np.ndarray:
    """Exposure gain, shot + read noise, 8-bit quantisation."""
    x = img * np.float32(gain)
    sigma = np.sqrt(opts.sensor_noise ** 2 + np.maximum(x, 0) / 90.0).astype(np.float32)
    x = x + sigma * rng.standard_normal(x.shape, dtype=np.float32)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def _progress(total: int, enabled: bool, desc: str):
    try:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="frame", disable=not (enabled and sys.stderr.isatty()),
                    file=sys.stderr)
    except ImportError:  # pragma: no cover
        class _Nop:
            def update(self, n): ...
            def close(self): ...
        return _Nop()


# ---------------------------------------------------------------------------- ground truth views


@dataclass(frozen=True)
class TargetViews:
    """Per frame (F) and camera (C, in session order): where the target's centre projects."""

    column: np.ndarray  # (F, C) ideal column (px, distorted image) of the marker as rendered (with offsets)
    row: np.ndarray  # (F, C)
    column_noiseless: np.ndarray  # (F, C) the same without the injected measurement offsets
    in_view: np.ndarray  # (F, C) bool: the whole marker is inside the image, in front of the camera
    unoccluded: np.ndarray  # (F, C) bool: no person or real box hides any part of the marker
    radius_px: np.ndarray  # (F, C) apparent marker radius

    @property
    def visible(self) -> np.ndarray:
        return self.in_view & self.unoccluded


def true_scene(session: Session) -> Scene:
    """The scene the pixels came from: truth.toml when the session has one, else its own scene."""
    truth = session.path / TRUTH_FILE
    if truth.is_file():
        return load_scene(truth)
    if session.scene is None:
        raise UserError("the session has no scene", source=str(session.path / "session.toml"), field="scene")
    return session.scene


def target_views(session: Session, scene: Scene | None = None) -> TargetViews:
    gt = session.ground_truth
    if gt is None or gt.marker_height is None:
        raise UserError("the session has no ground truth with a marker height",
                        source=str(session.path / "session.toml"), field="ground_truth")
    opts = RenderOptions()
    scene = complete_scene(scene or true_scene(session), opts)
    m = METRES[scene.units]
    F, C = gt.n_frames, len(session.cameras)
    col = np.full((F, C), np.nan)
    row = np.full((F, C), np.nan)
    col0 = np.full((F, C), np.nan)
    rad = np.full((F, C), np.nan)
    in_view = np.zeros((F, C), bool)
    unocc = np.zeros((F, C), bool)
    idx = np.flatnonzero(np.isfinite(gt.positions).all(1))
    if not len(idx):
        return TargetViews(col, row, col0, in_view, unocc, rad)
    boxes = [Box(scene.static_occluders[i].polygon, scene.static_occluders[i].height or opts.ceiling * m, (0, 0, 0))
             for i in gt.real_static_occluders]
    marker_r = (gt.marker_diameter or opts.marker_diameter * m) / 2
    pts0 = np.column_stack([gt.positions, np.full(F, gt.marker_height)])
    people_at = {f: [o for p in gt.people if np.isfinite(p.positions[f]).all()
                     for o in person_objects(p.positions[f], p.diameter, p.height, (0, 0, 0), m)[0]] for f in idx}
    for j, rec in enumerate(session.cameras):
        cam = next(c for c in scene.cameras if c.id == rec.camera_id)
        pc = pinhole(cam)
        off = gt.offsets[:, j] if gt.offsets is not None else np.zeros(F)
        xy = gt.positions + off[:, None] * cam.a
        pts = np.column_stack([xy, np.full(F, gt.marker_height)])
        uv, depth = pc.project(pts[idx])
        uv0, _ = pc.project(pts0[idx])
        col[idx, j], row[idx, j], col0[idx, j] = uv[:, 0], uv[:, 1], uv0[:, 0]
        r_px = pc.intrinsics.fx * marker_r / np.maximum(depth, 1e-9)
        rad[idx, j] = r_px
        W, H = pc.intrinsics.width, pc.intrinsics.height
        in_view[idx, j] = ((depth > marker_r) & (uv[:, 0] - r_px >= 0) & (uv[:, 0] + r_px <= W - 1)
                           & (uv[:, 1] - r_px >= 0) & (uv[:, 1] + r_px <= H - 1))
        for f in idx:
            unocc[f, j] = not _marker_hidden(pc.centre, pts[f], marker_r, people_at[f], boxes)
    return TargetViews(col, row, col0, in_view, unocc, rad)


def _marker_hidden(o: np.ndarray, centre: np.ndarray, r: float, objects: list, boxes: list) -> bool:
    """True when any of 9 points on the marker's silhouette is hidden from the camera centre."""
    if not objects and not boxes:
        return False
    v = centre - o
    dist = float(np.linalg.norm(v))
    v /= dist
    e1 = np.cross(v, [0.0, 0.0, 1.0])
    e1 /= max(np.linalg.norm(e1), 1e-12)
    e2 = np.cross(v, e1)
    ang = np.arange(8) * np.pi / 4
    samples = np.vstack([centre, centre + r * (np.outer(np.cos(ang), e1) + np.outer(np.sin(ang), e2))])
    d = samples - o
    reach = np.linalg.norm(d, axis=1)
    d /= reach[:, None]
    t = np.full(len(d), np.inf)
    if objects:
        t = np.minimum(t, trace_objects(o, d, objects)[0])
    for b in boxes:
        t = np.minimum(t, _ray_box(o, d, b)[0])
    return bool((t < reach - r).any())


# ---------------------------------------------------------------------------- CLI


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w < 16 or h < 16:
            raise ValueError
        return w, h
    except ValueError:
        raise UserError(f"expected WIDTHxHEIGHT (at least 16x16), got {text!r}", source="--size") from None


def _pair(text: str, flag: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
        if a < 0 or b < 0 or not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError
        return a, b
    except ValueError:
        raise UserError(f"expected two numbers >= 0 like 1.0,0.0012, got {text!r}", source=flag) from None


def read_points(path: str, columns: int) -> np.ndarray:
    """A CSV of `columns` numbers per line (a header line and # comments are skipped)."""
    rows = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise UserError(f"cannot read ({exc.strerror})", source=path) from None
    for i, line in enumerate(lines):
        line = line.split("#")[0].strip()
        if not line:
            continue
        parts = [p for p in line.replace(",", " ").split()]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows:
                continue  # header
            raise UserError(f"line {i + 1}: not numbers: {line!r}", source=path) from None
        if len(vals) != columns or not all(math.isfinite(v) for v in vals):
            raise UserError(f"line {i + 1}: expected {columns} finite numbers, got {line!r}", source=path)
        rows.append(vals)
    if not rows:
        raise UserError("no points", source=path)
    return np.array(rows)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m recordings.synth", description=__doc__.split("\n\n")[0])
    p.add_argument("scene", help="scene file the session is rendered from")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--placements", type=int, metavar="N", help="N placements drawn from the scene's target prior")
    what.add_argument("--grid", metavar="NXxNY", help="calibration: the target at a grid of floor points")
    what.add_argument("--points", metavar="CSV", help="calibration: the target at these floor points (x,y per line)")
    what.add_argument("--trajectory", metavar="CSV", help="tracking: the target moves along t,x,y (s, scene units)")
    p.add_argument("--out", required=True, help="new session folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--people", type=int, default=0, help="people walking through the room (real occluders)")
    p.add_argument("--size", default="320x240", help="image size when the scene has no intrinsics")
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--quality", type=int, default=50, help="JPEG quality of the MJPG videos (1-100)")
    p.add_argument("--frames-per-placement", type=int, default=3)
    p.add_argument("--background-frames", type=int, default=10, help="empty-room frames at the start")
    p.add_argument("--repeat", type=int, default=1, help="calibration: visit the points this many times")
    p.add_argument("--margin", type=float, default=None, help="keep placements this far from walls (scene units)")
    p.add_argument("--noise", default="0,0", metavar="SIGMA_O,ZETA",
                   help="inject the paper's measurement noise (scene units, dimensionless)")
    p.add_argument("--marker-diameter", type=float, default=None, help="scene units (default 6 in)")
    p.add_argument("--marker-height", type=float, default=None, help="scene units (default 40 in)")
    p.add_argument("--no-static-occluders", action="store_true",
                   help="leave the scene's static occluders out of the pixels (virtual occluders)")
    p.add_argument("--record-scene", metavar="SCENE.toml",
                   help="write this (nominal) scene into the session and the rendered one as truth.toml")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scene = load_scene(args.scene)
    m = METRES[scene.units]
    sig, zeta = _pair(args.noise, "--noise")
    for flag, v, lo in (("--fps", args.fps, 1e-9), ("--frames-per-placement", args.frames_per_placement, 1),
                        ("--background-frames", args.background_frames, 0), ("--repeat", args.repeat, 1),
                        ("--people", args.people, 0)):
        if not v >= lo:
            raise UserError(f"must be >= {lo:g}, got {v}", source=flag)
    if not 1 <= args.quality <= 100:
        raise UserError(f"must be in 1..100, got {args.quality}", source="--quality")
    opts = RenderOptions(size=_size(args.size), fps=args.fps, quality=args.quality, noise_sigma_o=sig,
                         noise_zeta=zeta, render_static_occluders=not args.no_static_occluders)
    if args.marker_diameter is not None:
        opts = replace(opts, marker_diameter=args.marker_diameter / m)
    if args.marker_height is not None:
        opts = replace(opts, marker_height=args.marker_height / m)
    margin = args.margin if args.margin is not None else 0.3 * m
    rng = np.random.default_rng((args.seed, 8))
    if args.placements is not None:
        if args.placements < 1:
            raise UserError(f"must be >= 1, got {args.placements}", source="--placements")
        plan = placement_plan(prior_placements(scene, args.placements, rng, margin), args.frames_per_placement,
                              args.background_frames)
    elif args.trajectory:
        txy = read_points(args.trajectory, 3)
        if (np.diff(txy[:, 0]) <= 0).any():
            raise UserError("times must increase", source=args.trajectory)
        plan = trajectory_plan(txy[:, 0], txy[:, 1:], args.fps)
        plan = replace(plan, frame_placement=np.concatenate([np.full(args.background_frames, -1),
                                                             plan.frame_placement]),
                       positions=np.vstack([np.full((args.background_frames, 2), np.nan), plan.positions]))
    else:
        if args.grid:
            try:
                nx, ny = (int(v) for v in args.grid.lower().split("x"))
                if nx < 1 or ny < 1:
                    raise ValueError
            except ValueError:
                raise UserError(f"expected NXxNY like 6x5, got {args.grid!r}", source="--grid") from None
            pts = grid_points(scene, nx, ny, margin)
        else:
            pts = read_points(args.points, 2)
        inside = scene.room.contains(pts)
        if not inside.all():
            raise UserError(f"point {pts[~inside][0].tolist()} is outside the room", source=args.points or "--grid")
        pts = np.vstack([pts if r % 2 == 0 else pts[::-1] for r in range(args.repeat)])
        plan = placement_plan(pts, args.frames_per_placement, args.background_frames, kind="calibration")
    recorded = load_scene(args.record_scene) if args.record_scene else None
    if recorded is not None and set(recorded.camera_ids) != set(scene.camera_ids):
        raise UserError("must have the same camera ids as the rendered scene", source=args.record_scene)
    argv = list(argv if argv is not None else sys.argv[1:])
    if "--out" in argv:  # the recipe, without where it was written, so copies stay identical
        i = argv.index("--out")
        del argv[i:i + 2]
    cmd = "python -m recordings.synth " + " ".join(a for a in argv if not a.startswith("--out="))
    s = render_session(args.out, scene, plan, seed=args.seed, people=args.people, opts=opts,
                       recorded_scene=recorded, meta={"recipe": cmd})
    print(f"wrote {s.path}: {len(s.cameras)} cameras x {s.n_frames} frames ({s.kind})")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
