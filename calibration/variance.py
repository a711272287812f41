"""Maximum-likelihood fit of a variance linear in (sigma_o^2, zeta): sigma_v^2 = sigma_o^2 + zeta d^2.

For Gaussian residuals the score equations are those of least squares of r^2 on [1, d^2]
weighted by 1/sigma_v^4: that weighted least squares starts the fit, and projected Newton steps
on the likelihood finish it.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def ml_variance_fit(r: np.ndarray, d: np.ndarray, iterations: int = 100) -> tuple[float, float]:
    """(sigma_o^2, zeta) maximising the Gaussian likelihood of residuals r at distances d, both >= 0.

    Started at the least squares of r^2 on [1, d^2] (non-negative), then a reweighted step, then
    Newton (`ml_variance_fit_weighted`) to the maximum: the reweighting alone crawls, for hundreds
    of steps, where sigma_o^2 and zeta trade for each other.
    """
    r2, d2 = np.asarray(r, float) ** 2, np.asarray(d, float) ** 2
    if not r2.any():  # all residuals zero: nothing to fit
        return 1e-300, 0.0
    design = np.column_stack([np.ones_like(d2), d2])
    scale = np.array([1.0, 1.0 / max(float(d2.mean()), 1e-300)])  # conditions the columns
    x = nnls(design * scale, r2)[0] * scale
    var = np.maximum(design @ x, 1e-12 * max(float(r2.mean()), 1e-300))
    w = 1.0 / var
    x = nnls(design * scale * w[:, None], r2 * w)[0] * scale
    return ml_variance_fit_weighted(r2, d2, np.ones(len(r2)), (float(x[0]), float(x[1])), iterations)


def ml_variance_fit_weighted(r2: np.ndarray, d2: np.ndarray, weights: np.ndarray, start: tuple[float, float],
                             iterations: int = 60) -> tuple[float, float]:
    """The maximum of the same likelihood as `ml_variance_fit`, for squared residuals r2 at squared
    distances d2, each counted `weights` times, from `start` (sigma_o^2, zeta): as if the rows were
    repeated, without building them.

    A bootstrap resample of groups is a count per measurement, so its fit is this one. It is
    solved by projected Newton steps on (sigma_o^2, zeta) >= 0 from a start near the answer (the
    full data's fit): a few steps, where the reweighted least squares crawls along the ridge on
    which sigma_o^2 and zeta trade for each other (and may stop before its end).
    """
    w = np.asarray(weights, float)
    used = w > 0
    like = _Likelihood(w[used], np.asarray(r2, float)[used], np.asarray(d2, float)[used])
    y = np.maximum(np.asarray(start, float), 0.0) * like.scale  # y = (sigma_o^2, zeta * mean d2)
    if not y.any():
        y = np.array([max(like.mean_r2, like.floor), 0.0])
    cost = like.nll(y)
    for _ in range(iterations):
        y_new, cost_new = _newton_step(like, y, cost)
        done = np.all(np.abs(y_new - y) <= 1e-10 * max(float(np.abs(y).max()), 1e-300))
        y, cost = y_new, cost_new
        if done:
            break
    x = y / like.scale
    if x[0] == 0 and x[1] == 0:
        x[0] = 1e-300
    return float(x[0]), float(x[1])


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.einsum("i,i->", a, b))


class _Likelihood:
    """-log likelihood (up to a constant) of weighted r2 with variance y0 + y1 d2 / mean(d2), and
    its gradient and Hessian: the few passes a bootstrap of many fits can afford. The sums are
    einsum's own loops, not BLAS dot products: a threaded BLAS spends 10x the CPU on these
    20 000-long vectors when the machine's cores are busy."""

    def __init__(self, w: np.ndarray, r2: np.ndarray, d2: np.ndarray):
        total = max(float(w.sum()), 1e-300)
        self.w, self.r2 = w, r2
        self.mean_r2 = _dot(w, r2) / total
        self.floor = 1e-12 * max(self.mean_r2, 1e-300)
        self.scale = np.array([1.0, max(_dot(w, d2) / total, 1e-300)])  # zeta d2 ~ sigma_o^2
        self.d2s = d2 / self.scale[1]
        self.d2s2 = self.d2s * self.d2s

    def variance(self, y: np.ndarray) -> np.ndarray:
        return np.maximum(y[0] + y[1] * self.d2s, self.floor)

    def nll(self, y: np.ndarray) -> float:
        v = self.variance(y)
        return _dot(self.w, np.log(v)) + _dot(self.w, self.r2 / v)

    def gradient_hessian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = 1.0 / self.variance(y)
        wq2 = self.w * q * q
        rq = self.r2 * q
        e = wq2 * (1.0 / q - self.r2)  # d/dv of w (log v + r2 / v) = w (q - r2 q^2)
        h = wq2 * (2.0 * rq - 1.0)  # d2/dv2 = w (2 r2 q^3 - q^2)
        h1 = _dot(h, self.d2s)
        return (np.array([e.sum(), _dot(e, self.d2s)]),
                np.array([[h.sum(), h1], [h1, _dot(h, self.d2s2)]]))


def _newton_direction(g: np.ndarray, hess: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Newton's step on the free variables, or a scaled gradient step where the Hessian is not
    positive definite."""
    step = np.zeros(2)
    if free.all():
        det = hess[0, 0] * hess[1, 1] - hess[0, 1] ** 2
        if hess[0, 0] > 0 and det > 0:
            step[0] = -(hess[1, 1] * g[0] - hess[0, 1] * g[1]) / det
            step[1] = -(hess[0, 0] * g[1] - hess[0, 1] * g[0]) / det
            return step
        return -g / max(float(np.abs(np.diag(hess)).max()), 1e-300)
    for i in np.flatnonzero(free):
        step[i] = -g[i] / (hess[i, i] if hess[i, i] > 0 else max(float(np.abs(np.diag(hess)).max()), 1e-300))
    return step


def _newton_step(like: _Likelihood, y: np.ndarray, cost: float) -> tuple[np.ndarray, float]:
    """One projected Newton step, halved until the negative log likelihood does not rise; a
    variable at 0 that the gradient pushes below stays at 0."""
    g, hess = like.gradient_hessian(y)
    step = _newton_direction(g, hess, ~((y <= 0) & (g > 0)))
    t = 1.0
    for _ in range(40):
        cand = np.maximum(y + t * step, 0.0)
        c = like.nll(cand)
        if c <= cost:
            return cand, c
        t *= 0.5
    return y, cost
