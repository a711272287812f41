"""Probabilities that moving occluders (discs of diameter D, Gaussian centres) block sight lines.

Two models, chosen by name (`MODELS`) in `stadium_probability(..., model)`; the pair terms are
in `clusterhead.metric`:

- `paper`: eq. (b) of the paper: occluder s blocks camera i's view of x when its centre lies in
  the D-wide rectangle along the segment; the Gaussian is integrated exactly along the segment and
  taken as constant across it. Pairs use approximation (c): P(s blocks i or j) = q_i + q_j.
- `exact`: the true blocking region, a stadium (the segment swept by a disc of radius D/2):
  where D is small against the occluder's spread, eq. (b) plus the two end caps; elsewhere
  integrated numerically across its width (Gauss-Legendre after w = r sin t, which removes the
  square-root ends). For pairs the true union, q_i + q_j - P(s in both stadiums): the
  intersection of two stadiums that share the endpoint x is the disc around x (`cover_probability`)
  plus a lens between the two sight lines (`lens_geometry`, `lens_probability`; docs/math.md).

Everything is vectorised over (cameras, points, occluders); occluders far from a sight line
(Mahalanobis screen) are skipped.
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

    def __post_init__(self):
        # Precomputed once per tick: precision entries, density normaliser, smallest std.
        c = self.covs
        det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] ** 2 if len(c) else np.zeros(0)
        object.__setattr__(self, "_precision", (c[:, 1, 1] / det, -c[:, 0, 1] / det, c[:, 0, 0] / det) if len(c)
                           else (np.zeros(0),) * 3)
        object.__setattr__(self, "_norm", 1.0 / (2 * math.pi * np.sqrt(det)) if len(c) else np.zeros(0))
        object.__setattr__(self, "min_std", np.sqrt(np.linalg.eigvalsh(c)[:, 0]) if len(c) else np.zeros(0))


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


def stadium_probability(start: np.ndarray, end: np.ndarray, occ: OccluderPriors, model: str = "exact",
                        radius: float | np.ndarray | None = None) -> np.ndarray:
    """P(occluder centre within D/2 of segment start→end) for each segment and occluder.

    start, end broadcast to (..., 2); returns (..., M). `paper` uses the rectangle of eq. (b).
    `radius` (default D/2) may be an array broadcasting to the segments' shape (...).
    """
    if model not in MODELS:
        raise ValueError(f"unknown occlusion model {model!r}")
    seg = end - start
    length = np.sqrt((seg**2).sum(-1))
    safe = np.maximum(length, 1e-300)[..., None]
    direction = np.where(length[..., None] > 0, seg / safe, np.array([1.0, 0.0]))
    m_u, m_w, s_uu, s_uw, s_ww = _frame_moments(start, direction, occ)
    shape = m_u.shape
    ell = np.broadcast_to(length[..., None], shape)
    r = np.broadcast_to(np.asarray(occ.diameter / 2.0 if radius is None else radius, float)[..., None], shape)
    # Screen: the stadium lies within r / sigma_min of the segment in whitened coordinates, so an
    # occluder whose Mahalanobis distance to the segment exceeds that by 5 blocks with P < 4e-6.
    det = s_uu * s_ww - s_uw * s_uw
    t_star = np.clip(m_u - s_uw * m_w / s_ww, 0.0, ell)
    du = t_star - m_u
    maha2 = (s_ww * du * du + 2 * s_uw * du * m_w + s_uu * m_w * m_w) / det
    reach = r / occ.min_std + 5.0
    near = np.flatnonzero(((maha2 < reach * reach) & (r > 0)).ravel())
    q = np.zeros(shape)
    if len(near) == 0:
        return q
    m_u, m_w, s_uu, s_uw, s_ww, ell, r = (np.ravel(a).take(near) for a in (m_u, m_w, s_uu, s_uw, s_ww, ell, r))
    sd_w = np.sqrt(s_ww)
    slope = s_uw / s_ww
    sd_c = np.sqrt(np.maximum(s_uu - s_uw * slope, 1e-300))
    # Eq. (b): the Gaussian integrated along the segment, constant across its width 2r.
    pdf_w0 = _INV_SQRT_2PI / sd_w * np.exp(-0.5 * (m_w / sd_w) ** 2)
    mc = m_u - slope * m_w
    out = 2 * r * pdf_w0 * (ndtr((ell - mc) / sd_c) - ndtr(-mc / sd_c))
    if model == "exact":
        # Where D is small against the occluder's spread, add the stadium's end caps (half discs
        # of area π r²/2, density constant across them); elsewhere integrate across the stadium
        # over w in [-r, r] ∩ [m_w - 6 sd_w, m_w + 6 sd_w] with w = r sin t (no square-root ends).
        lo = np.clip((m_w - 6 * sd_w) / r, -1.0, 1.0)
        hi = np.clip((m_w + 6 * sd_w) / r, -1.0, 1.0)
        t_lo, t_hi = np.arcsin(lo), np.arcsin(hi)
        # The integrand varies across w on the scales sd_w (the Gaussian) and sd_c / |slope|
        # (where the conditional along-segment mean sweeps past the ends).
        scale = np.minimum(sd_w, sd_c / np.maximum(np.abs(slope), 1e-12))
        narrow = (t_hi - t_lo) * r / scale  # window width in t, in units of scale / r
        caps = pdf_w0 * _INV_SQRT_2PI / sd_c * (np.exp(-0.5 * (mc / sd_c) ** 2) + np.exp(-0.5 * ((ell - mc) / sd_c) ** 2))
        out += 0.5 * math.pi * r * r * caps
        half = 0.5 * (t_hi - t_lo)
        mid = 0.5 * (t_hi + t_lo)
        for n_nodes, lower, upper in _node_groups():
            sel = np.flatnonzero((narrow >= lower) & (narrow < upper))
            if len(sel) == 0:
                continue
            nodes, weights = _LEGENDRE[n_nodes]
            rs = r[sel, None]
            t = mid[sel, None] + half[sel, None] * nodes[None, :]
            w = rs * np.sin(t)
            h = rs * np.cos(t)
            dw = w - m_w[sel, None]
            zw = dw / sd_w[sel, None]
            cm = m_u[sel, None] + slope[sel, None] * dw
            inv = 1.0 / sd_c[sel, None]
            along = ndtr((ell[sel, None] + h - cm) * inv) - ndtr((-h - cm) * inv)
            out[sel] = ((h * np.exp(-0.5 * zw * zw) * along) @ weights) * half[sel] * _INV_SQRT_2PI / sd_w[sel]
    q.ravel()[near] = out
    return np.clip(q, 0.0, 1.0)


_LEGENDRE = {n: np.polynomial.legendre.leggauss(n) for n in (3, 4, 6, 8, 12)}
THIN_STADIUM = 0.4  # window / scale below which the closed form (rectangle + caps) is used
NODE_THRESHOLDS = ((1.0, 3), (2.5, 4), (5.0, 6), (8.0, 8))  # (max window/scale, nodes); beyond: 12


def _node_groups():
    lower = THIN_STADIUM
    for upper, n in NODE_THRESHOLDS:
        if upper > lower:
            yield n, lower, upper
            lower = upper
    yield 12, lower, np.inf


def cover_probability(points: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """P(occluder s covers point x): its centre within D/2 of x (the stadium's end disc). (P, M)."""
    return stadium_probability(points, points, occ, "exact")


def density(points: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """Occluder centre densities at points (..., 2): (..., M)."""
    dx = points[..., 0, None] - occ.means[:, 0]
    dy = points[..., 1, None] - occ.means[:, 1]
    pxx, pxy, pyy = occ._precision
    maha = pxx * dx * dx + 2 * pxy * dx * dy + pyy * dy * dy
    return np.exp(-0.5 * maha) * occ._norm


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


SMALL_ANGLE_COS = math.cos(math.radians(45.0))


@dataclass(frozen=True)
class LensGeometry:
    """The lens between two sight lines meeting at x, per entry (E,)."""

    cos_angle: np.ndarray
    area: np.ndarray
    half_angle: np.ndarray
    reach: np.ndarray  # how far along the bisector the lens extends
    bisector: np.ndarray  # (E, 2)

    def take(self, sel) -> "LensGeometry":
        return LensGeometry(self.cos_angle[sel], self.area[sel], self.half_angle[sel], self.reach[sel],
                            self.bisector[sel])


def lens_geometry(toward_i: np.ndarray, toward_j: np.ndarray, shorter: np.ndarray, radius: float) -> LensGeometry:
    """toward_i, toward_j: unit vectors from x to each camera (..., 2); shorter: the shorter sight line."""
    cos_angle = (toward_i * toward_j).sum(-1)
    area = lens_area(cos_angle, shorter, radius)
    bis = toward_i + toward_j
    bis = bis / np.maximum(np.linalg.norm(bis, axis=-1, keepdims=True), 1e-300)
    half = 0.5 * np.arccos(np.clip(cos_angle, -1.0, 1.0))
    reach = np.minimum(shorter, radius / np.maximum(np.sin(half), 1e-12))
    return LensGeometry(cos_angle, area, half, reach, bis)


def lens_probability(points: np.ndarray, lens: LensGeometry, occ: OccluderPriors, which: np.ndarray) -> np.ndarray:
    """P(occluder centre in the lens between two sight lines that meet at x, outside x's disc).

    One entry per row: point x (E, 2), its lens geometry, and the index of the occluder (E,).
    The lens lies along the bisector, from the disc's edge out to where the two strips part (or
    to the nearer camera when the cameras are close together). Wide lenses (> 45°) are small:
    their area times the density at their centroid. Narrow ones are long slivers: their width
    times the density, integrated along the bisector.
    """
    r = occ.diameter / 2.0
    out = np.zeros(len(points))
    small = lens.cos_angle > SMALL_ANGLE_COS
    wide = ~small & (lens.area > 0)
    if wide.any():
        centroid = points[wide] + (0.5 * (r + lens.reach[wide]))[:, None] * lens.bisector[wide]
        out[wide] = density_of(centroid, occ, which[wide]) * lens.area[wide]
    if small.any():
        # At distance t along the bisector the lens spans |y| < (r - t sin(φ/2)) / cos(φ/2),
        # less the disc around x (|y| < sqrt(r² - t²) for t < r); integrate on [0, r] and [r, reach].
        sin_h, cos_h = np.sin(lens.half_angle[small]), np.cos(lens.half_angle[small])
        xs, bs, ws = points[small], lens.bisector[small], which[small]
        far = np.maximum(lens.reach[small], r)
        acc = np.zeros(len(xs))
        nodes, weights = _LEGENDRE[LENS_NODES]
        for t0, t1 in ((np.zeros(len(xs)), np.full(len(xs), r)), (np.full(len(xs), r), far)):
            mid, span = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
            for node, weight in zip(nodes, weights):
                t = mid + span * node
                strip = np.maximum(r - t * sin_h, 0.0) / cos_h
                disc = np.sqrt(np.maximum(r * r - t * t, 0.0))
                width = 2.0 * np.maximum(strip - disc, 0.0)
                acc += weight * width * span * density_of(xs + t[:, None] * bs, occ, ws)
        out[small] = acc
    return out


def lens_upper_bound(lens: LensGeometry, mahalanobis: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """A cheap bound on lens_probability, broadcasting lens (...) against occluders (..., M):
    area x the largest density within `reach` of x (Mahalanobis distance of x to the occluder
    mean, less reach / sigma_min)."""
    gap = np.maximum(mahalanobis - lens.reach[..., None] / occ.min_std, 0.0)
    return lens.area[..., None] * occ._norm * np.exp(-0.5 * gap * gap)


def mahalanobis_distance(points: np.ndarray, occ: OccluderPriors) -> np.ndarray:
    """Mahalanobis distance of points (..., 2) from each occluder mean: (..., M)."""
    dx = points[..., 0, None] - occ.means[:, 0]
    dy = points[..., 1, None] - occ.means[:, 1]
    pxx, pxy, pyy = occ._precision
    return np.sqrt(np.maximum(pxx * dx * dx + 2 * pxy * dx * dy + pyy * dy * dy, 0.0))


def density_of(points: np.ndarray, occ: OccluderPriors, which: np.ndarray) -> np.ndarray:
    """Density of occluder which[e] at points[e]: (E,)."""
    dx = points[:, 0] - occ.means[which, 0]
    dy = points[:, 1] - occ.means[which, 1]
    pxx, pxy, pyy = (p[which] for p in occ._precision)
    return np.exp(-0.5 * (pxx * dx * dx + 2 * pxy * dx * dy + pyy * dy * dy)) * occ._norm[which]


LENS_NODES = 3
