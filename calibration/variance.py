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
    r2, d2 = np.asarray(r2, float), np.asarray(d2, float)
    floor = 1e-12 * max(float((w * r2).sum() / max(w.sum(), 1e-300)), 1e-300)
    scale = np.array([1.0, max(float((w * d2).sum() / max(w.sum(), 1e-300)), 1e-300)])  # zeta d2 ~ sigma_o^2
    y = np.maximum(np.asarray(start, float), 0.0) * scale  # y = (sigma_o^2, zeta * mean d2)
    d2s = d2 / scale[1]

    def nll(y: np.ndarray) -> float:
        v = np.maximum(y[0] + y[1] * d2s, floor)
        return float((w * (np.log(v) + r2 / v)).sum())

    if not y.any():
        y = np.array([max(float((w * r2).sum() / max(w.sum(), 1e-300)), floor), 0.0])
    cost = nll(y)
    for _ in range(iterations):
        y_new, cost_new = _newton_step(y, cost, w, r2, d2s, floor, nll)
        done = np.all(np.abs(y_new - y) <= 1e-10 * max(float(np.abs(y).max()), 1e-300))
        y, cost = y_new, cost_new
        if done:
            break
    x = y / scale
    if x[0] == 0 and x[1] == 0:
        x[0] = 1e-300
    return float(x[0]), float(x[1])


def _newton_step(y, cost, w, r2, d2s, floor, nll):
    """One projected Newton step (gradient descent where the Hessian is not positive), halved
    until the negative log likelihood does not rise; a variable at 0 pushed below stays at 0."""
    v = np.maximum(y[0] + y[1] * d2s, floor)
    q = 1.0 / v
    e = w * (q - r2 * q * q)  # d/dv of w (log v + r2 / v)
    h = w * (2.0 * r2 * q ** 3 - q * q)
    g = np.array([e.sum(), (e * d2s).sum()])
    hess = np.array([[h.sum(), (h * d2s).sum()], [(h * d2s).sum(), (h * d2s * d2s).sum()]])
    free = ~((y <= 0) & (g > 0))
    step = np.zeros(2)
    if free.any():
        hf, gf = hess[np.ix_(free, free)], g[free]
        try:
            ok = np.all(np.linalg.eigvalsh(hf) > 0)
            sf = -np.linalg.solve(hf, gf) if ok else -gf / max(float(np.abs(np.diag(hf)).max()), 1e-300)
        except np.linalg.LinAlgError:
            sf = -gf / max(float(np.abs(np.diag(hf)).max()), 1e-300)
        step[free] = sf
    t = 1.0
    for _ in range(40):
        cand = np.maximum(y + t * step, 0.0)
        c = nll(cand)
        if c <= cost:
            return cand, c
        t *= 0.5
    return y, cost
