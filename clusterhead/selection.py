"""Camera subset selectors: greedy (the paper's Fig. 5), the exact optimum (branch and bound),
and the paper's baselines `closest` and `uniform`. All return the subset and its MSE.

Greedy and optimal work on Sigma_z through incremental Cholesky updates: with S chosen and
u_c = L_S^-1 Sigma_z[S, c], V_S = L_S^-1 Sigma_xz[S]^T, adding camera c lowers the MSE by
|B_c - V_S^T u_c|^2 / (Sigma_z[c, c] - |u_c|^2)  (docs/math.md, "Incremental updates").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from clusterhead.geometry import RoomModel, wrap_angle
from clusterhead.metric import Metric

METHODS = ("greedy", "optimal", "closest", "uniform")
_TINY = 1e-12


@dataclass(frozen=True)
class Selection:
    method: str
    cameras: tuple[int, ...]  # scene camera indices, in the order chosen
    mse: float
    elapsed_s: float = 0.0
    nodes: int = 0  # search nodes expanded (optimal)

    def camera_ids(self, room: RoomModel) -> list[str]:
        return [room.cameras.ids[i] for i in self.cameras]


def greedy(metric: Metric, k: int) -> Selection:
    """Fig. 5: add, k times, the camera whose addition lowers MSE(S) the most."""
    t0 = time.perf_counter()
    k = _check_k(metric, k)
    n = metric.n
    b = metric.cross_covariance(np.arange(n))  # (n, 2)
    kdiag = metric.z_variance(np.arange(n))
    u = np.zeros((0, n))
    v = np.zeros((0, 2))
    chosen: list[int] = []
    mse = metric.prior_trace
    available = np.ones(n, bool)
    for _ in range(k):
        s = kdiag - (u * u).sum(0)
        g = b - u.T @ v
        ok = available & (s > _TINY * np.maximum(kdiag, 1.0))
        gain = np.where(ok, (g * g).sum(1) / np.where(ok, s, 1.0), -np.inf)
        if not ok.any():  # nothing left can see the target: take the remaining cameras in order
            j = int(np.flatnonzero(available)[0])
            chosen.append(j)
            available[j] = False
            continue
        j = int(np.argmax(gain))
        chosen.append(j)
        available[j] = False
        mse -= float(gain[j])
        if len(chosen) == k:
            break  # the last camera's column of Sigma_z is never needed
        col = metric.z_column(j)
        lj = math.sqrt(s[j])
        row = (col - u.T @ u[:, j]) / lj
        v = np.vstack([v, (b[j] - v.T @ u[:, j]) / lj])
        u = np.vstack([u, row])
    return Selection("greedy", tuple(chosen), max(mse, 0.0), time.perf_counter() - t0)


def optimal(metric: Metric, k: int, incumbent: Selection | None = None) -> Selection:
    """The exact minimum of MSE(S) over |S| = k, by branch and bound.

    Subsets are enumerated in a fixed camera order, depth first over chunks of nodes; a partial
    subset S (with m picks left from the cameras after its last) is pruned when the lower bound
    of docs/math.md, `completion_bound`, is no better than the best complete subset found
    (greedy's to start).
    """
    t0 = time.perf_counter()
    k = _check_k(metric, k)
    if incumbent is None:
        incumbent = greedy(metric, k)
    best_mse, best_set = incumbent.mse, tuple(incumbent.cameras)
    useful = np.flatnonzero(metric.visibility_probability() > 0)
    if len(useful) < k:  # fewer useful cameras than k: the optimum takes them all plus any others
        return Selection("optimal", best_set, best_mse, time.perf_counter() - t0)
    # Order: cameras greedy picked first (good incumbents early), then by single-camera gain.
    b_all = metric.cross_covariance(useful)
    kd_all = metric.z_variance(useful)
    single = (b_all * b_all).sum(1) / np.maximum(kd_all, 1e-300)
    order = list(useful[np.argsort(-single)])
    order = [c for c in best_set if c in set(useful)] + [c for c in order if c not in set(best_set)]
    idx = np.array(order)
    n = len(idx)
    kz = metric.z_covariance(idx)
    b = metric.cross_covariance(idx)
    kdiag = np.diag(kz).copy()
    noise = np.maximum(metric.white_noise(idx), 1e-300)
    sigma_x = metric.sigma_x
    tol = 1e-12 * max(metric.prior_trace, 1.0)

    # Depth-first over chunks of nodes (memory stays bounded; leaves come early). A chunk holds
    # nodes of one depth: U (B, k, n) = L_S^-1 Kz[S, :] (rows past the depth are zero), V (B, k, 2),
    # the conditional variances s (B, n) and covariances g (B, n, 2) of every camera given S,
    # the posterior P (B, 2, 2), the MSE, the last position and the set so far.
    root = _Frontier(np.zeros((1, k, n)), np.zeros((1, k, 2)), kdiag[None, :].copy(), b[None].copy(),
                     sigma_x[None].copy(), np.array([metric.prior_trace]), np.array([-1]), np.zeros((1, 0), int))
    stack = [root]
    nodes = 1
    positions = np.arange(n)
    while stack:
        f = stack.pop()
        depth = f.sets.shape[1]
        remaining = k - depth  # picks left including this one
        s, g = f.s, f.g
        allowed = (positions[None, :] > f.last[:, None]) & (positions[None, :] <= n - remaining)
        ok = allowed & (s > _TINY * np.maximum(kdiag, 1.0))
        gain = np.where(ok, (g * g).sum(-1) / np.where(ok, s, 1.0), 0.0)
        child_mse = f.mse[:, None] - gain
        if remaining == 1:  # leaves: exact MSE of every completion
            child_mse = np.where(ok, child_mse, np.inf)
            bi, bt = np.unravel_index(np.argmin(child_mse), child_mse.shape)
            if child_mse[bi, bt] < best_mse - tol:
                best_mse = float(child_mse[bi, bt])
                best_set = tuple(int(idx[c]) for c in [*f.sets[bi], bt])
            continue
        # Bound each child S+t: its posterior P - g g^T / s, and the SNR budget of its best
        # (remaining-1) completions from cameras after t, using gamma at S (valid: see math.md).
        gamma = np.where(ok, np.maximum(s - noise[None, :], 0.0) / noise[None, :], 0.0)
        budget = _suffix_top_sums(gamma, remaining - 1)  # (B, n): best sum over positions > t
        pg = g / np.sqrt(np.where(ok, s, 1.0))[..., None]
        child_p = f.p[:, None, :, :] - pg[..., :, None] * pg[..., None, :]
        bound = completion_bound(child_p, budget)
        live = ok & (bound < best_mse - tol)
        bi, bt = np.nonzero(live)
        nodes += len(bi)
        # Children in chunks, pushed so that the most promising (lowest bound) is expanded first.
        order = np.argsort(-bound[bi, bt], kind="stable")
        for chunk in np.array_split(order, max(1, -(-len(order) // _CHUNK))):
            if len(chunk) == 0:
                continue
            cb, ct = bi[chunk], bt[chunk]
            st = np.sqrt(s[cb, ct])
            U, V = f.u[cb], f.v[cb]
            u_t = U[np.arange(len(cb)), :depth, ct]  # (C, d)
            row = (kz[ct] - np.einsum("cd,cdn->cn", u_t, U[:, :depth])) / st[:, None]
            vrow = (b[ct] - np.einsum("cd,cda->ca", u_t, V[:, :depth])) / st[:, None]
            U[:, depth, :] = row
            V[:, depth, :] = vrow
            stack.append(_Frontier(U, V, s[cb] - row * row, g[cb] - row[:, :, None] * vrow[:, None, :],
                                   child_p[cb, ct], child_mse[cb, ct], ct,
                                   np.concatenate([f.sets[cb], ct[:, None]], axis=1)))
    return Selection("optimal", best_set, max(best_mse, 0.0), time.perf_counter() - t0, nodes)


_CHUNK = 16384  # nodes per frontier chunk: bounds the search's memory (~k n 8 bytes each)


@dataclass
class _Frontier:
    u: np.ndarray
    v: np.ndarray
    s: np.ndarray
    g: np.ndarray
    p: np.ndarray
    mse: np.ndarray
    last: np.ndarray
    sets: np.ndarray


def _suffix_top_sums(values: np.ndarray, m: int) -> np.ndarray:
    """out[b, t] = sum of the m largest values[b, t'] over t' > t (fewer if fewer exist)."""
    bsz, n = values.shape
    out = np.zeros((bsz, n))
    if m <= 0:
        return out
    top = np.zeros((bsz, m))  # the m largest seen so far (values are >= 0)
    for t in range(n - 1, -1, -1):
        out[:, t] = top.sum(1)
        top = np.sort(np.concatenate([top, values[:, t : t + 1]], axis=1), axis=1)[:, 1:]
    return out


def completion_bound(p: np.ndarray, budget: np.ndarray) -> np.ndarray:
    """Lower bound on the MSE reachable from posterior covariance `p` (..., 2, 2) with extra
    measurements whose signal-to-noise ratios sum to at most `budget`:
    min over M >= 0, tr M <= budget of tr(P (I + M)^-1), solved by water-filling on P's eigenvalues.
    """
    a, c, d = p[..., 0, 0], p[..., 0, 1], p[..., 1, 1]
    mean = 0.5 * (a + d)
    rad = np.sqrt(np.maximum(0.25 * (a - d) ** 2 + c * c, 0.0))
    l1 = np.maximum(mean + rad, 0.0)
    l2 = np.maximum(mean - rad, 0.0)
    one_axis = l1 / (1.0 + budget) + l2
    both = (np.sqrt(l1) + np.sqrt(l2)) ** 2 / (2.0 + budget)
    return np.where((1.0 + budget) ** 2 * l2 <= l1, one_axis, both)


def closest(metric: Metric, k: int) -> Selection:
    """The k cameras nearest the target mean among those that can see some of the prior
    (falling back to all cameras), as the paper's 'closest' heuristic."""
    t0 = time.perf_counter()
    k = _check_k(metric, k)
    pos = metric.room.cameras.position
    dist = np.linalg.norm(pos - metric.target.mean, axis=1)
    seeing = metric.visibility_probability() > 0
    order = np.lexsort((dist, ~seeing))  # seeing cameras first, nearest first
    chosen = tuple(int(i) for i in order[:k])
    return Selection("closest", chosen, metric.mse(chosen), time.perf_counter() - t0)


def uniform(metric: Metric, k: int) -> Selection:
    """k cameras evenly spread in bearing around the target mean, among those whose FOV can
    reach the prior: the k bearings are spaced 360/k degrees apart, rotated to best match the
    cameras, and each takes the nearest unused camera in bearing. (The paper's 'uniform'.)"""
    t0 = time.perf_counter()
    k = _check_k(metric, k)
    pos = metric.room.cameras.position
    rel = pos - metric.target.mean
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    pool = np.flatnonzero(metric.visibility_probability() > 0)
    if len(pool) < k:
        pool = np.arange(metric.n)
    best: tuple[float, tuple[int, ...]] | None = None
    pool_bearing = bearing[pool]
    for offset in pool_bearing:  # try aligning the pattern with each candidate camera
        free = np.ones(len(pool), bool)
        used: list[int] = []
        cost = 0.0
        for tb in offset + 2 * np.pi * np.arange(k) / k:
            diff = np.where(free, np.abs(wrap_angle(pool_bearing - tb)), np.inf)
            c = int(np.argmin(diff))
            free[c] = False
            used.append(int(pool[c]))
            cost += float(diff[c])
        if best is None or cost < best[0] - 1e-12:
            best = (cost, tuple(used))
    chosen = best[1]
    return Selection("uniform", chosen, metric.mse(chosen), time.perf_counter() - t0)


def select(method: str, metric: Metric, k: int) -> Selection:
    if method == "greedy":
        return greedy(metric, k)
    if method == "optimal":
        return optimal(metric, k)
    if method == "closest":
        return closest(metric, k)
    if method == "uniform":
        return uniform(metric, k)
    raise ValueError(f"unknown selection method {method!r} (expected one of {', '.join(METHODS)})")


def enumerate_optimum(metric: Metric, k: int) -> Selection:
    """Plain enumeration of every k-subset (reference for tests; exponential)."""
    from itertools import combinations

    t0 = time.perf_counter()
    best = (math.inf, ())
    for subset in combinations(range(metric.n), k):
        e = metric.mse(subset)
        if e < best[0]:
            best = (e, subset)
    return Selection("enumerate", best[1], best[0], time.perf_counter() - t0)


def _check_k(metric: Metric, k: int) -> int:
    if not 1 <= k <= metric.n:
        raise ValueError(f"k = {k} must be between 1 and the number of cameras ({metric.n})")
    return int(k)
