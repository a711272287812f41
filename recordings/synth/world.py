"""The 3-D world of a synthetic session and its ray casting: the room (floor, walls, ceiling, boxes)
and the moving objects (spheres, rods, columns); scene units, z up."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from camnet.scene import Scene
from camnet.polygons import point_in_polygon
from recordings.synth.options import METRES, RenderOptions
from recordings.synth.textures import ceiling_texture, floor_texture, wall_texture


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
        self.floor_tex = floor_texture(rng, self.hi - self.lo, self.texel, self.m)
        self.wall_tex = wall_texture(rng, float(self.edge_len.sum()), self.ceiling, self.texel, self.m)
        self.ceil_tex = ceiling_texture(rng, self.hi - self.lo, self.texel, self.m)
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
            tb, shade = ray_box(o, d, box)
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


def ray_box(o: np.ndarray, d: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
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
