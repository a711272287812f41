"""The selection metric: minimum MSE of the best linear estimate of the target position from the
measurements of a camera subset, with limited FOV, static and moving occluders (eqs. 1-7, with
eq. 3 corrected; derivation in docs/math.md).

With x~ = x - mu, y_i = eta_i a_i^T x~ and n_i = E[p_ii] sigma_i^2 (eta_i v_i is white noise):

    Sigma_xz[:, i] = E[p_ii(x) x~ x~^T] a_i                                   (B_i)
    Sigma_z[i, j]  = a_i^T E[p_ij(x) x~ x~^T] a_j - rho_i rho_j + [i = j] n_i,  rho_i = a_i^T E[p_ii(x) x~]
    MSE(S)         = Tr(Sigma_x - Sigma_xz,S Sigma_z,S^-1 Sigma_xz,S^T)

`Metric` holds everything one tick's priors decide; entries of Sigma_z between different cameras
are computed lazily, column by column, because the greedy selector needs only k columns.
Pure numpy and compiled loops (numba); no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from clusterhead.core.geometry import RoomModel
from clusterhead.core.occlusion import (
    MODELS,
    OccluderTables,
    camera_stadium_probability,
    cover_probability,
    mahalanobis_distance,
    pair_log_factor,
    sight_angles,
)
from clusterhead.core.quadrature import (
    DEFAULT_COARSE,
    DEFAULT_PAIR,
    DEFAULT_POINTS,
    RADIUS,
    place_pair_points,
    place_rule,
    prior_sqrt,
    unit_rule,
)
from camnet.scene import GaussianPrior



@dataclass(frozen=True)
class MetricConfig:
    occlusion_model: str = "exact"
    quadrature_points: int = DEFAULT_POINTS
    coarse_nodes: int = DEFAULT_COARSE  # 0: occluder factors at every quadrature point
    pair_nodes: int = DEFAULT_PAIR  # lattice of the pair corrections (<= coarse_nodes; 0: the coarse one)
    adaptive_lattice: bool = True  # fewer lattice nodes for a prior small against the occluders' spread

    def lattices(self, sigma_x: np.ndarray, occluders: OccluderTables) -> tuple[int, int]:
        """Coarse and pair lattice nodes per axis for this tick. The occluder factors vary in x on
        the scale L of the occluders' smallest standard deviation, so a prior whose support radius
        R is not much larger than L needs fewer nodes: 2 ceil(R / L) + 3 (at least 5, at most
        `coarse_nodes`), pairs about half (docs/math.md section 3)."""
        if not self.adaptive_lattice or self.coarse_nodes <= 0 or occluders.m == 0:
            return self.coarse_nodes, self.pair_nodes
        support = RADIUS * math.sqrt(max(float(np.linalg.eigvalsh(sigma_x)[-1]), 0.0))
        spread = float(occluders.min_std.min())
        coarse = self.coarse_nodes if spread <= 0 else int(min(self.coarse_nodes,
                                                                max(5, 2 * math.ceil(support / spread) + 3)))
        pair = self.pair_nodes if self.pair_nodes <= 0 else int(min(self.pair_nodes, max(3, (coarse + 1) // 2)))
        return coarse, pair

    def __post_init__(self):
        if self.occlusion_model not in MODELS:
            raise ValueError(f"unknown occlusion model {self.occlusion_model!r}")


class Metric:
    """One tick's tables for MSE(S): all that the target and moving-occluder priors decide."""

    def __init__(self, room: RoomModel, target: GaussianPrior, occluders: OccluderTables,
                 config: MetricConfig = MetricConfig()):
        self.room = room
        self.config = config
        self.target = target
        self.occluders = occluders
        self.sigma_x = np.asarray(target.cov, float)
        self.prior_trace = float(np.trace(self.sigma_x))
        cams = room.cameras
        n = cams.n
        rule = unit_rule(config.quadrature_points, *config.lattices(self.sigma_x, occluders))
        self.rule = rule
        root = prior_sqrt(self.sigma_x)
        points, offsets, coarse = place_rule(rule, np.asarray(target.mean, float), self.sigma_x, root)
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
            # q only where it can matter: coarse nodes that some fine point camera i sees
            # interpolates from, directly or through the pair lattice (elsewhere p_ii = 0).
            needed = _needed_coarse_nodes(visible, rule.fine_from_coarse.index, rule.fine_from_coarse.weight,
                                          rule.fine_from_pair.index, rule.fine_from_pair.weight,
                                          rule.pair_stencil.index, rule.pair_stencil.weight, len(coarse))
            q = camera_stadium_probability(pos, coarse, occluders, config.occlusion_model, needed)
            # p_ii's occluder factor at the fine points; q and 1 - q on the coarser pair
            # lattice, where the pair corrections live; whether s can block camera i at all.
            fine, pairs = rule.fine_from_coarse, rule.pair_stencil
            vis_factor, self._q, self._keep, self._relevant = _occluder_tables(
                q, fine.index, fine.weight, pairs.index, pairs.weight)
            pair_pts = place_pair_points(rule, np.asarray(target.mean, float), self.sigma_x, root)
            self.pair_points = pair_pts
            if config.occlusion_model == "exact":
                self._cover = cover_probability(pair_pts, occluders)  # (Lp, M)
                self._mahalanobis = mahalanobis_distance(pair_pts, occluders)
                rel = pair_pts[None, :, :] - pos[:, None, :]
                self._length = np.sqrt((rel**2).sum(-1))  # (n_active, Lp)
                self._toward = -rel / np.maximum(self._length, 1e-300)[..., None]  # x -> camera
                self._sight_angle = sight_angles(self._length, occluders.diameter / 2.0)
                self._relevant |= (self._cover > 1e-12).any(axis=0)[None, :]
        else:
            vis_factor = np.ones(visible.shape)

        a = np.ascontiguousarray(cams.a[self.active])
        # p_ii at the fine points (eq. 6) and the per-camera moments, in one compiled pass:
        # g = p_ii a_i^T x~, E[p_ii], E[p_ii x~], E[p_ii x~ x~^T].
        self._g, self._wg, self.visibility_active, moments = _camera_moments(
            visible, vis_factor, offsets, a, rule.weights)
        mean_off, sxx, sxy, syy = moments[:, :2], moments[:, 2], moments[:, 3], moments[:, 4]
        self._rho = (mean_off * a).sum(-1)
        self._b = np.column_stack([sxx * a[:, 0] + sxy * a[:, 1], sxy * a[:, 0] + syy * a[:, 1]])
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
        # Entries with cameras whose columns are already known: Sigma_z is symmetric.
        known = np.zeros(len(self.active), bool)
        known[list(self._columns)] = True
        base = wg @ g[j]  # a_i^T E[p_ii p_jj x~ x~^T] a_j: visibilities as if independent
        if self.m:
            log_f = self._pair_log_factor(j, known)  # (n_active, Lp)
            stencil = self.rule.fine_from_pair
            _apply_pair_factors(base, log_f, wg, g[j], stencil.index, stencil.weight, j)
        col = base - self._rho * self._rho[j]
        for c, other in self._columns.items():
            col[c] = other[j]
        col[j] = self._kdiag[j]
        self._columns[j] = col
        return col

    def _pair_log_factor(self, j: int, skip: np.ndarray | None = None) -> np.ndarray:
        """log of p_ij / (p_ii p_jj) at the pair-lattice points for all active i, camera j (local);
        rows where `skip` is true are left 0.

        Only occluders that can block camera j (or cover the target) change the factor from 1.
        """
        relevant = np.flatnonzero(self._relevant[j])
        if len(relevant) == 0:
            return np.zeros((len(self.active), len(self.pair_points)))
        if self.config.occlusion_model == "paper":
            empty2, empty3 = np.zeros((0, 0)), np.zeros((0, 0, 0))
            return pair_log_factor(j, relevant, self._q, self._keep, empty2, empty2, empty2, empty2, empty3,
                                   self.pair_points, self.occluders, "paper", skip)
        return pair_log_factor(j, relevant, self._q, self._keep, self._cover, self._mahalanobis, self._length,
                               self._sight_angle, self._toward, self.pair_points, self.occluders, "exact", skip)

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


_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _exp_near_zero(e):
    """exp(e), by its Taylor polynomial where |e| < 1/32 (within 2 ulp; twice as fast)."""
    if abs(e) < 0.03125:
        return 1.0 + e * (1.0 + e * (0.5 + e * (1 / 6 + e * (1 / 24 + e * (1 / 120 + e * (1 / 720 + e / 5040))))))
    return math.exp(e)


@_jit
def _camera_moments(visible, factor, offsets, a, weights):
    """Per camera i (rows of `visible`, `factor`): g = p_ii a_i^T x~ and w g at the fine points,
    E[p_ii] and the moments (E[p_ii x~] (2), E[p_ii x~ x~^T] as xx, xy, yy), p_ii = visible * factor."""
    n, n_fine = visible.shape
    g = np.zeros((n, n_fine))
    wg = np.zeros((n, n_fine))
    vis = np.zeros(n)
    moments = np.zeros((n, 5))
    for i in range(n):
        a0, a1 = a[i, 0], a[i, 1]
        e = m0 = m1 = mxx = mxy = myy = 0.0
        for p in range(n_fine):
            if not visible[i, p]:
                continue
            ox, oy = offsets[p, 0], offsets[p, 1]
            y = factor[i, p]
            gp = y * (ox * a0 + oy * a1)
            g[i, p] = gp
            wg[i, p] = gp * weights[p]
            yw = y * weights[p]
            e += yw
            m0 += yw * ox
            m1 += yw * oy
            mxx += yw * ox * ox
            mxy += yw * ox * oy
            myy += yw * oy * oy
        vis[i] = e
        moments[i, 0], moments[i, 1], moments[i, 2], moments[i, 3], moments[i, 4] = m0, m1, mxx, mxy, myy
    return g, wg, vis, moments


@_jit
def _needed_coarse_nodes(visible, fine_index, fine_weight, pair_fine_index, pair_fine_weight, pair_index, pair_weight,
                         n_coarse):
    """(cameras, coarse nodes): whether a coarse node feeds a fine point the camera sees, directly
    or through a pair node (through the stencils' nonzero weights)."""
    n, n_fine = visible.shape
    needed = np.zeros((n, n_coarse), np.bool_)
    pair_needed = np.zeros(pair_index.shape[0], np.bool_)
    for i in range(n):
        pair_needed[:] = False
        for p in range(n_fine):
            if not visible[i, p]:
                continue
            for k in range(fine_index.shape[1]):
                if fine_weight[p, k] != 0.0:
                    needed[i, fine_index[p, k]] = True
            for k in range(pair_fine_index.shape[1]):
                if pair_fine_weight[p, k] != 0.0:
                    pair_needed[pair_fine_index[p, k]] = True
        for pair_node in range(pair_index.shape[0]):
            if pair_needed[pair_node]:
                for k in range(pair_index.shape[1]):
                    if pair_weight[pair_node, k] != 0.0:
                        needed[i, pair_index[pair_node, k]] = True
    return needed


@_jit
def _occluder_tables(q, fine_index, fine_weight, pair_index, pair_weight):  # noqa: C901 - one numba pass over q
    """From q (cameras, coarse nodes, M): prod_s (1 - q) at the fine points (interpolated in
    log), q and 1 - q (floored at 1e-12) at the pair nodes, and whether each occluder can block each camera."""
    n, n_coarse, m = q.shape
    log_keep_coarse = np.zeros((n, n_coarse))
    relevant = np.zeros((n, m), np.bool_)
    for i in range(n):
        for c in range(n_coarse):
            keep = 1.0  # prod_s max(1 - q, 1e-12): one log per node instead of one per occluder
            for s in range(m):
                if q[i, c, s] > 0.0:
                    keep *= max(1.0 - q[i, c, s], 1e-12)
                    if q[i, c, s] > 1e-12:
                        relevant[i, s] = True
            log_keep_coarse[i, c] = math.log(keep) if keep != 1.0 else 0.0
    factor = np.empty((n, fine_index.shape[0]))
    for i in range(n):
        for p in range(fine_index.shape[0]):
            acc = 0.0
            for k in range(fine_index.shape[1]):
                acc += fine_weight[p, k] * log_keep_coarse[i, fine_index[p, k]]
            factor[i, p] = math.exp(acc) if acc != 0.0 else 1.0
    n_pair = pair_index.shape[0]
    q_pair = np.empty((n, n_pair, m))
    keep = np.empty((n, n_pair, m))
    for i in range(n):
        for p in range(n_pair):
            for s in range(m):
                v = 0.0
                for k in range(pair_index.shape[1]):
                    v += pair_weight[p, k] * q[i, pair_index[p, k], s]
                v = min(max(v, 0.0), 1.0)
                q_pair[i, p, s] = v
                keep[i, p, s] = max(1.0 - v, 1e-12)
    return factor, q_pair, keep, relevant


@_jit
def _apply_pair_factors(column, log_factor, wg, g_j, index, weight, j):
    """column[i] = sum_x w p_ii p_jj (a_i^T x~)(a_j^T x~) f_ij(x) for the cameras i != j whose pair
    factor f_ij = p_ij / (p_ii p_jj) is not 1 (log_factor on the pair lattice, interpolated)."""
    n, n_pair = log_factor.shape
    for i in range(n):
        if i == j:
            continue
        differs = False
        for c in range(n_pair):
            if abs(log_factor[i, c]) > 1e-9:
                differs = True
                break
        if not differs:
            continue
        acc = 0.0
        for p in range(index.shape[0]):
            if wg[i, p] == 0.0 or g_j[p] == 0.0:  # i or j cannot see this point
                continue
            e = 0.0
            for k in range(index.shape[1]):
                e += weight[p, k] * log_factor[i, index[p, k]]
            acc += wg[i, p] * (_exp_near_zero(e) if e != 0.0 else 1.0) * g_j[p]
        column[i] = acc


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
    return Metric(room, target, OccluderTables.from_priors(occluder_priors, diameter), config)


def information_form_mse(sigma_x: np.ndarray, a: np.ndarray, noise_variance: np.ndarray) -> float:
    """Tr((Sigma_x^-1 + sum a_i a_i^T / sigma_i^2)^-1): the metric with no occlusion at all."""
    info = np.linalg.inv(sigma_x) + (a.T / noise_variance) @ a
    return float(np.trace(np.linalg.inv(info)))
