"""Probabilities that moving occluders (discs of diameter D, Gaussian centres) block sight lines.

Two models behind one interface (`OcclusionModel`):

- `paper`: eq. (b) of the paper: occluder s blocks camera i's view of x when its centre lies in
  the D-wide rectangle along the segment; the Gaussian is integrated exactly along the segment and
  taken as constant across it. Pairs use approximation (c): P(s blocks i or j) = q_i + q_j.
- `exact`: the true blocking region, a stadium (the segment swept by a disc of radius D/2),
  integrated numerically across its width (Gauss-Legendre after w = r sin t, which removes the
  square-root ends), and for pairs the true union: q_i + q_j - P(s in both stadiums). The
  intersection of two stadiums that share the endpoint x is the disc around x plus a lens between
  the two sight lines; its area is closed-form (docs/math.md).

Everything is vectorised with broadcasting over (cameras, points, occluders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
MODELS = ("exact", "paper")


@dataclass(frozen=True)
class OccluderPriors:
    """M moving occluders as arrays: means (M, 2), covariances (M, 2, 2), one diameter."""

    means: np.ndarray
    covs: np.ndarray
    diameter: float

    @property
    def m(self) -> int:
        return len(self.means)

    @staticmethod
    def from_priors(priors, diameter: float) -> "OccluderPriors":
        priors = list(priors)
        if not priors or diameter <= 0:
            return OccluderPriors(np.zeros((0, 2)), np.zeros((0, 2, 2)), float(diameter))
        return OccluderPriors(np.array([p.mean for p in priors], float), np.array([p.cov for p in priors], float),
                              float(diameter))

    @property
    def inv_covs(self) -> np.ndarray:
        return np.linalg.inv(self.covs)

    @property
    def det_covs(self) -> np.ndarray:
        return np.linalg.det(self.covs)


def _frame_moments(start: np.ndarray, direction: np.ndarray, occ: OccluderPriors):
    """Occluder centre moments in each segment's frame (u along it, w across), broadcast (..., M)."""
    ex, ey = direction[..., 0, None], direction[..., 1, None]  # (..., 1)
    rx = occ.means[:, 0] - start[..., 0, None]
    ry = occ.means[:, 1] - start[..., 1, None]
    m_u = rx * ex + ry * ey
    m_w = ry * ex - rx * ey  # normal = (-ey, ex)
    sxx, sxy, syy = occ.covs[:, 0, 0], occ.covs[:, 0, 1], occ.covs[:, 1, 1]
    exx, eyy, exy = ex * ex, ey * ey, ex * ey
    s_uu = exx * sxx + 2 * exy * sxy + eyy * syy
    s_ww = eyy * sxx - 2 * exy * sxy + exx * syy
    s_uw = exy * (syy - sxx) + (exx - eyy) * sxy
    return m_u, m_w, s_uu, s_uw, s_ww


def stadium_probability(start: np.ndarray, end: np.ndarray, occ: OccluderPriors, model: str = "exact") -> np.ndarray:
    """P(occluder centre within D/2 of segment start→end) for each segment and occluder.

    start, end broadcast to (..., 2); returns (..., M). `paper` uses the rectangle of eq. (b).
    """
    seg = end - start
    length = np.sqrt((seg**2).sum(-1))
    safe = np.maximum(length, 1e-300)[..., None]
    direction = np.where(length[..., None] > 0, seg / safe, np.array([1.0, 0.0]))
    m_u, m_w, s_uu, s_uw, s_ww = _frame_moments(start, direction, occ)
    ell = np.broadcast_to(length[..., None], m_u.shape)
    r = occ.diameter / 2.0
    # Screen: the stadium lies within r / sigma_min of the segment in whitened coordinates, so an
    # occluder whose Mahalanobis distance to the segment exceeds that by 5 blocks with P < 4e-6.
    det = s_uu * s_ww - s_uw * s_uw
    t_star = np.clip(m_u - s_uw * m_w / s_ww, 0.0, ell)
    du = t_star - m_u
    maha2 = (s_ww * du * du + 2 * s_uw * du * m_w + s_uu * m_w * m_w) / det
    reach = r / np.sqrt(np.linalg.eigvalsh(occ.covs)[:, 0]) + 5.0
    near = maha2 < reach * reach
    sd_w = np.sqrt(s_ww)
    q = np.zeros(m_u.shape)
    if not near.any():
        return q
    m_u, m_w, s_uu, s_uw, s_ww, ell, sd_w = (a[near] for a in (m_u, m_w, s_uu, s_uw, s_ww, ell, sd_w))
    slope = s_uw / s_ww
    sd_c = np.sqrt(np.maximum(s_uu - s_uw * slope, 1e-300))
    if model == "paper":
        pdf_w0 = _INV_SQRT_2PI / sd_w * np.exp(-0.5 * (m_w / sd_w) ** 2)
        mc = m_u - slope * m_w
        q[near] = occ.diameter * pdf_w0 * (ndtr((ell - mc) / sd_c) - ndtr(-mc / sd_c))
        return np.clip(q, 0.0, 1.0)
    if model != "exact":
        raise ValueError(f"unknown occlusion model {model!r}")
    # Integrate across the stadium over w in [-r, r] ∩ [m_w - 6 sd_w, m_w + 6 sd_w], with w = r sin t.
    lo = np.clip((m_w - 6 * sd_w) / r, -1.0, 1.0)
    hi = np.clip((m_w + 6 * sd_w) / r, -1.0, 1.0)
    t_lo, t_hi = np.arcsin(lo), np.arcsin(hi)
    half = 0.5 * (t_hi - t_lo)
    mid = 0.5 * (t_hi + t_lo)
    # The integrand varies across w on the scales sd_w (the Gaussian) and sd_c / |slope| (where
    # the conditional along-segment mean sweeps past the ends): nodes follow the window in those units.
    scale = np.minimum(sd_w, sd_c / np.maximum(np.abs(slope), 1e-12))
    narrow = (t_hi - t_lo) * r / scale  # window width in t, in units of scale / r
    out = np.empty(len(m_u))
    for n_nodes, sel in _node_groups(narrow):
        if not sel.any():
            continue
        nodes, weights = _LEGENDRE[n_nodes]
        t = mid[sel, None] + half[sel, None] * nodes[None, :]
        w = r * np.sin(t)
        h = r * np.cos(t)
        dw = w - m_w[sel, None]
        zw = dw / sd_w[sel, None]
        mc = m_u[sel, None] + slope[sel, None] * dw
        inv = 1.0 / sd_c[sel, None]
        along = ndtr((ell[sel, None] + h - mc) * inv) - ndtr((-h - mc) * inv)
        out[sel] = ((h * np.exp(-0.5 * zw * zw) * along) @ weights) * half[sel] * _INV_SQRT_2PI / sd_w[sel]
    q[near] = out
    return np.clip(q, 0.0, 1.0)


_LEGENDRE = {n: np.polynomial.legendre.leggauss(n) for n in (3, 4, 6, 8, 12)}
NODE_THRESHOLDS = ((1.0, 3), (2.5, 4), (5.0, 6), (8.0, 8))  # (max window/scale, nodes); beyond: 12


def _node_groups(narrow: np.ndarray):
    lower = 0.0
    for upper, n in NODE_THRESHOLDS:
        yield n, (narrow >= lower) & (narrow < upper)
        lower = upper
    yield 12, narrow >= lower


def cover_probability(points: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """P(occluder s covers point x): its centre within D/2 of x (the stadium's end disc). (P, M)."""
    return stadium_probability(points, points, occ, "exact")


def density(points: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """Occluder centre densities at points: (P, M)."""
    rel = points[:, None, :] - occ.means[None, :, :]
    maha = np.einsum("pma,mab,pmb->pm", rel, occ.inv_covs, rel)
    return np.exp(-0.5 * maha) / (2 * math.pi * np.sqrt(occ.det_covs))


def lens_area(cos_angle: np.ndarray, min_length: np.ndarray, radius: float) -> np.ndarray:
    """Area within `radius` of two segments from a common end x, outside the disc around x.

    cos_angle: cosine of the angle φ between the segments at x; min_length: the shorter length.
    Closed form (docs/math.md): (ℓ² - r²)·max(0, β* - φ/2) + r²(cot β0 + β0 - π/2),
    β* = asin(min(1, r/ℓ)), β0 = max(φ/2, β*).
    """
    r = radius
    half = 0.5 * np.arccos(np.clip(cos_angle, -1.0, 1.0))
    ell = np.maximum(min_length, r)
    beta_star = np.arcsin(np.clip(r / ell, 0.0, 1.0))
    beta0 = np.maximum(half, beta_star)
    tail = r * r * (np.cos(beta0) / np.maximum(np.sin(beta0), 1e-12) + beta0 - math.pi / 2)
    strip = (ell * ell - r * r) * np.maximum(0.0, beta_star - half)
    return np.maximum(strip + tail, 0.0)
