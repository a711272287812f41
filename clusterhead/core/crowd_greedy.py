"""Greedy for the summed MSE of several people in O(P·k·N) metric columns, not O(P·k·N) MSE solves:
each person's posterior is updated by one rank-one step per chosen camera, as the single-target
greedy does (clusterhead.core.selection.greedy, Fig. 5 of the paper), and the camera chosen is the
one whose gains, summed over the people, are largest. It picks what `crowd_selection.greedy_sum`
picks (up to ties; tests/clusterhead/test_crowd_head.py checks it), at the cost of one of the
live head's ticks (docs/performance.md)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from clusterhead.core.metric import Metric

_TINY = 1e-12  # as the single-target greedy: a conditional variance below this (relative) adds nothing


class _Person:
    """One person's Gaussian conditioning on the cameras chosen so far (selection.greedy's state)."""

    def __init__(self, metric: Metric, k: int):
        n = metric.n
        self.metric = metric
        self.b = metric.cross_covariance(np.arange(n))  # (n, 2)
        kdiag = metric.z_variance(np.arange(n))
        self.u = np.zeros((k, n))
        self.v = np.zeros((k, 2))
        self.s = kdiag.copy()  # Var(z_c | z_S)
        self.g = self.b.copy()  # Cov(x, z_c | z_S)
        self.floor = _TINY * np.maximum(kdiag, 1.0)
        self.steps = 0
        self.mse = float(metric.prior_trace)

    def gains(self) -> np.ndarray:
        """The drop of this person's MSE when each camera is added (0: it adds nothing)."""
        ok = self.s > self.floor
        return np.where(ok, (self.g * self.g).sum(1) / np.where(ok, self.s, 1.0), 0.0)

    def add(self, j: int, gain: float, last: bool) -> None:
        self.mse -= gain
        if last or not self.s[j] > self.floor[j]:
            return  # the last camera's column is never needed; an uninformative camera changes nothing
        step = self.steps
        col = self.metric.z_column(j)
        lj = math.sqrt(self.s[j])
        uj = self.u[:step, j]
        self.u[step] = (col - uj @ self.u[:step]) / lj
        self.v[step] = (self.b[j] - uj @ self.v[:step]) / lj
        self.s -= self.u[step] * self.u[step]
        self.g -= np.outer(self.u[step], self.v[step])
        self.steps += 1


def greedy_sum_fast(metrics: Sequence[Metric], n_cameras: int, k: int) -> tuple[tuple[int, ...], list[float]]:
    """k cameras, each the one whose addition lowers Σ MSE the most; and each person's MSE (units²)."""
    people = [_Person(m, k) for m in metrics]
    available = np.ones(n_cameras, bool)
    chosen: list[int] = []
    for step in range(k):
        per = [p.gains() for p in people]
        total = np.where(available, np.sum(per, axis=0), -np.inf)
        j = int(np.argmax(total))
        chosen.append(j)
        available[j] = False
        for p, g in zip(people, per):
            p.add(j, float(g[j]), step == k - 1)
    return tuple(chosen), [max(p.mse, 0.0) for p in people]
