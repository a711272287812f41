"""Rendering a session: each camera's static room once, then per frame the target on its tripod
and the walking people, camera effects (vignetting, flicker, noise) and MJPG, through
recordings.session.SessionWriter. All randomness comes from `default_rng((seed, stream, ...))`."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from camnet.camera import PinholeCamera
from camnet.conventions import TARGET_BGR
from camnet.errors import UserError
from camnet.scene import Scene, parse_scene, save_scene, scene_to_toml
from recordings.session import GroundTruth, Person, Session, SessionWriter, load_session
from recordings.synth.cameras import RAY_ITERATIONS, complete_scene, pinhole
from recordings.synth.options import METRES, TRUTH_FILE, RenderOptions
from recordings.synth.plans import FrameSchedule, inside_with_margin
from recordings.synth.world import Box, Column, Room3D, Rod, Sphere, trace_objects


class CameraRenderer:
    """Renders one camera: the static background once, then the dynamic objects per frame."""

    def __init__(self, room: Room3D, cam: PinholeCamera, size: tuple[int, int], supersample: int):
        """`size`: (width, height) of the image, pixels; `supersample` rays per pixel side."""
        self.room, self.cam, self.S = room, cam, supersample
        w, h = size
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
        cx, cy = cam.cx, cam.cy
        r2 = ((uu - cx) ** 2 + (vv - cy) ** 2) / (cx * cx + cy * cy)
        self.vignette = (1.0 - 0.22 * r2).astype(np.float32)

    def _rays(self, pix: np.ndarray) -> np.ndarray:
        uv = (pix[:, None, :] + self.sub[None]).reshape(-1, 2)
        return self.cam.rays(uv, iterations=RAY_ITERATIONS)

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


def marked_walker_objects(xy: np.ndarray, diameter: float, opts: RenderOptions, m: float) -> tuple[list, np.ndarray]:
    """The target as a walker: a person whose clothes carry the target colour in a band of
    `marked_band` m round `marker_height` (visible from every side, as a vest would be)."""
    objs, box = person_objects(xy, diameter, opts.person_height * m, (0, 0, 0), m)
    col = objs[0]
    lo, hi = (opts.marker_height - opts.marked_band / 2) * m, (opts.marker_height + opts.marked_band / 2) * m
    trousers, shirt = col.bands[0][1], col.bands[-1][1]
    bands = ((min(0.85 * m, lo), trousers), (lo, shirt), (hi, TARGET_BGR), (col.top, shirt))
    return [Column(col.xy, col.radius, col.top, bands), objs[1]], box


def people_paths(scene: Scene, n_people: int, n_frames: int, fps: float, speed: float, diameter: float,
                 rng: np.random.Generator) -> np.ndarray:
    """(F, M, 2) smooth random-waypoint walks inside the room."""
    out = np.zeros((n_frames, n_people, 2))
    margin = diameter
    for k in range(n_people):
        def waypoint():
            while True:
                p = rng.uniform(scene.room.boundary.min(0), scene.room.boundary.max(0))
                if inside_with_margin(scene, p, margin):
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


def person_diameter(scene: Scene, opts: RenderOptions) -> float:
    """The walkers' diameter (scene units): the option's, else the scene's moving occluders', else 0.3 m."""
    m = METRES[scene.units]
    return opts.person_diameter * m if opts.person_diameter else (
        scene.moving_occluders.diameter if scene.moving_occluders.diameter > 0 else 0.3 * m)


def walkers_plan(scene: Scene, walkers: int, n_frames: int, seed: int, opts: RenderOptions) -> FrameSchedule:
    """A session of `walkers` people with their own random-waypoint paths, the last of them the
    colour-marked target (render it with `marked_walker` and `people = walkers - 1`: the others are
    the first walkers - 1 paths of the same stream, `people_paths`, so every path is drawn alike)."""
    paths = people_paths(scene, walkers, n_frames, opts.fps, opts.person_speed * METRES[scene.units],
                         person_diameter(scene, opts), np.random.default_rng((seed, 3)))
    return FrameSchedule("tracking", np.zeros((0, 2)), np.full(n_frames, -1, np.int64), paths[:, -1].copy())


def sigma_v(sigma_o: float, zeta: float, d: np.ndarray) -> np.ndarray:
    """The paper's measurement noise std: sqrt(sigma_o^2 + zeta d^2) at distance d."""
    return np.sqrt(sigma_o ** 2 + zeta * np.asarray(d) ** 2)


def render_session(out: str | Path, scene: Scene, plan: FrameSchedule, *, seed: int = 0, people: int = 0,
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
    diameter = person_diameter(scene, opts)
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
    sizes = {scene.cameras[j].id: (scene.cameras[j].intrinsics.width, scene.cameras[j].intrinsics.height)
             for j in chosen}  # listed from the first session.toml on: an interrupted render still reads back
    with SessionWriter(out, fps=opts.fps, kind=plan.kind, scene=written_scene, quality=opts.quality,
                       sync_every_frames=None, sync_every_seconds=None, meta=meta, cameras=sizes) as w:
        if recorded_scene is not None:
            save_scene(scene, out / TRUTH_FILE, header="the true scene this session was rendered from")
        w.set_ground_truth(gt)
        bar = _progress(len(chosen) * F, progress, f"render {out.name}")
        for j, (cam, pc) in enumerate(zip(scene.cameras, cams)):
            if j not in chosen:
                continue
            rend = CameraRenderer(room, pc, sizes[cam.id], opts.supersample)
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
                    ob, bb = (marked_walker_objects(xy, diameter, opts, m) if opts.marked_walker else
                              tripod_objects(xy, opts, m, float(leg_angles[pi if pi >= 0 else 0])))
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
    return tqdm(total=total, desc=desc, unit="frame", disable=not (enabled and sys.stderr.isatty()), file=sys.stderr)
