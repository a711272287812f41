"""Maximum-likelihood fit of a variance linear in (sigma_o^2, zeta): sigma_v^2 = sigma_o^2 + zeta d^2.

For Gaussian residuals the score equations are those of least squares of r^2 on [1, d^2]
weighted by 1/sigma_v^4, so iterating non-negative weighted least squares reaches the maximum.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def ml_variance_fit(r: np.ndarray, d: np.ndarray, iterations: int = 100) -> tuple[float, float]:
    """(sigma_o^2, zeta) maximising the Gaussian likelihood of residuals r at distances d, both >= 0."""
    r2, d2 = np.asarray(r, float) ** 2, np.asarray(d, float) ** 2
    design = np.column_stack([np.ones_like(d2), d2])
    scale = np.array([1.0, 1.0 / max(float(d2.mean()), 1e-300)])  # conditions the columns
    x = nnls(design * scale, r2)[0] * scale
    for _ in range(iterations):
        var = np.maximum(design @ x, 1e-12 * max(float(r2.mean()), 1e-300))
        w = 1.0 / var
        new = nnls(design * scale * w[:, None], r2 * w)[0] * scale
        if np.allclose(new, x, rtol=1e-10, atol=1e-300):
            x = new
            break
        x = new
    if x[0] == 0 and x[1] == 0:  # all residuals zero: nothing to fit
        x[0] = 1e-300
    return float(x[0]), float(x[1])
