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
from itertools import combinations

import numpy as np

from camnet.scene import SELECTION_METHODS

from clusterhead.core.geometry import RoomModel, wrap_angle
from clusterhead.core.kernels import compiled
from clusterhead.core.metric import Metric

METHODS = SELECTION_METHODS  # the names are the scene file's contract (camnet.scene)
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
    u = np.zeros((k, n))  # rows: L_S^-1 Sigma_z[S, :]
    v = np.zeros((k, 2))  # rows: L_S^-1 Sigma_xz[S]^T
    s = kdiag.copy()  # Var(z_c | z_S)
    g = b.copy()  # Cov(x, z_c | z_S)
    floor = _TINY * np.maximum(kdiag, 1.0)
    chosen: list[int] = []
    mse = metric.prior_trace
    available = np.ones(n, bool)
    for step in range(k):
        ok = available & (s > floor)
        if not ok.any():  # nothing left can see the target: take the remaining cameras in order
            j = int(np.flatnonzero(available)[0])
            chosen.append(j)
            available[j] = False
            continue
        gain = np.where(ok, (g * g).sum(1) / np.where(ok, s, 1.0), -np.inf)
        j = int(np.argmax(gain))
        chosen.append(j)
        available[j] = False
        mse -= float(gain[j])
        if len(chosen) == k:
            break  # the last camera's column of Sigma_z is never needed
        col = metric.z_column(j)
        lj = math.sqrt(s[j])
        uj = u[:step, j]
        u[step] = (col - uj @ u[:step]) / lj
        v[step] = (b[j] - uj @ v[:step]) / lj
        s -= u[step] * u[step]
        g -= np.outer(u[step], v[step])
    return Selection("greedy", tuple(chosen), max(mse, 0.0), time.perf_counter() - t0)


def optimal(metric: Metric, k: int, incumbent: Selection | None = None) -> Selection:
    """The exact minimum of MSE(S) over |S| = k, by branch and bound.

    Subsets are enumerated depth first in a fixed camera order; a partial subset S (with m picks
    left from the cameras after its last) is pruned when a lower bound of docs/math.md section 5
    (the signal-to-noise and the variance bound, each a `completion_bound`) is no better than the
    best complete subset found (greedy's to start). Children are visited lowest bound first, and a
    child's bound is checked again when its turn comes, against the incumbent as it is then.
    """
    t0 = time.perf_counter()
    k = _check_k(metric, k)
    if incumbent is None:
        incumbent = greedy(metric, k)
    useful = np.flatnonzero(metric.visibility_probability() > 0)
    if len(useful) < k:  # fewer useful cameras than k: the optimum takes them all plus any others
        return Selection("optimal", tuple(incumbent.cameras), incumbent.mse, time.perf_counter() - t0)
    # Order: cameras greedy picked first (good incumbents early), then by single-camera gain.
    b_all = metric.cross_covariance(useful)
    kd_all = metric.z_variance(useful)
    single = (b_all * b_all).sum(1) / np.maximum(kd_all, 1e-300)
    useful_set = set(useful.tolist())
    picked = [c for c in incumbent.cameras if c in useful_set]
    picked_set = set(picked)
    order = picked + [int(c) for c in useful[np.argsort(-single)] if c not in picked_set]
    idx = np.array(order)
    kz = np.ascontiguousarray(metric.z_covariance(idx))
    b = np.ascontiguousarray(metric.cross_covariance(idx))
    noise = np.maximum(metric.white_noise(idx), 1e-300)
    tol = 1e-12 * max(metric.prior_trace, 1.0)
    best_mse, best_pos, nodes = _branch_and_bound(kz, b, noise, np.asarray(metric.sigma_x, float),
                                                  metric.prior_trace, k, incumbent.mse, tol)
    if best_pos[0] < 0:  # nothing beat the incumbent
        return Selection("optimal", tuple(incumbent.cameras), max(incumbent.mse, 0.0), time.perf_counter() - t0,
                         int(nodes))
    return Selection("optimal", tuple(int(idx[p]) for p in best_pos), max(float(best_mse), 0.0),
                     time.perf_counter() - t0, int(nodes))


@compiled
def _branch_and_bound(kz, b, noise, sigma_x, prior_trace, k, best_mse, tol):  # noqa: C901 - numba kernel: one loop
    """Depth-first branch and bound over k-subsets of the n cameras in order (positions).

    Per depth d the search keeps L_S^-1 Sigma_z[S, :] (row u[d]) and L_S^-1 Sigma_xz[S]^T (v[d]),
    and each camera's conditional variance s and covariance g with x given S; the posterior P and
    the MSE. Returns the best MSE, its positions (-1s if nothing beat `best_mse`) and the nodes.
    """
    n = kz.shape[0]
    kdiag = np.diag(kz).copy()
    floor = np.empty(n)
    for t in range(n):
        floor[t] = _TINY * max(kdiag[t], 1.0)
    u = np.zeros((k, n))
    v = np.zeros((k, 2))
    s = np.zeros((k + 1, n))
    g = np.zeros((k + 1, n, 2))
    post = np.zeros((k + 1, 2, 2))
    mse = np.zeros(k + 1)
    s[0] = kdiag
    g[0] = b
    post[0] = sigma_x
    mse[0] = prior_trace
    chosen = np.zeros(k, np.int64)
    best_pos = np.full(k, -1, np.int64)
    child = np.zeros((k, n), np.int64)  # per depth: live children, lowest bound first
    child_bound = np.zeros((k, n))
    n_child = np.zeros(k, np.int64)
    cursor = np.zeros(k, np.int64)
    bound = np.empty(n)
    top = np.empty(k)
    top_snr = np.empty(k + 1)
    nodes = 1

    depth = 0
    last = -1
    expand = True
    while True:
        if expand:
            remaining = k - depth  # picks left, including the next
            if remaining == 1:  # leaves: the exact MSE of every completion
                for t in range(last + 1, n):
                    if s[depth, t] > floor[t]:
                        gt0, gt1 = g[depth, t, 0], g[depth, t, 1]
                        leaf = mse[depth] - (gt0 * gt0 + gt1 * gt1) / s[depth, t]
                        if leaf < best_mse - tol:
                            best_mse = leaf
                            best_pos[:depth] = chosen[:depth]
                            best_pos[depth] = t
            else:
                # Bound each child S+t (t up to n - remaining): its exact posterior, and the SNR
                # budget of the best remaining-1 completions after t, with the gammas at S
                # (valid: docs/math.md section 5). The budget is a running top-(remaining-1) sum
                # over the cameras after t, kept in `top` (ascending).
                m = remaining - 1
                top[:m] = 0.0
                budget = 0.0
                # The node's own state is exact, so each camera's signal-to-noise ratio at S,
                # e_t = g_t^T P^-1 g_t / n_t, gives a second valid bound for the children (with
                # P at S; docs/math.md section 5): kept as a running top-m list the same way.
                p00, p01, p11 = post[depth, 0, 0], post[depth, 0, 1], post[depth, 1, 1]
                det = p00 * p11 - p01 * p01
                use_snr = det > 1e-300
                top_snr[:m] = 0.0
                snr_sum = 0.0
                count = 0
                for t in range(n - 1, last, -1):
                    st = s[depth, t]
                    ok = st > floor[t]
                    if ok:
                        gt0, gt1 = g[depth, t, 0], g[depth, t, 1]
                        snr = (p11 * gt0 * gt0 - 2 * p01 * gt0 * gt1 + p00 * gt1 * gt1) / det / noise[t] if use_snr \
                            else 0.0
                    if t <= n - remaining and ok:
                        c00 = p00 - gt0 * gt0 / st
                        c01 = p01 - gt0 * gt1 / st
                        c11 = p11 - gt1 * gt1 / st
                        bt = _water_filling(c00, c01, c11, budget)
                        if use_snr:
                            bt = max(bt, _water_filling(p00, p01, p11, snr + snr_sum))
                        if bt < best_mse - tol:
                            child[depth, count] = t
                            bound[count] = bt
                            count += 1
                    if ok:
                        gamma = max(st - noise[t], 0.0) / noise[t]
                        budget = _push_top(top, m, gamma, budget)
                        if use_snr:
                            snr_sum = _push_top(top_snr, m, snr, snr_sum)
                order = np.argsort(bound[:count], kind="mergesort")
                kids = child[depth, :count].copy()
                for c in range(count):
                    child[depth, c] = kids[order[c]]
                    child_bound[depth, c] = bound[order[c]]
                n_child[depth] = count
                cursor[depth] = 0
                nodes += count
                expand = False
                continue
            expand = False
            depth -= 1  # back to the leaves' parent's level
            if depth < 0:
                break
            continue
        # Next child at this depth, or back up.
        if cursor[depth] >= n_child[depth] or child_bound[depth, cursor[depth]] >= best_mse - tol:
            if depth == 0:
                break
            depth -= 1
            continue
        t = child[depth, cursor[depth]]
        cursor[depth] += 1
        # The child's state: one more row of the incremental Cholesky factor.
        st = math.sqrt(s[depth, t])
        for j in range(n):
            acc = kz[t, j]
            for d in range(depth):
                acc -= u[d, t] * u[d, j]
            u[depth, j] = acc / st
        v0, v1 = b[t, 0], b[t, 1]
        for d in range(depth):
            v0 -= u[d, t] * v[d, 0]
            v1 -= u[d, t] * v[d, 1]
        v[depth, 0], v[depth, 1] = v0 / st, v1 / st
        for j in range(n):
            r = u[depth, j]
            s[depth + 1, j] = s[depth, j] - r * r
            g[depth + 1, j, 0] = g[depth, j, 0] - r * v[depth, 0]
            g[depth + 1, j, 1] = g[depth, j, 1] - r * v[depth, 1]
        gt0, gt1, stt = g[depth, t, 0], g[depth, t, 1], s[depth, t]
        post[depth + 1, 0, 0] = post[depth, 0, 0] - gt0 * gt0 / stt
        post[depth + 1, 0, 1] = post[depth, 0, 1] - gt0 * gt1 / stt
        post[depth + 1, 1, 0] = post[depth + 1, 0, 1]
        post[depth + 1, 1, 1] = post[depth, 1, 1] - gt1 * gt1 / stt
        mse[depth + 1] = mse[depth] - (gt0 * gt0 + gt1 * gt1) / stt
        chosen[depth] = t
        depth += 1
        last = t
        expand = True
    return best_mse, best_pos, nodes


@compiled
def _push_top(top, m, value, total):
    """Keep top[:m] the m largest values seen (ascending) and return their new sum."""
    if m <= 0 or value <= top[0]:
        return total
    total += value - top[0]
    i = 0
    while i + 1 < m and top[i + 1] < value:
        top[i] = top[i + 1]
        i += 1
    top[i] = value
    return total


@compiled
def _water_filling(p00, p01, p11, budget):
    """completion_bound for one posterior [[p00, p01], [p01, p11]]."""
    mean = 0.5 * (p00 + p11)
    rad = math.sqrt(max(0.25 * (p00 - p11) ** 2 + p01 * p01, 0.0))
    l1 = max(mean + rad, 0.0)
    l2 = max(mean - rad, 0.0)
    if (1.0 + budget) ** 2 * l2 <= l1:
        return l1 / (1.0 + budget) + l2
    return (math.sqrt(l1) + math.sqrt(l2)) ** 2 / (2.0 + budget)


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
