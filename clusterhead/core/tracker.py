"""Constant-velocity Kalman filter on the floor: it turns past estimates into the next tick's target prior.

The state is [x, y, vx, vy] (scene length units, units per second). The selector needs a Gaussian
prior for the target at the coming tick: `predict` gives it. The localizers already fuse that prior
with the measurements, so their output is a *posterior of the position* under this very prior; the
filter absorbs it with `absorb_posterior`, the exact Gaussian update for a measurement that depends
on the position only (no double counting of the prior, no pseudo-measurement inversion that breaks
down when a camera saw nothing). Before the first fix, and after the track is lost, the prior is the
scene's `[target]` prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.scene import METRES_PER_UNIT, GaussianPrior


@dataclass(frozen=True)
class TrackerConfig:
    """Tuning of the constant-velocity model.

    acceleration_std: white-acceleration noise (units/s^2): how fast the target may change speed.
    initial_speed_std: spread of the velocity before any motion has been seen (units/s).
    (The defaults are in inches; `for_units` gives the same physical values in any unit.)
    lost_after: seconds without an informative fix after which the track falls back to the scene prior.
    max_position_var: a predicted position variance beyond this (units^2, per axis) also means lost:
        the scene prior is then at least as informative.
    """

    acceleration_std: float = 20.0
    initial_speed_std: float = 10.0
    lost_after: float = 5.0
    max_position_var: float | None = None

    @staticmethod
    def for_units(units: str) -> "TrackerConfig":
        """Defaults for a walking-pace target (0.5 m/s² acceleration, 0.25 m/s initial speed
        spread) in the scene's length unit."""
        per_metre = 1.0 / METRES_PER_UNIT[units]
        return TrackerConfig(acceleration_std=0.5 * per_metre, initial_speed_std=0.25 * per_metre)


@dataclass(frozen=True)
class TrackState:
    mean: np.ndarray  # (4,) [x, y, vx, vy]
    cov: np.ndarray  # (4, 4)
    time: float  # seconds, the clock of the measurements' capture timestamps
    last_fix: float  # time of the last update that carried information

    @property
    def position(self) -> GaussianPrior:
        return GaussianPrior(self.mean[:2].copy(), _sym(self.cov[:2, :2]))


def _sym(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)


def transition(dt: float, acceleration_std: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the discrete white-noise-acceleration model over dt seconds."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    q1 = acceleration_std**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    q = np.zeros((4, 4))
    q[np.ix_([0, 2], [0, 2])] = q1
    q[np.ix_([1, 3], [1, 3])] = q1
    return f, q


def start(position: GaussianPrior, time: float, config: TrackerConfig) -> TrackState:
    """A track at rest at `position`, with unknown (zero-mean) velocity."""
    mean = np.concatenate([position.mean, [0.0, 0.0]])
    cov = np.zeros((4, 4))
    cov[:2, :2] = position.cov
    cov[2:, 2:] = np.eye(2) * config.initial_speed_std**2
    return TrackState(mean, cov, float(time), float(time))


def predict(state: TrackState, time: float, config: TrackerConfig) -> TrackState:
    """The state at `time` (never goes backwards: a stale time keeps the state)."""
    dt = max(0.0, float(time) - state.time)
    if dt == 0.0:
        return state
    f, q = transition(dt, config.acceleration_std)
    return TrackState(f @ state.mean, _sym(f @ state.cov @ f.T + q), float(time), state.last_fix)


def absorb_posterior(predicted: TrackState, posterior: GaussianPrior, informative: bool = True) -> TrackState:
    """Update with the localizer's position posterior N(m, P), computed under the prior `predicted.position`.

    For a likelihood of the position alone, the velocity given the position is unchanged, so with
    K = Σ_vp Σ_pp⁻¹: v̂ = v̄ + K (m − μ), Cov = [[P, P Kᵀ], [K P, Σ_vv − K Σ_pv + K P Kᵀ]].
    """
    s_pp = predicted.cov[:2, :2]
    s_vp = predicted.cov[2:, :2]
    gain = np.linalg.solve(s_pp, s_vp.T).T  # Σ_vp Σ_pp⁻¹
    p = _sym(np.asarray(posterior.cov, float))
    m = np.asarray(posterior.mean, float)
    mean = np.concatenate([m, predicted.mean[2:] + gain @ (m - predicted.mean[:2])])
    cov = np.empty((4, 4))
    cov[:2, :2] = p
    cov[:2, 2:] = p @ gain.T
    cov[2:, :2] = gain @ p
    cov[2:, 2:] = predicted.cov[2:, 2:] - gain @ predicted.cov[:2, 2:] + gain @ p @ gain.T
    return TrackState(mean, _sym(cov), predicted.time, predicted.time if informative else predicted.last_fix)


class Tracker:
    """The head's track of the target: a TrackState, or none before the first fix / after loss."""

    def __init__(self, scene_prior: GaussianPrior, config: TrackerConfig | None = None):
        self.scene_prior = scene_prior
        self.config = config or TrackerConfig()
        self.state: TrackState | None = None

    @property
    def tracking(self) -> bool:
        return self.state is not None

    def _lost(self, state: TrackState) -> bool:
        cfg = self.config
        if state.time - state.last_fix > cfg.lost_after:
            return True
        limit = cfg.max_position_var
        if limit is None:
            limit = float(np.max(np.linalg.eigvalsh(self.scene_prior.cov)))
        return float(np.max(np.linalg.eigvalsh(state.cov[:2, :2]))) > limit

    def prior(self, time: float) -> GaussianPrior:
        """The target prior for a tick at `time` (the scene prior when there is no track)."""
        if self.state is None:
            return self.scene_prior
        predicted = predict(self.state, time, self.config)
        if self._lost(predicted):
            self.state = None
            return self.scene_prior
        return predicted.position

    def update(self, time: float, posterior: GaussianPrior, informative: bool) -> None:
        """Absorb the tick's estimate (computed under `self.prior(time)`)."""
        if self.state is None:
            if informative:
                self.state = start(posterior, time, self.config)
            return
        predicted = predict(self.state, time, self.config)
        self.state = absorb_posterior(predicted, posterior, informative)

    def reset(self) -> None:
        self.state = None
