"""What only the room decides: camera arrays, and the static visibility I_i(x) (limited FOV,
static occluders, walls), precomputed once per scene as a per-camera depth map over bearing.

Also the ground truth used by simulations: whether a camera really sees a point given the
static geometry and the positions of disc-shaped moving occluders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camnet.camera import floor_normal
from camnet.scene import Scene
from clusterhead.core.kernels import compiled

DEFAULT_BEARING_RESOLUTION = math.radians(0.02)


@dataclass(frozen=True)
class CameraArray:
    """The cameras of a scene as arrays (index i = scene.cameras[i])."""

    ids: tuple[str, ...]
    position: np.ndarray  # (N, 2)
    theta: np.ndarray  # (N,) radians
    fov: np.ndarray  # (N,) radians
    sigma_o: np.ndarray  # (N,)
    zeta: np.ndarray  # (N,)
    tilt: np.ndarray | None = None  # (N,) radians; None: all level
    roll: np.ndarray | None = None  # (N,) radians; None: none rolled

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def axis(self) -> np.ndarray:
        return np.column_stack([np.cos(self.theta), np.sin(self.theta)])

    @property
    def a(self) -> np.ndarray:
        """The paper's a_i (N, 2): [-sin θ_i, cos θ_i] for a camera without roll; a rolled camera's
        is `camnet.camera.PinholeCamera.floor_normal` (its image's leftward axis on the floor), the
        direction the localizers' z_i measure along (docs/math.md, "One camera geometry")."""
        cached = self.__dict__.get("_a")
        if cached is not None:  # asked for on every localization: made once (read-only, so never changed in place)
            return cached
        a = np.column_stack([-np.sin(self.theta), np.cos(self.theta)])
        if self.roll is not None and np.any(self.roll != 0.0):
            for i in np.flatnonzero(self.roll != 0.0):
                a[i] = floor_normal(float(self.theta[i]), float(self.tilt[i]), float(self.roll[i]))
        a.flags.writeable = False
        object.__setattr__(self, "_a", a)
        return a

    def noise_variance(self, point: np.ndarray) -> np.ndarray:
        """σ_v² = σ_o² + ζ·d², d the distance from each camera to `point` (the prior mean)."""
        d2 = ((self.position - point) ** 2).sum(axis=1)
        return self.sigma_o**2 + self.zeta * d2

    @staticmethod
    def from_scene(scene: Scene) -> "CameraArray":
        cams = scene.cameras
        return CameraArray(
            tuple(c.id for c in cams),
            np.array([c.position for c in cams], float).reshape(-1, 2),
            np.array([c.theta for c in cams], float),
            np.array([c.fov for c in cams], float),
            np.array([c.sigma_o for c in cams], float),
            np.array([c.zeta for c in cams], float),
            np.array([c.tilt for c in cams], float),
            np.array([c.roll for c in cams], float),
        )


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def scene_segments(scene: Scene) -> np.ndarray:
    """All line-of-sight blockers as segments (E, 2, 2): static occluder edges and walls."""
    polys = [o.polygon for o in scene.static_occluders]
    if scene.room.circle is None:
        polys.append(scene.room.boundary)  # walls block sight in a non-convex room
    return polygon_edges(polys)


def ray_segment_distance(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray,
                         min_t: float) -> np.ndarray:
    """Distance along each ray to the first segment it hits (inf if none); rays (R,2), segments (E,2,2).

    Hits closer than `min_t` are ignored so that a camera standing on a wall sees past it.
    """
    if len(segments) == 0:
        return np.full(len(origins), np.inf)
    p = segments[None, :, 0, :]
    e = segments[None, :, 1, :] - p
    o = origins[:, None, :]
    d = directions[:, None, :]
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    op = p - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (op[..., 0] * e[..., 1] - op[..., 1] * e[..., 0]) / denom
        s = (op[..., 0] * d[..., 1] - op[..., 1] * d[..., 0]) / denom
    hit = (np.abs(denom) > 1e-15) & (t > min_t) & (s >= 0.0) & (s <= 1.0)
    return np.where(hit, t, np.inf).min(axis=1)


def segments_cross(a0: np.ndarray, a1: np.ndarray, segments: np.ndarray, eps: float) -> np.ndarray:
    """Whether the segments a0→a1 (broadcast shape (..., 2)) cross any of `segments` (E, 2, 2).

    Touching within `eps` of the a0 end (a camera on a wall) does not count.
    """
    shape = np.broadcast_shapes(a0.shape, a1.shape)[:-1]
    if len(segments) == 0:
        return np.zeros(shape, bool)
    a0 = np.broadcast_to(a0, shape + (2,))[..., None, :]
    d = np.broadcast_to(a1, shape + (2,))[..., None, :] - a0
    p = segments[:, 0, :]
    e = segments[:, 1, :] - p
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    op = p - a0
    length = np.sqrt((d**2).sum(-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (op[..., 0] * e[..., 1] - op[..., 1] * e[..., 0]) / denom
        s = (op[..., 0] * d[..., 1] - op[..., 1] * d[..., 0]) / denom
    hit = (np.abs(denom) > 1e-15) & (t * length > eps) & (t <= 1.0) & (s >= 0.0) & (s <= 1.0)
    return hit.any(axis=-1)


class RoomModel:
    """The fixed part of the metric: cameras and a depth map of static blockers per camera.

    `static_visibility(points)` is the paper's I_i(x): inside the FOV and in front of the first
    static blocker along the bearing. The depth map is sampled at `bearing_resolution` over each
    camera's FOV, so a point's error is at most half a bin in bearing (0.01° by default).
    """

    def __init__(self, scene: Scene, bearing_resolution: float = DEFAULT_BEARING_RESOLUTION):
        self.scene = scene
        self.cameras = CameraArray.from_scene(scene)
        self.segments = scene_segments(scene)
        self.bearing_resolution = bearing_resolution
        scale = float(np.ptp(scene.room.boundary, axis=0).max())
        self.eps = 1e-9 * max(scale, 1.0)
        cams = self.cameras
        self.n_bins = np.maximum(1, np.ceil(cams.fov / bearing_resolution).astype(int))
        self.bin_width = cams.fov / self.n_bins
        offsets = np.concatenate([[0], np.cumsum(self.n_bins)])
        self.bin_offset = offsets[:-1]
        cam_of_bin = np.repeat(np.arange(cams.n), self.n_bins)
        local = np.arange(offsets[-1]) - self.bin_offset[cam_of_bin]
        bearing = cams.theta[cam_of_bin] - cams.fov[cam_of_bin] / 2 + (local + 0.5) * self.bin_width[cam_of_bin]
        dirs = np.column_stack([np.cos(bearing), np.sin(bearing)])
        depth = np.empty(offsets[-1])
        step = 4096
        for s in range(0, len(depth), step):
            sl = slice(s, s + step)
            depth[sl] = ray_segment_distance(cams.position[cam_of_bin[sl]], dirs[sl], self.segments, self.eps)
        self.depth = depth

    @classmethod
    def from_scene(cls, scene: Scene) -> "RoomModel":
        return cls(scene)

    @property
    def n(self) -> int:
        return self.cameras.n

    def static_visibility(self, points: np.ndarray, cams: np.ndarray | None = None) -> np.ndarray:
        """I_i(x) for cameras `cams` (default all) and points (L, 2): bool (n, L)."""
        idx = np.arange(self.n) if cams is None else np.asarray(cams, np.int64)
        c = self.cameras
        return _static_visibility(np.ascontiguousarray(points, float).reshape(-1, 2), np.ascontiguousarray(idx),
                                  c.position, c.theta, c.fov, self.bin_width, self.n_bins, self.bin_offset, self.depth,
                                  self.eps)

    def sees_region(self, center: np.ndarray, radius: float) -> np.ndarray:
        """Cameras whose FOV cone can reach a disc (a cheap superset test used for pruning)."""
        rel = center - self.cameras.position
        dist = np.linalg.norm(rel, axis=1)
        phi = np.abs(wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - self.cameras.theta))
        slack = np.arcsin(np.clip(radius / np.maximum(dist, 1e-300), 0.0, 1.0))
        return (dist <= radius) | (phi <= self.cameras.fov / 2 + slack)


@compiled
def _static_visibility(points, cams, position, theta, fov, bin_width, n_bins, bin_offset, depth, eps):
    """Compiled loop of RoomModel.static_visibility: FOV, then the depth map along the bearing."""
    out = np.zeros((cams.shape[0], points.shape[0]), np.bool_)
    for a in range(cams.shape[0]):
        i = cams[a]
        half = fov[i] / 2
        ax, ay = math.cos(theta[i]), math.sin(theta[i])
        for pt in range(points.shape[0]):
            rx, ry = points[pt, 0] - position[i, 0], points[pt, 1] - position[i, 1]
            along = ax * rx + ay * ry
            if along <= 0.0 and half < 0.5 * np.pi:  # behind the camera (FOV < 180°)
                continue
            phi = math.atan2(ax * ry - ay * rx, along)  # bearing off the optical axis
            if not abs(phi) <= half:
                continue
            dist = math.sqrt(rx * rx + ry * ry)
            b = min(max(int(math.floor((phi + half) / bin_width[i])), 0), n_bins[i] - 1) + bin_offset[i]
            out[a, pt] = dist < depth[b] and dist > eps
    return out


def polygon_edges(polygons) -> np.ndarray:
    """The edges of closed polygons as segments (E, 2, 2)."""
    polygons = list(polygons)
    if not polygons:
        return np.zeros((0, 2, 2))
    return np.concatenate([np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in polygons])


def discs_block(cam_pos: np.ndarray, targets: np.ndarray, discs: np.ndarray, diameter: float) -> np.ndarray:
    """Whether a disc comes within D/2 of the sight line from each camera to each target.

    cam_pos (C, 2), targets (T, 2), discs (T, M, 2) (the discs present when target t is seen);
    returns (T, C) bool.
    """
    if discs.size == 0 or diameter <= 0:
        return np.zeros((len(targets), len(cam_pos)), bool)
    rel = targets[:, None, :] - cam_pos[None, :, :]  # (T, C, 2)
    len2 = np.maximum((rel**2).sum(-1), 1e-300)
    oc = discs[:, None, :, :] - cam_pos[None, :, None, :]  # (T, C, M, 2)
    t = np.clip((oc * rel[:, :, None, :]).sum(-1) / len2[..., None], 0.0, 1.0)
    d2 = ((oc - t[..., None] * rel[:, :, None, :]) ** 2).sum(-1)
    return (d2 < (diameter / 2) ** 2).any(-1)


def true_visibility(room: RoomModel, targets: np.ndarray, occluders: np.ndarray, diameter: float,
                    cams: np.ndarray | None = None) -> np.ndarray:
    """Ground truth: which cameras see each target, with exact geometry (no depth map).

    targets (T, 2); occluders (T, M, 2) disc centres of diameter `diameter`; returns (T, n) bool.
    A camera sees a target when the target is in its FOV, the line of sight crosses no static
    blocker, and no disc comes within D/2 of the line of sight.
    """
    idx = np.arange(room.n) if cams is None else np.asarray(cams)
    pos = room.cameras.position[idx]
    rel = targets[:, None, :] - pos[None, :, :]  # (T, n, 2)
    phi = wrap_angle(np.arctan2(rel[..., 1], rel[..., 0]) - room.cameras.theta[idx])
    vis = np.abs(phi) <= room.cameras.fov[idx] / 2
    vis &= ~segments_cross(pos[None, :, :], targets[:, None, :], room.segments, room.eps)
    vis &= ~discs_block(pos, targets, occluders, diameter)
    return vis
