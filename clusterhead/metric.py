"""The selection metric: minimum MSE of the best linear estimate of the target position from the
measurements of a camera subset, with limited FOV, static and moving occluders (eqs. 1-7, with
eq. 3 corrected; derivation in docs/math.md).

With x~ = x - mu, y_i = eta_i a_i^T x~ and n_i = E[p_ii] sigma_i^2 (eta_i v_i is white noise):

    Sigma_xz[:, i] = E[p_ii(x) x~ x~^T] a_i                                   (B_i)
    Sigma_z[i, j]  = a_i^T E[p_ij(x) x~ x~^T] a_j - rho_i rho_j + [i = j] n_i,  rho_i = a_i^T E[p_ii(x) x~]
    MSE(S)         = Tr(Sigma_x - Sigma_xz,S Sigma_z,S^-1 Sigma_xz,S^T)

`Metric` holds everything one tick's priors decide; entries of Sigma_z between different cameras
are computed lazily, column by column, because the greedy selector needs only k columns.
Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clusterhead.geometry import RoomModel
from clusterhead.occlusion import (
    MODELS,
    OccluderPriors,
    cover_probability,
    lens_geometry,
    lens_probability,
    lens_upper_bound,
    mahalanobis_distance,
    stadium_probability,
)
from clusterhead.quadrature import DEFAULT_COARSE, DEFAULT_PAIR, DEFAULT_POINTS, place_pair_points, place_rule, unit_rule
from clusterhead.scene import GaussianPrior

_LOG_FLOOR = np.log(1e-12)
LENS_RESOLUTION = 1e-3  # lens probabilities below this are not computed


@dataclass(frozen=True)
class MetricConfig:
    occlusion_model: str = "exact"
    quadrature_points: int = DEFAULT_POINTS
    coarse_nodes: int = DEFAULT_COARSE  # 0: occluder factors at every quadrature point
    pair_nodes: int = DEFAULT_PAIR  # lattice of the pair corrections (<= coarse_nodes; 0: the coarse one)

    def __post_init__(self):
        if self.occlusion_model not in MODELS:
            raise ValueError(f"unknown occlusion model {self.occlusion_model!r}")


class Metric:
    """One tick's tables for MSE(S): all that the target and moving-occluder priors decide."""

    def __init__(self, room: RoomModel, target: GaussianPrior, occluders: OccluderPriors,
                 config: MetricConfig = MetricConfig()):
        self.room = room
        self.config = config
        self.target = target
        self.occluders = occluders
        self.sigma_x = np.asarray(target.cov, float)
        self.prior_trace = float(np.trace(self.sigma_x))
        cams = room.cameras
        n = cams.n
        rule = unit_rule(config.quadrature_points, config.coarse_nodes, config.pair_nodes)
        self.rule = rule
        points, offsets, coarse = place_rule(rule, np.asarray(target.mean, float), self.sigma_x)
        self.points, self.offsets, self.coarse = points, offsets, coarse
        self.noise_variance = cams.noise_variance(np.asarray(target.mean, float))

        # Prune cameras whose FOV cone cannot reach the prior's support.
        support = float(np.sqrt((offsets**2).sum(1)).max())
        reach = np.flatnonzero(room.sees_region(np.asarray(target.mean, float), float(support)))
        visible = room.static_visibility(points, reach)
        keep = visible.any(axis=1)
        self.active = reach[keep]  # global indices of cameras that can see the prior
        visible = visible[keep]
        pos = cams.position[self.active]

        # Moving-occluder factors on the coarse lattice, interpolated (in log) to the fine points.
        self.m = occluders.m
        if self.m:
            q = stadium_probability(pos[:, None, :], coarse[None, :, :], occluders, config.occlusion_model)
            vis_factor = np.exp(np.log(np.maximum(1.0 - q, 1e-12)).sum(-1) @ rule.interpolation.T)
            self._relevant = (q > 1e-12).any(axis=1)  # (n_active, M): s can block camera i
            # Pair corrections live on the coarser pair lattice (q interpolated there).
            pair_pts = place_pair_points(rule, np.asarray(target.mean, float), self.sigma_x)
            self.pair_points = pair_pts
            n_act, n_coarse, m_occ = q.shape
            on_pairs = rule.pair_from_coarse @ q.transpose(1, 0, 2).reshape(n_coarse, n_act * m_occ)
            on_pairs = on_pairs.reshape(len(pair_pts), n_act, m_occ).transpose(1, 0, 2)
            self._q = np.clip(on_pairs, 0.0, 1.0)  # (n_active, Lp, M)
            self._log_keep = np.log(np.maximum(1.0 - self._q, 1e-12))  # log(1 - q_i^s)
            if config.occlusion_model == "exact":
                self._cover = cover_probability(pair_pts, occluders)  # (Lp, M)
                self._mahalanobis = mahalanobis_distance(pair_pts, occluders)
                rel = pair_pts[None, :, :] - pos[:, None, :]
                self._length = np.sqrt((rel**2).sum(-1))  # (n_active, Lp)
                self._toward = -rel / np.maximum(self._length, 1e-300)[..., None]  # x -> camera
                self._relevant |= (self._cover > 1e-12).any(axis=0)[None, :]
        else:
            vis_factor = np.ones(visible.shape)

        w = rule.weights
        y = visible * vis_factor  # p_ii at the fine points (eq. 6)
        proj = offsets @ cams.a[self.active].T  # a_i^T x~, (L, n_active)
        self._g = y * proj.T  # p_ii a_i^T x~
        self._wg = self._g * w
        self.visibility_active = y @ w  # E[p_ii]
        mean_off = (y * w) @ offsets  # E[p_ii x~]  (n_active, 2)
        second = np.einsum("il,la,lb->iab", y * w, offsets, offsets)  # E[p_ii x~ x~^T]
        a = cams.a[self.active]
        self._rho = (mean_off * a).sum(-1)
        self._b = np.einsum("iab,ib->ia", second, a)
        self._kdiag = np.einsum("ia,ia->i", self._b, a) - self._rho**2 + self.visibility_active * \
            self.noise_variance[self.active]
        self._local = np.full(n, -1)
        self._local[self.active] = np.arange(len(self.active))
        self._columns: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ per-camera quantities

    @property
    def n(self) -> int:
        return self.room.n

    def visibility_probability(self) -> np.ndarray:
        """E_x[p_ii(x)] for every camera (0 for cameras that cannot see the prior)."""
        out = np.zeros(self.n)
        out[self.active] = self.visibility_active
        return out

    def _gather(self, values: np.ndarray, idx) -> np.ndarray:
        """values (n_active, ...) at scene indices idx; zeros for cameras that cannot see the prior."""
        loc = self._local[np.asarray(idx, int)]
        out = np.zeros((len(loc),) + values.shape[1:])
        ok = loc >= 0
        out[ok] = values[loc[ok]]
        return out

    def cross_covariance(self, idx) -> np.ndarray:
        """Sigma_xz columns B_i as rows (len(idx), 2)."""
        return self._gather(self._b, idx)

    def z_variance(self, idx) -> np.ndarray:
        return self._gather(self._kdiag, idx)

    def white_noise(self, idx) -> np.ndarray:
        """n_i = E[p_ii] sigma_i^2: the part of Var(z_i) no other measurement explains."""
        idx = np.asarray(idx, int)
        return self.visibility_probability()[idx] * self.noise_variance[idx]

    def z_mean_offset(self, idx) -> np.ndarray:
        """rho_i = E[z_i] - a_i^T mu (the visibility-weighted mean offset)."""
        return self._gather(self._rho, idx)

    # ------------------------------------------------------------------ Sigma_z entries

    def _column_active(self, j: int) -> np.ndarray:
        """Sigma_z[active, j] for an active local index j."""
        col = self._columns.get(j)
        if col is not None:
            return col
        g, wg = self._g, self._wg
        base = wg @ g[j]  # a_i^T E[p_ii p_jj x~ x~^T] a_j: visibilities as if independent
        if self.m:
            log_f = self._pair_log_factor(j)  # (n_active, Lc)
            rows = np.flatnonzero(np.abs(log_f).max(axis=1) > 1e-9)
            rows = rows[rows != j]
            if len(rows):
                f = np.exp(log_f[rows] @ self.rule.pair_interpolation.T)
                base[rows] = (wg[rows] * f) @ g[j]
        col = base - self._rho * self._rho[j]
        col[j] = self._kdiag[j]
        self._columns[j] = col
        return col

    def _pair_log_factor(self, j: int) -> np.ndarray:
        """log of p_ij / (p_ii p_jj) at the pair-lattice points for all active i, camera j (local).

        Only occluders that can block camera j (or cover the target) change the factor from 1.
        """
        relevant = self._relevant[j]
        out = np.zeros((len(self.active), len(self.pair_points)))
        if not relevant.any():
            return out
        q = self._q[:, :, relevant]
        qj = q[j][None]
        if self.config.occlusion_model == "paper":
            union = q + qj  # approximation (c)
        else:
            # P(s blocks both) = P(s covers x) + P(s in the lens); both <= min(q_i, q_j), so
            # the lens is needed only where s can block both cameras.
            both = np.broadcast_to(self._cover[None, :, relevant], q.shape).copy()
            lens = lens_geometry(self._toward, self._toward[j][None], np.minimum(self._length, self._length[j][None]),
                                 self.occluders.diameter / 2.0)
            occ = self._relevant_occluders(relevant)
            bound = lens_upper_bound(lens, self._mahalanobis[None, :, relevant], occ)
            ii, ll, ss = np.nonzero((bound > LENS_RESOLUTION) & (np.minimum(q, qj) > both + LENS_RESOLUTION))
            if len(ii):
                both[ii, ll, ss] += lens_probability(self.pair_points[ll], lens.take((ii, ll)), occ, ss)
            both = np.minimum(both, np.minimum(q, qj))
            union = q + qj - both
        joint = np.maximum(np.log(np.maximum(1.0 - union, 1e-12)), _LOG_FLOOR).sum(-1)
        out = joint - self._log_keep[:, :, relevant].sum(-1) - self._log_keep[j][None, :, relevant].sum(-1)
        out[np.abs(out) < 1e-12] = 0.0  # no denormals into the interpolation product
        return out

    def _relevant_occluders(self, mask: np.ndarray) -> OccluderPriors:
        o = self.occluders
        return OccluderPriors(o.means[mask], o.covs[mask], o.diameter)

    def z_covariance(self, idx) -> np.ndarray:
        """Sigma_z for cameras `idx` (global indices): (len(idx), len(idx))."""
        idx = np.asarray(idx, int)
        loc = self._local[idx]
        out = np.zeros((len(idx), len(idx)))
        ok = np.flatnonzero(loc >= 0)
        for a in ok:
            col = self._column_active(loc[a])
            out[ok, a] = col[loc[ok]]
        return 0.5 * (out + out.T)

    def z_column(self, j: int) -> np.ndarray:
        """Sigma_z[:, j] over all cameras (global); zeros where a camera cannot see the prior."""
        out = np.zeros(self.n)
        lj = self._local[j]
        if lj >= 0:
            out[self.active] = self._column_active(lj)
        return out

    # ------------------------------------------------------------------ the metric

    def posterior_covariance(self, subset) -> np.ndarray:
        """Sigma_x - Sigma_xz Sigma_z^-1 Sigma_xz^T for a subset (falls back to the prior)."""
        idx = np.asarray(list(subset), int)
        if len(idx) == 0:
            return self.sigma_x.copy()
        b = self.cross_covariance(idx)
        k = self.z_covariance(idx)
        gain = solve_psd(k, b)  # K^-1 B
        return self.sigma_x - b.T @ gain

    def mse(self, subset) -> float:
        return float(np.trace(self.posterior_covariance(subset)))


def solve_psd(k: np.ndarray, b: np.ndarray) -> np.ndarray:
    """K^-1 B for a PSD K that may be singular (cameras that never see the target): the
    minimum-norm solution, so a useless camera simply adds nothing."""
    scale = max(float(np.abs(np.diag(k)).max(initial=0.0)), 1e-300)
    try:
        chol = np.linalg.cholesky(k + np.eye(len(k)) * scale * 1e-13)
        return np.linalg.solve(chol.T, np.linalg.solve(chol, b))
    except np.linalg.LinAlgError:
        return np.linalg.pinv(k, rcond=1e-12, hermitian=True) @ b


def prepare_metric(room: RoomModel, target: GaussianPrior, occluder_priors, diameter: float,
                   config: MetricConfig = MetricConfig()) -> Metric:
    """Build one tick's metric from the priors (a list of GaussianPrior for the occluders)."""
    return Metric(room, target, OccluderPriors.from_priors(occluder_priors, diameter), config)


def information_form_mse(sigma_x: np.ndarray, a: np.ndarray, noise_variance: np.ndarray) -> float:
    """Tr((Sigma_x^-1 + sum a_i a_i^T / sigma_i^2)^-1): the metric with no occlusion at all."""
    info = np.linalg.inv(sigma_x) + (a.T / noise_variance) @ a
    return float(np.trace(np.linalg.inv(info)))
