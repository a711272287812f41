"""Probabilities that moving occluders (discs of diameter D, Gaussian centres) block sight lines.

Two models, chosen by name (`MODELS`):

- `paper`: eq. (b) of the paper: occluder s blocks camera i's view of x when its centre lies in
  the D-wide rectangle along the segment; the Gaussian is integrated exactly along the segment and
  taken as constant across it. Pairs use approximation (c): P(s blocks i or j) = q_i + q_j.
- `exact`: the true blocking region, a stadium (the segment swept by a disc of radius D/2):
  where D is small against the occluder's spread, eq. (b) plus the two end caps; elsewhere
  integrated numerically across its width (Gauss-Legendre after w = r sin t, which removes the
  square-root ends). For pairs the true union, q_i + q_j - P(s in both stadiums): the
  intersection of two stadiums that share the endpoint x is the disc around x (`cover_probability`)
  plus a lens between the two sight lines (`lens_geometry`, `lens_probability`; docs/math.md).

The per-element arithmetic is compiled (numba): each probability is a short scalar function
(`_stadium_one`, `_lens_shape`, `_lens_probability_one`), and the array functions below loop
over them, skipping occluders far from a sight line (a Mahalanobis screen). The pair factor of
the metric, `pair_log_factor`, lives here too, so that every compiled kernel that calls another
sits in one file (numba's cache checks only the caller's file).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camnet.scene import OCCLUSION_MODELS
from clusterhead.core.kernels import compiled
from clusterhead.core.parallel import for_rows

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)
MODELS = OCCLUSION_MODELS  # the names are the scene file's contract (camnet.scene)
LENS_RESOLUTION = 1e-3  # lens probabilities below this are not computed

# `compiled` (clusterhead.core.kernels): numba, cached beside the sources; error_model="numpy":
# x / 0 gives inf as in numpy instead of raising (the code guards every division that matters).

@dataclass(frozen=True)
class OccluderTables:
    """M moving occluders' priors as the kernels' tables: means (M, 2), covariances (M, 2, 2), one
    diameter (scene units); not the wire's `camnet.protocol.OccluderPriors`."""

    means: np.ndarray
    covs: np.ndarray
    diameter: float

    @property
    def m(self) -> int:
        return len(self.means)

    @staticmethod
    def from_priors(priors, diameter: float) -> "OccluderTables":
        priors = list(priors)
        if not priors or diameter <= 0:
            return OccluderTables(np.zeros((0, 2)), np.zeros((0, 2, 2)), float(diameter))
        return OccluderTables(np.array([p.mean for p in priors], float), np.array([p.cov for p in priors], float),
                              float(diameter))

    def __post_init__(self):
        # Precomputed once per tick, as contiguous arrays for the kernels: covariance entries
        # (M, 3), precision entries (M, 3), density normaliser, smallest std, centres (M, 2).
        c = np.asarray(self.covs, float).reshape(-1, 2, 2)
        det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] ** 2
        object.__setattr__(self, "_moments", np.ascontiguousarray(
            np.column_stack([c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]]).reshape(-1, 3)))
        object.__setattr__(self, "_precision_table", np.ascontiguousarray(
            np.column_stack([c[:, 1, 1] / det, -c[:, 0, 1] / det, c[:, 0, 0] / det]).reshape(-1, 3)))
        object.__setattr__(self, "_norm", 1.0 / (2 * math.pi * np.sqrt(det)))
        object.__setattr__(self, "min_std", np.sqrt(np.linalg.eigvalsh(c)[:, 0]) if len(c) else np.zeros(0))
        object.__setattr__(self, "_centres", np.ascontiguousarray(np.asarray(self.means, float).reshape(-1, 2)))


# ---------------------------------------------------------------------------- stadiums

THIN_STADIUM = 0.4  # window / scale below which the closed form (rectangle + caps) is used
NODE_THRESHOLDS = ((1.0, 3), (2.5, 4), (5.0, 6), (8.0, 8))  # (max window/scale, nodes); beyond: 12
_GL_UPPER = np.array([u for u, _ in NODE_THRESHOLDS] + [np.inf])
_GL_COUNT = np.array([n for _, n in NODE_THRESHOLDS] + [12])
_GL_NODES = np.zeros((len(_GL_COUNT), 12))
_GL_WEIGHTS = np.zeros((len(_GL_COUNT), 12))
for _g, _n in enumerate(_GL_COUNT):
    _GL_NODES[_g, :_n], _GL_WEIGHTS[_g, :_n] = np.polynomial.legendre.leggauss(int(_n))
_GL_SIN_FULL = np.sin(0.5 * np.pi * _GL_NODES)  # the nodes' sin and cos when the window is all of [-r, r]
_GL_COS_FULL = np.cos(0.5 * np.pi * _GL_NODES)
LENS_NODES = 3
_LENS_NODES, _LENS_WEIGHTS = np.polynomial.legendre.leggauss(LENS_NODES)


_TAIL = 8.5  # beyond 8.5 sigma a Gaussian tail is below 1e-17: taken as 0 (or Φ as 1, exactly)


@compiled
def _ndtr(x):
    if x > _TAIL:
        return 1.0
    if x < -_TAIL:
        return 0.0
    return 0.5 * math.erfc(-x * _INV_SQRT_2)


@compiled
def _bell(z):
    """exp(-z²/2), 0 beyond the tail."""
    return math.exp(-0.5 * z * z) if abs(z) < _TAIL else 0.0


@compiled
def _asin_clipped(x):
    if x <= -1.0:
        return -0.5 * math.pi
    if x >= 1.0:
        return 0.5 * math.pi
    return math.asin(x)


@compiled
def _segment_frame(sx, sy, tx, ty):
    """Length and unit direction of the segment s -> t ((1, 0) for a point)."""
    dx, dy = tx - sx, ty - sy
    ell = math.sqrt(dx * dx + dy * dy)
    if ell > 0.0:
        return ell, dx / ell, dy / ell
    return ell, 1.0, 0.0


@compiled
def _stadium_one(sx, sy, ell, ex, ey, r, mx, my, sxx, sxy, syy, inv_det, sqrt_det, reach2, exact):
    """P(centre ~ N((mx, my), [[sxx, sxy], [sxy, syy]]) within r of the segment that starts at
    (sx, sy) and runs `ell` along the unit vector (ex, ey)). inv_det, sqrt_det: of the covariance;
    reach2 = _screen_reach2(r, min_std): the screen's squared Mahalanobis distance.
    (Written with few divisions: this is the metric's innermost loop.)"""
    if not r > 0.0:
        return 0.0
    # Occluder centre moments in the segment's frame (u along it, w across).
    rx, ry = mx - sx, my - sy
    m_u = rx * ex + ry * ey
    m_w = ry * ex - rx * ey
    exx, eyy, exy = ex * ex, ey * ey, ex * ey
    s_uu = exx * sxx + 2 * exy * sxy + eyy * syy
    s_ww = eyy * sxx - 2 * exy * sxy + exx * syy
    s_uw = exy * (syy - sxx) + (exx - eyy) * sxy
    inv_ww = 1.0 / s_ww
    slope = s_uw * inv_ww
    # Screen: the stadium lies within r / sigma_min of the segment in whitened coordinates, so an
    # occluder whose Mahalanobis distance to the segment exceeds that by 5 blocks with P < 4e-6.
    t_star = min(max(m_u - slope * m_w, 0.0), ell)
    du = t_star - m_u
    maha2 = (s_ww * du * du + 2 * s_uw * du * m_w + s_uu * m_w * m_w) * inv_det
    if not maha2 < reach2:
        return 0.0
    inv_w = math.sqrt(inv_ww)
    sd_w = s_ww * inv_w
    sd_c = max(sqrt_det * inv_w, 1e-150)  # conditional std along the segment: sqrt(s_uu - s_uw² / s_ww)
    inv_c = 1.0 / sd_c
    mc = m_u - slope * m_w
    if exact:
        # Where D is small against the occluder's spread, eq. (b) plus the stadium's end caps (half
        # discs of area π r²/2, density constant across them); elsewhere integrate across the stadium
        # over w in [-r, r] ∩ [m_w - 6 sd_w, m_w + 6 sd_w] with w = r sin t (no square-root ends).
        # The integrand varies across w on the scales sd_w (the Gaussian) and sd_c / |slope|
        # (where the conditional along-segment mean sweeps past the ends); `window` is the width
        # in t in units of scale / r.
        scale = min(sd_w, sd_c / max(abs(slope), 1e-12))
        thin = THIN_STADIUM * scale
        # window <= π r (t in [-π/2, π/2]), so where π r is below `thin` the asin's cannot change
        # the choice (the same rounded comparison): skipped.
        if not math.pi * r < thin:
            inv_r = 1.0 / r
            t_lo = _asin_clipped((m_w - 6 * sd_w) * inv_r)
            t_hi = _asin_clipped((m_w + 6 * sd_w) * inv_r)
            window = (t_hi - t_lo) * r
            if not window < thin:  # wide: eq. (b) is not needed (computed only where used)
                return min(max(_stadium_across(ell, r, m_u, m_w, slope, inv_c, inv_w, t_lo, t_hi, window / scale),
                               0.0), 1.0)
    # Eq. (b): the Gaussian integrated along the segment, constant across its width 2r.
    pdf_w0 = _INV_SQRT_2PI * inv_w * _bell(m_w * inv_w)
    out = 2 * r * pdf_w0 * (_ndtr((ell - mc) * inv_c) - _ndtr(-mc * inv_c))
    if exact:
        caps = pdf_w0 * _INV_SQRT_2PI * inv_c * (_bell(mc * inv_c) + _bell((ell - mc) * inv_c))
        out += 0.5 * math.pi * r * r * caps
    return min(max(out, 0.0), 1.0)


@compiled
def _stadium_across(ell, r, m_u, m_w, slope, inv_c, inv_w, t_lo, t_hi, narrow):
    """_stadium_one's wide case: Gauss-Legendre across the stadium in t (w = r sin t), `narrow` =
    window / scale choosing the node count."""
    group = 0
    while narrow >= _GL_UPPER[group]:
        group += 1
    half = 0.5 * (t_hi - t_lo)
    mid = 0.5 * (t_hi + t_lo)
    full = t_lo == -0.5 * math.pi and t_hi == 0.5 * math.pi
    acc = 0.0
    for node in range(_GL_COUNT[group]):
        if full:
            w = r * _GL_SIN_FULL[group, node]
            h = r * _GL_COS_FULL[group, node]
        else:
            t = mid + half * _GL_NODES[group, node]
            w = r * math.sin(t)
            h = r * math.cos(t)
        dw = w - m_w
        cm = m_u + slope * dw
        along = _ndtr((ell + h - cm) * inv_c) - _ndtr((-h - cm) * inv_c)
        acc += _GL_WEIGHTS[group, node] * h * _bell(dw * inv_w) * along
    return acc * half * _INV_SQRT_2PI * inv_w


@compiled
def _screen_reach2(r, min_std):
    """The stadium screen's squared Mahalanobis reach: (r / sigma_min + 5)^2."""
    reach = r / min_std + 5.0
    return reach * reach


@compiled
def _determinants(moments):
    """1/det and sqrt(det) of each occluder covariance, from its (sxx, sxy, syy) rows."""
    det = moments[:, 0] * moments[:, 2] - moments[:, 1] * moments[:, 1]
    return 1.0 / det, np.sqrt(det)


@compiled
def _stadium_table(start, end, radius, centres, moments, min_std, exact):
    out = np.zeros((start.shape[0], centres.shape[0]))
    inv_det, sqrt_det = _determinants(moments)
    for p in range(start.shape[0]):
        sx, sy = start[p, 0], start[p, 1]
        ell, ex, ey = _segment_frame(sx, sy, end[p, 0], end[p, 1])
        for s in range(centres.shape[0]):
            out[p, s] = _stadium_one(sx, sy, ell, ex, ey, radius[p], centres[s, 0], centres[s, 1], moments[s, 0],
                                     moments[s, 1], moments[s, 2], inv_det[s], sqrt_det[s],
                                     _screen_reach2(radius[p], min_std[s]), exact)
    return out


@compiled
def _fan_screened(sx, sy, cx, cy, spread, mx, my, sxx, sxy, syy, inv_det, min_std, reach2):
    """Whether _stadium_one's screen refuses occluder (mx, my) on every segment from (sx, sy) to a point
    within `spread` of (cx, cy), with a margin for rounding (docs/math.md section 8, the fan bound)."""
    ell, ex, ey = _segment_frame(sx, sy, cx, cy)
    rx, ry = mx - sx, my - sy
    m_u, m_w, exx, eyy, exy = rx * ex + ry * ey, ry * ex - rx * ey, ex * ex, ey * ey, ex * ey
    s_uu, s_ww = exx * sxx + 2 * exy * sxy + eyy * syy, eyy * sxx - 2 * exy * sxy + exx * syy
    s_uw = exy * (syy - sxx) + (exx - eyy) * sxy
    du = min(max(m_u - s_uw / s_ww * m_w, 0.0), ell) - m_u
    low = math.sqrt(max((s_ww * du * du + 2 * s_uw * du * m_w + s_uu * m_w * m_w) * inv_det, 0.0)) - spread / min_std
    return low > 0.0 and low * low > reach2 * (1.0 + 1e-3)


@compiled
def _stadium_grid(rows, cameras, points, needed, radius, centres, moments, min_std, exact, out):
    """out[i] (points, M) for cameras i in `rows` (split over threads); 0 on entry, kept where the fan bound holds."""
    inv_det, sqrt_det = _determinants(moments)
    reach2 = np.empty(centres.shape[0])
    for s in range(centres.shape[0]):
        reach2[s] = _screen_reach2(radius, min_std[s])
    cx, cy = points[:, 0].mean(), points[:, 1].mean()
    spread = np.sqrt(((points[:, 0] - cx) ** 2 + (points[:, 1] - cy) ** 2).max()) if points.shape[0] else 0.0
    far = np.empty(centres.shape[0], np.bool_)
    for i in rows:
        sx, sy = cameras[i, 0], cameras[i, 1]
        for s in range(centres.shape[0]):
            far[s] = not radius > 0.0 or _fan_screened(sx, sy, cx, cy, spread, centres[s, 0], centres[s, 1], moments[
                s, 0], moments[s, 1], moments[s, 2], inv_det[s], min_std[s], reach2[s])
        for p in range(points.shape[0]):
            if not needed[i, p]:
                continue
            ell, ex, ey = _segment_frame(sx, sy, points[p, 0], points[p, 1])
            for s in range(centres.shape[0]):
                if far[s]:
                    continue
                out[i, p, s] = _stadium_one(sx, sy, ell, ex, ey, radius, centres[s, 0], centres[s, 1], moments[s, 0],
                                            moments[s, 1], moments[s, 2], inv_det[s], sqrt_det[s], reach2[s], exact)


def camera_stadium_probability(cameras: np.ndarray, points: np.ndarray, occ: OccluderTables, model: str = "exact",
                               needed: np.ndarray | None = None) -> np.ndarray:
    """stadium_probability from each camera (n, 2) to each point (P, 2): (n, P, M), computed only
    where `needed` (n, P) is true (0 elsewhere). Cameras are split over `parallel.threads()`."""
    exact = _check_model(model)
    if needed is None:
        needed = np.ones((len(cameras), len(points)), np.bool_)
    cameras, points = _flat(cameras, 2), _flat(points, 2)
    out = np.zeros((len(cameras), len(points), occ.m))
    for_rows(_stadium_grid, len(cameras), cameras, points, np.ascontiguousarray(needed, np.bool_), occ.diameter / 2.0,
             occ._centres, occ._moments, occ.min_std, exact, out)
    return out


def _check_model(model: str) -> bool:
    if model not in MODELS:
        raise ValueError(f"unknown occlusion model {model!r}")
    return model == "exact"


def stadium_probability(start: np.ndarray, end: np.ndarray, occ: OccluderTables, model: str = "exact",
                        radius: float | np.ndarray | None = None) -> np.ndarray:
    """P(occluder centre within D/2 of segment start→end) for each segment and occluder.

    start, end broadcast to (..., 2); returns (..., M). `paper` uses the rectangle of eq. (b).
    `radius` (default D/2) may be an array broadcasting to the segments' shape (...)."""
    exact = _check_model(model)
    start, end = np.broadcast_arrays(np.asarray(start, float), np.asarray(end, float))
    shape = start.shape[:-1]
    r = np.broadcast_to(np.asarray(occ.diameter / 2.0 if radius is None else radius, float), shape)
    flat = _stadium_table(_flat(start, 2), _flat(end, 2), _flat(r), occ._centres, occ._moments, occ.min_std, exact)
    return flat.reshape(shape + (occ.m,))


def _flat(a: np.ndarray, width: int = 0) -> np.ndarray:
    """A C-contiguous, writeable float copy (rows, width) or (rows,) of a possibly broadcast array."""
    return np.array(a.reshape((-1, width) if width else -1), float, order="C")


def cover_probability(points: np.ndarray, occ: OccluderTables) -> np.ndarray:
    """P(occluder s covers point x): its centre within D/2 of x (the stadium's end disc). (P, M)."""
    return stadium_probability(points, points, occ, "exact")


def mahalanobis_distance(points: np.ndarray, occ: OccluderTables) -> np.ndarray:
    """Mahalanobis distance of points (..., 2) from each occluder mean: (..., M)."""
    dx = points[..., 0, None] - occ.means[:, 0]
    dy = points[..., 1, None] - occ.means[:, 1]
    pxx, pxy, pyy = occ._precision_table.T
    return np.sqrt(np.maximum(pxx * dx * dx + 2 * pxy * dx * dy + pyy * dy * dy, 0.0))


# ---------------------------------------------------------------------------- lenses

SMALL_ANGLE_COS = math.cos(math.radians(45.0))


@compiled
def _beta_star(length, r):
    """asin(min(1, r / ℓ)): the angle at x under which a sight line of length ℓ sees the disc."""
    return math.asin(min(max(r / max(length, r), 0.0), 1.0))


@compiled
def _lens_area_half(half, sin_half, cos_half, min_length, beta_star, r):
    """_lens_area with the half angle φ/2, its sine and cosine and β* given."""
    ell = max(min_length, r)
    if half >= beta_star:
        beta0, sin_b, cos_b = half, sin_half, cos_half
    else:
        ratio = min(max(r / ell, 0.0), 1.0)
        beta0, sin_b, cos_b = beta_star, ratio, math.sqrt(max(1.0 - ratio * ratio, 0.0))
    tail = r * r * (cos_b / max(sin_b, 1e-12) + beta0 - math.pi / 2)
    strip = (ell * ell - r * r) * max(0.0, beta_star - half)
    return max(strip + tail, 0.0)


@compiled
def _half_angle(cos_angle):
    """φ/2 and its sine and cosine, from cos φ."""
    c = min(max(cos_angle, -1.0), 1.0)
    return 0.5 * math.acos(c), math.sqrt(0.5 * (1.0 - c)), math.sqrt(0.5 * (1.0 + c))


@compiled
def _lens_area(cos_angle, min_length, r):
    """Area within r of two segments from a common end x, outside the disc around x.

    cos_angle: cosine of the angle φ between the segments at x; min_length: the shorter length.
    Closed form (docs/math.md): (ℓ² - r²)·max(0, β* - φ/2) + r²(cot β0 + β0 - π/2),
    β* = asin(min(1, r/ℓ)), β0 = max(φ/2, β*).
    """
    half, sin_half, cos_half = _half_angle(cos_angle)
    return _lens_area_half(half, sin_half, cos_half, min_length, _beta_star(min_length, r), r)


@compiled
def _lens_shape(tix, tiy, tjx, tjy, shorter, beta_star, r):
    """The lens between sight lines toward (tix, tiy) and (tjx, tjy) (unit vectors from x), the
    shorter of length `shorter` (β* = _beta_star(shorter, r)): (cos of the angle, area, half angle,
    reach along the bisector, bisector x, bisector y)."""
    cos_angle = tix * tjx + tiy * tjy
    half, sin_half, cos_half = _half_angle(cos_angle)
    area = _lens_area_half(half, sin_half, cos_half, shorter, beta_star, r)
    bx, by = tix + tjx, tiy + tjy
    norm = max(math.sqrt(bx * bx + by * by), 1e-300)
    reach = min(shorter, r / max(sin_half, 1e-12))
    return cos_angle, area, half, reach, bx / norm, by / norm


@compiled
def _density_one(x, y, mx, my, pxx, pxy, pyy, norm):
    dx, dy = x - mx, y - my
    return math.exp(-0.5 * (pxx * dx * dx + 2 * pxy * dx * dy + pyy * dy * dy)) * norm


@compiled
def _lens_probability_one(px, py, cos_angle, area, half, reach, bx, by, r, mx, my, pxx, pxy, pyy, norm, nodes):
    """P(occluder centre in the lens between two sight lines that meet at (px, py)).

    The lens lies along the bisector, from the disc's edge out to where the two strips part (or
    to the nearer camera when the cameras are close together). Wide lenses (> 45°) are small:
    their area times the density at their centroid. Narrow ones are long slivers: their width
    times the density, integrated along the bisector. That quadrature (its points and weights x
    widths) does not depend on the occluder: `nodes` (2, 2 LENS_NODES) holds it, made here when
    nodes[0, 0] < 0 (the caller's mark for a new lens) and reused for the lens's other occluders.
    """
    if cos_angle <= SMALL_ANGLE_COS:
        if not area > 0.0:
            return 0.0
        d = 0.5 * (r + reach)
        return _density_one(px + d * bx, py + d * by, mx, my, pxx, pxy, pyy, norm) * area
    if nodes[0, 0] < 0.0:
        # At distance t along the bisector the lens spans |y| < (r - t sin(φ/2)) / cos(φ/2), less
        # the disc around x (|y| < sqrt(r² - t²) for t < r); integrate on [0, r] and [r, reach].
        sin_h, cos_h = math.sin(half), math.cos(half)
        far = max(reach, r)
        for piece in range(2):
            t0 = 0.0 if piece == 0 else r
            t1 = r if piece == 0 else far
            mid, span = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
            for node in range(LENS_NODES):
                t = mid + span * _LENS_NODES[node]
                width = 2.0 * max(max(r - t * sin_h, 0.0) / cos_h - math.sqrt(max(r * r - t * t, 0.0)), 0.0)
                nodes[0, piece * LENS_NODES + node] = t
                nodes[1, piece * LENS_NODES + node] = _LENS_WEIGHTS[node] * width * span
    acc = 0.0
    for k in range(2 * LENS_NODES):
        t = nodes[0, k]
        acc += nodes[1, k] * _density_one(px + t * bx, py + t * by, mx, my, pxx, pxy, pyy, norm)
    return acc


@compiled
def _lens_area_table(cos_angle, min_length, r):
    out = np.empty(cos_angle.shape[0])
    for e in range(cos_angle.shape[0]):
        out[e] = _lens_area(cos_angle[e], min_length[e], r)
    return out


@compiled
def _sight_angles(length, r):
    out = np.empty(length.shape[0])
    for e in range(length.shape[0]):
        out[e] = _beta_star(length[e], r)
    return out


def sight_angles(length: np.ndarray, radius: float) -> np.ndarray:
    """β* = asin(min(1, r / ℓ)) for sight lines of lengths ℓ (any shape): the lens's inputs."""
    ell = np.asarray(length, float)
    return _sight_angles(_flat(ell), float(radius)).reshape(ell.shape)


def lens_area(cos_angle: np.ndarray, min_length: np.ndarray, radius: float) -> np.ndarray:
    """Area within `radius` of two segments from a common end x, outside the disc around x."""
    c, ell = np.broadcast_arrays(np.asarray(cos_angle, float), np.asarray(min_length, float))
    flat = _lens_area_table(_flat(c), _flat(ell), float(radius))
    return flat.reshape(c.shape)


@compiled
def _lens_table(toward_i, toward_j, shorter, r):
    out = np.empty((toward_i.shape[0], 6))
    for e in range(toward_i.shape[0]):
        out[e] = _lens_shape(toward_i[e, 0], toward_i[e, 1], toward_j[e, 0], toward_j[e, 1], shorter[e],
                             _beta_star(shorter[e], r), r)
    return out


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
    ti, tj = np.broadcast_arrays(np.asarray(toward_i, float), np.asarray(toward_j, float))
    shape = ti.shape[:-1]
    ell = np.broadcast_to(np.asarray(shorter, float), shape)
    t = _lens_table(_flat(ti, 2), _flat(tj, 2), _flat(ell), float(radius)).reshape(shape + (6,))
    return LensGeometry(t[..., 0], t[..., 1], t[..., 2], t[..., 3], t[..., 4:6])


@compiled
def _lens_probability_table(points, cos_angle, area, half, reach, bisector, r, which, centres, precision, norm):
    out = np.empty(points.shape[0])
    nodes = np.empty((2, 2 * LENS_NODES))
    for e in range(points.shape[0]):
        s = which[e]
        nodes[0, 0] = -1.0  # each row its own lens
        out[e] = _lens_probability_one(points[e, 0], points[e, 1], cos_angle[e], area[e], half[e], reach[e],
                                       bisector[e, 0], bisector[e, 1], r, centres[s, 0], centres[s, 1],
                                       precision[s, 0], precision[s, 1], precision[s, 2], norm[s], nodes)
    return out


def lens_probability(points: np.ndarray, lens: LensGeometry, occ: OccluderTables, which: np.ndarray) -> np.ndarray:
    """P(occluder centre in the lens between two sight lines that meet at x, outside x's disc).

    One entry per row: point x (E, 2), its lens geometry, and the index of the occluder (E,).
    """
    return _lens_probability_table(_flat(points, 2), _flat(lens.cos_angle), _flat(lens.area), _flat(lens.half_angle),
                                   _flat(lens.reach), _flat(lens.bisector, 2), occ.diameter / 2.0,
                                   np.array(which, np.int64).reshape(-1), occ._centres, occ._precision_table, occ._norm)


# ---------------------------------------------------------------------------- pairs


@compiled
def _lens_matters(peak, h):
    """peak * exp(-h) > LENS_RESOLUTION (h >= 0), without the exp where a bound decides it: exp(h) >=
    1 + h + h²/2 + h³/6, and the margin 1e-12 keeps every decision the exp itself would make."""
    if peak <= LENS_RESOLUTION * (1.0 + h * (1.0 + h * (0.5 + h / 6.0))) * (1.0 - 1e-12):
        return False
    return peak * math.exp(-h) > LENS_RESOLUTION


@compiled
def _pair_log_factor(rows, j, skip, occluders, q, keep, cover, mahalanobis, length, beta_star, toward, points, r,
                     centres, precision, norm, min_std, exact, out):
    """out[i, pt] = log(p_ij / (p_ii p_jj)) at pair-lattice point pt, for camera j and every i
    but the skipped ones (left 0).

    The log of the product over occluders s of (1 - P(s blocks i or j)) / ((1 - q_i^s)(1 - q_j^s));
    a factor is exactly 1 where s cannot block one of the two, so only those that can are computed.
    P(s blocks both) = P(s covers x) + P(s in the lens); both <= min(q_i, q_j), so the lens is
    needed only where s can block both cameras and a cheap bound says it matters.
    """
    n_points = out.shape[1]
    nodes = np.empty((2, 2 * LENS_NODES))  # a lens's quadrature (_lens_probability_one)
    for i in rows:
        if i == j or skip[i]:
            continue
        for pt in range(n_points):
            ratio = 1.0
            have_lens = False
            cos_angle = area = half = reach = bx = by = 0.0
            for s in occluders:
                qi = q[i, pt, s]
                qj = q[j, pt, s]
                if qi <= 0.0 or qj <= 0.0:
                    continue
                if exact:
                    both = cover[pt, s]
                    smaller = min(qi, qj)
                    if smaller > both + LENS_RESOLUTION:
                        if not have_lens:
                            near = i if length[i, pt] <= length[j, pt] else j
                            cos_angle, area, half, reach, bx, by = _lens_shape(
                                toward[i, pt, 0], toward[i, pt, 1], toward[j, pt, 0], toward[j, pt, 1],
                                length[near, pt], beta_star[near, pt], r)
                            have_lens = True
                            nodes[0, 0] = -1.0  # its quadrature: made on first use, for every occluder
                        # area x the largest density within reach of x
                        gap = max(mahalanobis[pt, s] - reach / min_std[s], 0.0)
                        if _lens_matters(area * norm[s], 0.5 * gap * gap):
                            both += _lens_probability_one(points[pt, 0], points[pt, 1], cos_angle, area, half, reach,
                                                          bx, by, r, centres[s, 0], centres[s, 1], precision[s, 0],
                                                          precision[s, 1], precision[s, 2], norm[s], nodes)
                    union = qi + qj - min(both, smaller)
                else:
                    union = qi + qj  # approximation (c)
                ratio *= max(1.0 - union, 1e-12) / (keep[i, pt, s] * keep[j, pt, s])
            if ratio != 1.0:
                acc = math.log(ratio)
                out[i, pt] = acc if abs(acc) >= 1e-12 else 0.0  # no denormals into the interpolation


def pair_log_factor(j: int, occluders: np.ndarray, q: np.ndarray, keep: np.ndarray, cover: np.ndarray,
                    mahalanobis: np.ndarray, length: np.ndarray, beta_star: np.ndarray, toward: np.ndarray,
                    points: np.ndarray, occ: OccluderTables, model: str, skip: np.ndarray | None = None) -> np.ndarray:
    """log(p_ij / (p_ii p_jj)) for every camera i and camera j (row j is 0): (cameras, points).
    Rows where `skip` is true are left 0 (their entries are known from earlier columns).

    q, keep: (cameras, points, M) blocking probabilities and 1 - q (floored at 1e-12); cover, mahalanobis:
    (points, M); length, beta_star, toward: each camera's sight line from the points, its
    sight_angles(length) and unit direction (cameras, points[, 2]);
    `occluders`: the indices of the occluders that can block j (the others add nothing).
    Under `paper`, cover, mahalanobis, length, beta_star and toward are not read (pass empty arrays).
    """
    exact = _check_model(model)
    out = np.zeros(q.shape[:2])
    skip = np.zeros(q.shape[0], np.bool_) if skip is None else np.asarray(skip, np.bool_)
    for_rows(_pair_log_factor, len(out), int(j), skip, np.asarray(occluders, np.int64), q, keep, cover, mahalanobis,
             length, beta_star, toward, points, occ.diameter / 2.0, occ._centres, occ._precision_table, occ._norm,
             occ.min_std, exact, out)
    return out
