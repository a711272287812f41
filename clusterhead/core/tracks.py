"""Several people tracked with stable ids: a constant-velocity Kalman filter per person, one
assignment per frame (scipy's Hungarian `linear_sum_assignment`) with gating, birth after
`birth_hits` detections in a row and death after `death_misses` frames without one (the scene's
`[people]`, camnet.scene_people). Pure: detections in, tracks out; the caller owns the clock.

The single colour-marked target keeps its own filter (clusterhead.core.tracker) and its paper path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from camnet.scene_people import PeopleModel

CHI2_2D_99 = 9.21
"""The 99 % quantile of the chi-square law with 2 degrees of freedom: the Mahalanobis gate."""
_FAR = 1e9  # the assignment cost of a gated-out pair


@dataclass(frozen=True)
class Detection:
    """One person found in one frame: floor position (scene units) and its covariance (units²)."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)


@dataclass
class PersonTrack:
    """One person's filter: state [x, y, vx, vy] (units, units/s) and its covariance."""

    id: int
    mean: np.ndarray  # (4,)
    cov: np.ndarray  # (4, 4)
    hits: int = 1  # detections in a row
    misses: int = 0  # frames in a row without one
    confirmed: bool = False
    detection: int | None = None  # the index of the detection it took in the last frame (None: missed)

    @property
    def position(self) -> np.ndarray:
        return self.mean[:2]

    @property
    def position_cov(self) -> np.ndarray:
        c = self.cov[:2, :2]
        return 0.5 * (c + c.T)


@dataclass
class MultiTracker:
    """Tracks of everyone, one `step` per frame."""

    model: PeopleModel
    tracks: list[PersonTrack] = field(default_factory=list)
    time: float | None = None
    next_id: int = 1
    association: str = "distance"  # the assignment's cost of a gated pair: "distance" or "mahalanobis"

    def step(self, time: float, detections: Sequence[Detection]) -> list[PersonTrack]:
        """Advance to `time` (s) and absorb that frame's detections; returns the confirmed tracks
        that were detected in this frame (the ones to report)."""
        dt = 0.0 if self.time is None else max(0.0, time - self.time)
        self.time = time
        for t in self.tracks:
            self._predict(t, dt)
        pairs, lone = self._associate(detections)
        for ti, di in pairs:
            self._update(self.tracks[ti], detections[di])
            self.tracks[ti].detection = di
        matched = {ti for ti, _ in pairs}
        survivors = []
        for i, t in enumerate(self.tracks):
            if i not in matched:
                t.detection = None
                t.misses += 1
                t.hits = 0
                if not t.confirmed or t.misses >= self.model.death_misses:
                    continue  # a tentative track dies at its first miss
            survivors.append(t)
        for di in lone:
            survivors.append(self._birth(detections[di]))
            survivors[-1].detection = di
        self.tracks = survivors
        return [t for t in self.tracks if t.confirmed and t.misses == 0]

    def prediction(self, track: PersonTrack, time: float) -> tuple[np.ndarray, np.ndarray]:
        """A track's position and its covariance predicted to `time` (s), the track left as it is."""
        ahead = PersonTrack(track.id, track.mean.copy(), track.cov.copy())
        self._predict(ahead, 0.0 if self.time is None else max(0.0, time - self.time))
        return ahead.position.copy(), ahead.position_cov

    def predicted(self, time: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every confirmed track's predicted floor position (mean, cov) at `time` (s), without
        advancing the tracker: the detector's priors for that frame (clusterhead.core.people)."""
        dt = 0.0 if self.time is None else max(0.0, time - self.time)
        out = []
        for t in self.tracks:
            if t.confirmed:
                ghost = PersonTrack(t.id, t.mean.copy(), t.cov.copy())
                self._predict(ghost, dt)
                out.append((ghost.position.copy(), ghost.position_cov.copy()))
        return out

    def _predict(self, t: PersonTrack, dt: float) -> None:
        f, q = self._motion(dt)
        t.mean = f @ t.mean
        t.cov = f @ t.cov @ f.T + q

    def _motion(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The constant-velocity transition and its white-acceleration noise over `dt` (s), kept for the last dt."""
        cached = getattr(self, "_motion_cache", None)
        if cached is not None and cached[0] == dt:
            return cached[1], cached[2]
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        q = self.model.accel_sigma ** 2 * np.array([[dt ** 4 / 4, 0, dt ** 3 / 2, 0], [0, dt ** 4 / 4, 0, dt ** 3 / 2],
                                                    [dt ** 3 / 2, 0, dt ** 2, 0], [0, dt ** 3 / 2, 0, dt ** 2]])
        self._motion_cache = (dt, f, q)
        return f, q

    def _associate(self, detections: Sequence[Detection]) -> tuple[list[tuple[int, int]], list[int]]:
        """Hungarian assignment among the allowed pairs: a pair is allowed when it is within the 99 %
        Mahalanobis gate or within `gate` (scene units) of the prediction. Its cost is the
        innovation's length (`association` "distance", the default) or its Mahalanobis distance²
        plus log det S ("mahalanobis"). On WILDTRACK's even half, whose annotated positions jump by
        up to 3 m in 1 s, the length gave IDF1 0.80 against 0.79: the filter's covariance does not
        know the jumps, and weighing by it lets a confident track take a neighbour's detection."""
        n_t, n_d = len(self.tracks), len(detections)
        if n_t == 0 or n_d == 0:
            return [], list(range(n_d))
        pos = np.array([t.position for t in self.tracks])  # (T, 2)
        pcov = np.array([t.position_cov for t in self.tracks])  # (T, 2, 2)
        dmean = np.array([d.mean for d in detections], float)  # (D, 2)
        dcov = np.array([d.cov for d in detections], float)  # (D, 2, 2)
        nu = dmean[None, :, :] - pos[:, None, :]  # (T, D, 2)
        s = pcov[:, None] + dcov[None, :]  # (T, D, 2, 2)
        det = s[..., 0, 0] * s[..., 1, 1] - s[..., 0, 1] * s[..., 1, 0]
        m2 = (s[..., 1, 1] * nu[..., 0] ** 2 - (s[..., 0, 1] + s[..., 1, 0]) * nu[..., 0] * nu[..., 1]
              + s[..., 0, 0] * nu[..., 1] ** 2) / det  # the Mahalanobis distance², the 2x2 inverse written out
        length = np.hypot(nu[..., 0], nu[..., 1])
        allowed = (m2 <= CHI2_2D_99) | (length <= self.model.gate)
        pair_cost = length if self.association == "distance" else m2 + np.log(det)
        cost = np.where(allowed, pair_cost, _FAR)
        rows, cols = linear_sum_assignment(cost)
        pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if cost[i, j] < _FAR]
        used = {j for _, j in pairs}
        return pairs, [j for j in range(n_d) if j not in used]

    def _update(self, t: PersonTrack, d: Detection) -> None:
        h = np.zeros((2, 4))
        h[0, 0] = h[1, 1] = 1.0
        s = h @ t.cov @ h.T + d.cov
        k = t.cov @ h.T @ np.linalg.inv(s)
        t.mean = t.mean + k @ (d.mean - t.position)
        t.cov = (np.eye(4) - k @ h) @ t.cov
        t.cov = 0.5 * (t.cov + t.cov.T)
        t.hits += 1
        t.misses = 0
        t.confirmed = t.confirmed or t.hits >= self.model.birth_hits

    def _birth(self, d: Detection) -> PersonTrack:
        """A new tentative track at a detection nobody claimed, at rest with a walker's speed spread
        (`speed_sigma`, per axis)."""
        cov = np.zeros((4, 4))
        cov[:2, :2] = d.cov
        cov[2, 2] = cov[3, 3] = self.model.speed_sigma ** 2
        track = PersonTrack(self.next_id, np.concatenate([d.mean, [0.0, 0.0]]), cov)
        track.confirmed = self.model.birth_hits <= 1
        self.next_id += 1
        return track
