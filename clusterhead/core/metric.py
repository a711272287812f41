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
from dataclasses import dataclass, field

import numpy as np

from clusterhead.core.geometry import RoomModel
from clusterhead.core.kernels import compiled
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
from clusterhead.core.parallel import MIN_ROWS, for_rows, map_rows, threads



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


@dataclass(frozen=True)
class PairTables:
    """The moving occluders' tables on the pair lattice, from which `pair_log_factor` gives
    p_ij / (p_ii p_jj) for a camera pair (the active cameras' rows; M occluders, Lp lattice points)."""

    q: np.ndarray  # (n_active, Lp, M): occluder s blocks camera i at the point
    keep: np.ndarray  # (n_active, Lp, M): 1 - q
    relevant: np.ndarray  # (n_active, M) bool: occluder s can block camera i, or covers the target
    points: np.ndarray  # (Lp, 2): the pair lattice
    # the exact model's geometry (empty for the paper's model)
    cover: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (Lp, M): s covers the target there
    mahalanobis: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (Lp, M)
    length: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (n_active, Lp): point -> camera
    sight_angle: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (n_active, Lp)
    toward: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))  # (n_active, Lp, 2): unit, to camera

    @classmethod
    def build(cls, q: np.ndarray, keep: np.ndarray, relevant: np.ndarray, points: np.ndarray,
              positions: np.ndarray, occluders: OccluderTables, model: str) -> PairTables:
        """The tables for `model`; the exact model's geometry from the active cameras' `positions`."""
        if model != "exact":
            return cls(q, keep, relevant, points)
        cover = cover_probability(points, occluders)
        rel = points[None, :, :] - positions[:, None, :]
        length = np.sqrt((rel**2).sum(-1))
        toward = -rel / np.maximum(length, 1e-300)[..., None]  # x -> camera
        relevant = relevant | (cover > 1e-12).any(axis=0)[None, :]
        return cls(q, keep, relevant, points, cover, mahalanobis_distance(points, occluders), length,
                   sight_angles(length, occluders.diameter / 2.0), toward)


class Metric:
    """One tick's tables for MSE(S): all that the target and moving-occluder priors decide."""

    def __init__(self, room: RoomModel, target: GaussianPrior, occluders: OccluderTables,
                 config: MetricConfig = MetricConfig()):
        self.room = room
        self.config = config
        self.target = target
        self.occluders = occluders
        self.sigma_x = np.asarray(target.cov, float)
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
        visible = _static_visibility(room, points, reach)
        keep = visible.any(axis=1)
        self.active = reach[keep]  # global indices of cameras that can see the prior
        visible = np.ascontiguousarray(visible[keep])
        pos = np.ascontiguousarray(cams.position[self.active])
        n_active = len(self.active)

        # Moving-occluder factors on the coarse lattice, interpolated (in log) to the fine points.
        vis_factor = np.ones(visible.shape)
        self._pairs: PairTables | None = None
        if self.m:
            # q only where it can matter: coarse nodes that some fine point camera i sees
            # interpolates from, directly or through the pair lattice (elsewhere p_ii = 0).
            fine, pairs = rule.fine_from_coarse, rule.pair_stencil
            needed = np.zeros((n_active, len(coarse)), np.bool_)
            for_rows(_needed_coarse_nodes, n_active, visible, _coarse_mask(rule), needed)
            q = camera_stadium_probability(pos, coarse, occluders, config.occlusion_model, needed)
            # p_ii's occluder factor at the fine points; q and 1 - q on the coarser pair
            # lattice, where the pair corrections live; whether s can block camera i at all.
            n_pair = pairs.index.shape[0]
            q_pair, keep = np.empty((n_active, n_pair, self.m)), np.empty((n_active, n_pair, self.m))
            relevant = np.zeros((n_active, self.m), np.bool_)
            for_rows(_occluder_tables, n_active, q, visible, fine.index, fine.weight, pairs.index, pairs.weight,
                     vis_factor, q_pair, keep, relevant)
            pair_pts = place_pair_points(rule, np.asarray(target.mean, float), self.sigma_x, root)
            self._pairs = PairTables.build(q_pair, keep, relevant, pair_pts, pos, occluders, config.occlusion_model)

        a = np.ascontiguousarray(cams.a[self.active])
        # p_ii at the fine points (eq. 6) and the per-camera moments, in one compiled pass:
        # g = p_ii a_i^T x~, E[p_ii], E[p_ii x~], E[p_ii x~ x~^T].
        self._g, self._wg = np.zeros(visible.shape), np.zeros(visible.shape)
        self.visibility_active, moments = np.zeros(n_active), np.zeros((n_active, 5))
        for_rows(_camera_moments, n_active, visible, vis_factor, offsets, a, rule.weights, self._g, self._wg,
                 self.visibility_active, moments)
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

    @property
    def m(self) -> int:
        """The moving occluders' count."""
        return self.occluders.m

    @property
    def prior_trace(self) -> float:
        """Tr(Sigma_x): the MSE with no camera."""
        return float(np.trace(self.sigma_x))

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
        if self.m:
            log_f = self._pair_log_factor(j, known)  # (n_active, Lp)
            # Rows whose pair factor is 1 (to 1e-9) keep the product with visibilities as if
            # independent, a_i^T E[p_ii p_jj x~ x~^T] a_j = wg @ g_j; the others get the sum
            # with the factor. Where no row keeps it (j, the known rows aside), it is not computed.
            base = wg @ g[j] if _some_row_plain(log_f, j, known) else np.zeros(len(self.active))
            stencil = self.rule.fine_from_pair
            for_rows(_apply_pair_factors, len(base), base, log_f, wg, j,
                     *_pair_stencil(g[j], stencil.index, stencil.weight))
        else:
            base = wg @ g[j]  # a_i^T E[p_ii p_jj x~ x~^T] a_j: visibilities independent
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
        t = self._pairs
        relevant = np.flatnonzero(t.relevant[j])
        if len(relevant) == 0:
            return np.zeros((len(self.active), len(t.points)))
        return pair_log_factor(j, relevant, t.q, t.keep, t.cover, t.mahalanobis, t.length, t.sight_angle, t.toward,
                               t.points, self.occluders, self.config.occlusion_model, skip)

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


# The per-camera kernels below take `rows`, the cameras to compute, and write only those rows of
# their outputs, so `parallel.for_rows` can split the cameras over threads (the same numbers).


@compiled
def _camera_moments(rows, visible, factor, offsets, a, weights, g, wg, vis, moments):
    """Per camera i: g = p_ii a_i^T x~ and w g at the fine points, E[p_ii] and the moments
    (E[p_ii x~] (2), E[p_ii x~ x~^T] as xx, xy, yy), p_ii = visible * factor; g, wg zero on entry."""
    n_fine = visible.shape[1]
    for i in rows:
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


@compiled
def _coarse_masks(fine_index, fine_weight, pair_fine_index, pair_fine_weight, pair_index, pair_weight, n_coarse):
    """Per fine point, the coarse nodes its value depends on (directly, or through the pair nodes
    it interpolates from; the stencils' nonzero weights), as bits of uint64 words."""
    words = (n_coarse + 63) // 64
    mask = np.zeros((fine_index.shape[0], words), np.uint64)
    for p in range(fine_index.shape[0]):
        for k in range(fine_index.shape[1]):
            if fine_weight[p, k] != 0.0:
                c = fine_index[p, k]
                mask[p, c // 64] |= np.uint64(1) << np.uint64(c % 64)
        for k in range(pair_fine_index.shape[1]):
            if pair_fine_weight[p, k] != 0.0:
                node = pair_fine_index[p, k]
                for kk in range(pair_index.shape[1]):
                    if pair_weight[node, kk] != 0.0:
                        c = pair_index[node, kk]
                        mask[p, c // 64] |= np.uint64(1) << np.uint64(c % 64)
    return mask


@compiled
def _needed_coarse_nodes(rows, visible, mask, needed):
    """needed[i, c]: whether coarse node c feeds a fine point camera i sees (the union of the
    points' _coarse_masks); needed is False on entry."""
    n_fine, words = mask.shape
    acc = np.zeros(words, np.uint64)
    for i in rows:
        acc[:] = 0
        for p in range(n_fine):
            if visible[i, p]:
                for w in range(words):
                    acc[w] |= mask[p, w]
        for c in range(needed.shape[1]):
            needed[i, c] = (acc[c // 64] >> np.uint64(c % 64)) & np.uint64(1) != 0


@compiled
def _occluder_tables(rows, q, visible, fine_index, fine_weight, pair_index, pair_weight,  # noqa: C901 - one pass
                     factor, q_pair, keep_pair, relevant):
    """From q (cameras, coarse nodes, M), per camera i: prod_s (1 - q) at the fine points i sees
    (interpolated in log; `factor`, not written where i cannot see), q and 1 - q (floored at
    1e-12) at the pair nodes, and whether each occluder can block i (relevant, False on entry)."""
    n_coarse, m = q.shape[1], q.shape[2]
    log_keep_coarse = np.zeros(n_coarse)
    for i in rows:
        for c in range(n_coarse):
            keep = 1.0  # prod_s max(1 - q, 1e-12): one log per node instead of one per occluder
            for s in range(m):
                if q[i, c, s] > 0.0:
                    keep *= max(1.0 - q[i, c, s], 1e-12)
                    if q[i, c, s] > 1e-12:
                        relevant[i, s] = True
            log_keep_coarse[c] = math.log(keep) if keep != 1.0 else 0.0
        for p in range(fine_index.shape[0]):
            if not visible[i, p]:  # p_ii = 0 there whatever the factor
                continue
            acc = 0.0
            for k in range(fine_index.shape[1]):
                acc += fine_weight[p, k] * log_keep_coarse[fine_index[p, k]]
            factor[i, p] = math.exp(acc) if acc != 0.0 else 1.0
        for p in range(pair_index.shape[0]):
            for s in range(m):
                v = 0.0
                for k in range(pair_index.shape[1]):
                    v += pair_weight[p, k] * q[i, pair_index[p, k], s]
                v = min(max(v, 0.0), 1.0)
                q_pair[i, p, s] = v
                keep_pair[i, p, s] = max(1.0 - v, 1e-12)


@compiled
def _pair_stencil(g_j, index, weight):
    """The points camera j sees (g_j != 0) and the pair-lattice stencil there, entry-major
    ((K, points): one stencil entry across all points), for _apply_pair_factors."""
    points = np.flatnonzero(g_j != 0.0)
    n_pts, width = points.shape[0], index.shape[1]
    stencil_index = np.empty((width, n_pts), np.int64)
    stencil_weight = np.empty((width, n_pts))
    sub_g = np.empty(n_pts)
    for t in range(n_pts):
        for k in range(width):
            stencil_index[k, t] = index[points[t], k]
            stencil_weight[k, t] = weight[points[t], k]
        sub_g[t] = g_j[points[t]]
    return points, stencil_index, stencil_weight, sub_g


@compiled
def _some_row_plain(log_factor, j, known):
    """Whether a row i other than j and the known ones has a pair factor of 1 (to 1e-9) at every
    pair node (_apply_pair_factors leaves it to wg @ g_j)."""
    for i in range(log_factor.shape[0]):
        if i != j and not known[i] and not _exceeds(log_factor[i], 1e-9):
            return True
    return False


@compiled
def _exceeds(values, bound):
    """Whether some |value| > bound."""
    for v in values:
        if abs(v) > bound:
            return True
    return False


@compiled
def _exp_of(e, f):
    """f = exp(e): the Taylor polynomial everywhere (within 2 ulp where |e| < 1/32, twice as fast as
    math.exp; a loop without branches, which vectorises), then math.exp where |e| >= 1/32."""
    large = False
    for t in range(e.shape[0]):
        x = e[t]
        large |= abs(x) >= 0.03125
        f[t] = 1.0 + x * (1.0 + x * (0.5 + x * (1 / 6 + x * (1 / 24 + x * (1 / 120 + x * (1 / 720 + x / 5040))))))
    if large:
        for t in range(e.shape[0]):
            if abs(e[t]) >= 0.03125:
                f[t] = math.exp(e[t])


@compiled
def _apply_pair_factors(rows, column, log_factor, wg, j, points, stencil_index, stencil_weight, sub_g):
    """column[i] = sum_x w p_ii p_jj (a_i^T x~)(a_j^T x~) f_ij(x) for the cameras i != j whose pair
    factor f_ij = p_ij / (p_ii p_jj) is not 1 (log_factor on the pair lattice, interpolated).

    Per row in passes over the points j sees (_pair_stencil), each term as one loop over the
    points would compute it (the same sum, bit for bit): the interpolated log factor, one stencil
    entry across all points at a time; its exp (_exp_of); the ordered sum over the points i sees
    too. The first two vectorise."""
    n_pts, width = points.shape[0], stencil_index.shape[0]
    e = np.empty(n_pts)
    f = np.empty(n_pts)
    for i in rows:
        row = log_factor[i]
        if i == j or not _exceeds(row, 1e-9):  # f_ij = 1 (to 1e-9): Sigma_z[i, j] stays wg @ g_j
            continue
        e[:] = 0.0
        for k in range(width):
            ki, kw = stencil_index[k], stencil_weight[k]
            for t in range(n_pts):
                e[t] += kw[t] * row[ki[t]]
        _exp_of(e, f)
        wi = wg[i]
        acc = 0.0
        for t in range(n_pts):
            w = wi[points[t]]
            if w != 0.0:  # (where i cannot see: no term, as for a factor that overflowed)
                acc += w * f[t] * sub_g[t]
        column[i] = acc


def _static_visibility(room: RoomModel, points: np.ndarray, cams: np.ndarray) -> np.ndarray:
    """room.static_visibility(points, cams), the cameras split over the metric's threads."""
    if threads() <= 1 or len(cams) < 2 * MIN_ROWS:
        return room.static_visibility(points, cams)
    parts = map_rows(lambda rows: room.static_visibility(points, cams[rows]), len(cams))
    if len(parts) == 1:
        return parts[0][1]
    out = np.empty((len(cams), len(points)), np.bool_)
    for rows, part in parts:
        out[rows] = part
    return out


def _coarse_mask(rule) -> np.ndarray:
    """_coarse_masks of a rule's stencils, kept on the (cached, immutable) rule."""
    mask = rule.__dict__.get("_coarse_mask")
    if mask is None:
        fine, pair_fine, pairs = rule.fine_from_coarse, rule.fine_from_pair, rule.pair_stencil
        mask = _coarse_masks(fine.index, fine.weight, pair_fine.index, pair_fine.weight, pairs.index, pairs.weight,
                             len(rule.coarse_points))
        mask.setflags(write=False)
        object.__setattr__(rule, "_coarse_mask", mask)
    return mask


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
