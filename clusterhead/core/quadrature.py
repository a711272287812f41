"""Quadrature over a 2-D Gaussian prior whose mean and covariance match the prior exactly.

The paper integrates on a plain grid over the 3-σ ellipse; truncating there keeps only 0.95 of
the prior's second moment, which biases the MSE by several percent. We use a square lattice in
whitened coordinates over a disc of radius `RADIUS` σ, Gaussian weights, and rescale the lattice
so that the weighted second moment is exactly the identity (the mean is zero by symmetry). The
expectation of a function of x is then sum_l w_l f(mu + C xi_l) with C C^T = Sigma.

A coarse lattice over the same disc carries the smooth moving-occluder factors; `interpolation`
maps coarse values to the fine points bilinearly (in whitened coordinates), so the expensive
occluder probabilities are evaluated at ~150 points instead of ~500. The pair corrections
p_ij / (p_ii p_jj), smoother still and needed for every pair, live on a coarser lattice (~45).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from camnet.scene import MIN_QUADRATURE_POINTS as MIN_POINTS

RADIUS = 4.0  # whitened radius covered (the Gaussian tail beyond it holds 3e-4 of the mass)
DEFAULT_POINTS = 512  # with DEFAULT_COARSE: within 1 % of a 16k-point rule (docs/math.md)
DEFAULT_COARSE = 13  # coarse lattice nodes per axis for the occluder factors
DEFAULT_PAIR = 7  # pair lattice nodes per axis for the (smoother) pair corrections p_ij / (p_ii p_jj)


@dataclass(frozen=True)
class Stencil:
    """A sparse interpolation matrix: row r is sum_k weight[r, k] * value[index[r, k]] (bilinear: k < 4)."""

    index: np.ndarray  # (rows, K) int64
    weight: np.ndarray  # (rows, K); padding has weight 0

    @staticmethod
    def from_dense(matrix: np.ndarray) -> "Stencil":
        nonzero = matrix != 0
        width = max(int(nonzero.sum(1).max(initial=0)), 1)
        index = np.zeros((len(matrix), width), np.int64)
        weight = np.zeros((len(matrix), width))
        for r, row in enumerate(nonzero):
            cols = np.flatnonzero(row)
            index[r, : len(cols)] = cols
            weight[r, : len(cols)] = matrix[r, cols]
        index.setflags(write=False)
        weight.setflags(write=False)
        return Stencil(index, weight)


@dataclass(frozen=True)
class UnitRule:
    """A rule for the standard normal in 2-D: points (L, 2), weights (L,) summing to 1."""

    points: np.ndarray
    weights: np.ndarray
    spacing: float
    coarse_points: np.ndarray  # (Lc, 2)
    interpolation: np.ndarray  # (L, Lc) bilinear weights, rows sum to 1
    pair_points: np.ndarray  # (Lp, 2)
    pair_interpolation: np.ndarray  # (L, Lp)
    pair_from_coarse: np.ndarray  # (Lp, Lc): coarse values at the pair nodes

    def __post_init__(self):
        # The same three matrices as stencils, for the compiled loops of the metric.
        object.__setattr__(self, "fine_from_coarse", Stencil.from_dense(self.interpolation))
        object.__setattr__(self, "fine_from_pair", Stencil.from_dense(self.pair_interpolation))
        object.__setattr__(self, "pair_stencil", Stencil.from_dense(self.pair_from_coarse))

    @property
    def size(self) -> int:
        return len(self.weights)


@lru_cache(maxsize=16)
def unit_rule(n_points: int = DEFAULT_POINTS, coarse: int = DEFAULT_COARSE, pair: int = DEFAULT_PAIR) -> UnitRule:
    """Lattice rule with about `n_points` points inside the whitened disc of radius RADIUS."""
    if n_points < MIN_POINTS:
        raise ValueError(f"quadrature needs at least {MIN_POINTS} points")
    h = RADIUS * math.sqrt(math.pi / n_points)
    m = int(math.ceil(RADIUS / h))
    axis = (np.arange(-m, m + 1)) * h
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    keep = (pts**2).sum(1) <= RADIUS**2 + 1e-12
    pts = pts[keep]
    w = np.exp(-0.5 * (pts**2).sum(1))
    w /= w.sum()
    second = float((w * pts[:, 0] ** 2).sum())  # = E[xi_2^2] by symmetry
    pts = pts / math.sqrt(second)
    scale = 1.0 / math.sqrt(second)
    radius = RADIUS * scale
    if pair <= 0 or coarse <= 0 or pair >= coarse:
        cpts, interp = _coarse_lattice(pts, radius, coarse)
        ppts, pinterp, pfrom = cpts, interp, np.eye(len(cpts))
    else:
        ppts, pinterp = _coarse_lattice(pts, radius, pair)
        # The coarse nodes that the fine points or the pair nodes interpolate from.
        grid, fine_full = _coarse_lattice(pts, radius, coarse, keep_all=True)
        _, pair_full = _coarse_lattice(ppts, radius, coarse, keep_all=True)
        used = np.flatnonzero((np.abs(fine_full).sum(0) > 0) | (np.abs(pair_full).sum(0) > 0))
        cpts, interp, pfrom = grid[used], fine_full[:, used], pair_full[:, used]
    for a in (pts, w, cpts, interp, ppts, pinterp, pfrom):
        a.setflags(write=False)
    return UnitRule(pts, w, h * scale, cpts, interp, ppts, pinterp, pfrom)


def _bilinear(points: np.ndarray, radius: float, n: int) -> np.ndarray:
    """(P, n*n) bilinear weights of points on the n x n lattice over [-radius, radius]^2."""
    axis = np.linspace(-radius, radius, n)
    step = axis[1] - axis[0]
    fx = np.clip((points[:, 0] + radius) / step, 0, n - 1 - 1e-9)
    fy = np.clip((points[:, 1] + radius) / step, 0, n - 1 - 1e-9)
    ix, iy = np.floor(fx).astype(int), np.floor(fy).astype(int)
    tx, ty = fx - ix, fy - iy
    full = np.zeros((len(points), n * n))
    rows = np.arange(len(points))
    for dx, dy, wt in ((0, 0, (1 - tx) * (1 - ty)), (1, 0, tx * (1 - ty)), (0, 1, (1 - tx) * ty), (1, 1, tx * ty)):
        np.add.at(full, (rows, (ix + dx) * n + (iy + dy)), wt)
    return full


def _coarse_lattice(points: np.ndarray, radius: float, n: int, keep_all: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The nodes of an n x n lattice that `points` interpolate from, and the (P, nodes) weights."""
    if n <= 0:  # occluder factors at every point: the interpolation is the identity
        return points, np.eye(len(points))
    full = _bilinear(points, radius, n)
    axis = np.linspace(-radius, radius, n)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    if keep_all:
        return grid, full
    used = np.flatnonzero(np.abs(full).sum(0) > 0)
    return grid[used], full[:, used]


def prior_sqrt(cov: np.ndarray) -> np.ndarray:
    """Symmetric square root C of a 2x2 covariance (C C^T = cov)."""
    vals, vecs = np.linalg.eigh(cov)
    return (vecs * np.sqrt(np.maximum(vals, 0.0))) @ vecs.T


def place_rule(rule: UnitRule, mean: np.ndarray, cov: np.ndarray,
               root: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points of `rule` for N(mean, cov): fine points (L, 2), their offsets x - mean, coarse points.
    `root`: prior_sqrt(cov), when the caller has it."""
    c = prior_sqrt(cov) if root is None else root
    offsets = rule.points @ c.T
    return mean + offsets, offsets, mean + rule.coarse_points @ c.T


def place_pair_points(rule: UnitRule, mean: np.ndarray, cov: np.ndarray, root: np.ndarray | None = None) -> np.ndarray:
    return mean + rule.pair_points @ (prior_sqrt(cov) if root is None else root).T
