"""K cameras for detecting several people at once: the expected number of tracks the chosen
cameras let the detector place (docs/math-people.md, section 9, "Choosing the cameras for detection").

The summed occlusion-aware MSE (clusterhead.core.crowd_selection) ranks cameras by how well they
localize people already found; in a crowd what the runs detector needs is cameras in which each
person is separable. From the tracks' predictions: in camera c, track t's feet are "clear" when no
other track nearer to c (lower foot row) overlaps its silhouette columns (its run's bottom row is
then its own, which places it alone: docs/math-people.md section 9), and a fraction of its columns is
"open" when no nearer track covers it. Camera c finds t with probability
q = max(`clear_weight` · clear, `open_weight` · open fraction); t is found when one chosen camera
finds it (independently): the objective is Σ_t 1 − Π_{c∈S} (1 − q_tc). It is monotone and
submodular in S (a weighted coverage), so greedy is within 1 − 1/e of the optimum.
"""

from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np

CLEAR_WEIGHT = 0.9
OPEN_WEIGHT = 0.5


def find_probabilities(seen: np.ndarray, left: np.ndarray, right: np.ndarray, foot: np.ndarray,
                       clear_weight: float = CLEAR_WEIGHT, open_weight: float = OPEN_WEIGHT) -> np.ndarray:
    """q (C, T): each camera's chance of finding each track, from how the tracks' silhouettes
    overlap in it (arrays as clusterhead.core.people.PeopleDetector.views gives them)."""
    n_cams, n = seen.shape
    q = np.zeros((n_cams, n))
    for c in range(n_cams):
        idx = np.flatnonzero(seen[c])
        if not idx.size:
            continue
        lo, hi, ft = left[c, idx], right[c, idx], foot[c, idx]
        clear = _lowest_of_its_run(lo, hi, ft)
        order = np.argsort(-ft)  # nearest (lowest feet) first
        covered: list[tuple[float, float]] = []
        for j in order:
            width = max(hi[j] - lo[j], 1e-9)
            open_part = 1.0 - _covered_length(covered, lo[j], hi[j]) / width
            q[c, idx[j]] = max(clear_weight * clear[j], open_weight * open_part)
            covered.append((lo[j], hi[j]))
    return q


def _lowest_of_its_run(lo: np.ndarray, hi: np.ndarray, foot: np.ndarray) -> np.ndarray:
    """Whether each silhouette has the lowest feet of the run it merges into (the run's bottom row is its own)."""
    order = np.argsort(lo)
    out = np.zeros(len(lo), bool)
    start, end = 0, -np.inf
    for pos, j in enumerate(order):
        if lo[j] > end and pos > start:  # a new run begins: close the previous one
            members = order[start:pos]
            out[members[np.argmax(foot[members])]] = True
            start = pos
        end = max(end, hi[j]) if pos > start else hi[j]
    members = order[start:]
    out[members[np.argmax(foot[members])]] = True
    return out


def _covered_length(spans: list[tuple[float, float]], lo: float, hi: float) -> float:
    """Length of [lo, hi) covered by the union of `spans`."""
    x, total = lo, 0.0
    for a, b in sorted(spans):
        if b <= x:
            continue
        if a >= hi:
            break
        total += min(b, hi) - max(a, x)
        x = max(x, b)
        if x >= hi:
            break
    return total


def expected_found(q: np.ndarray, subset: Sequence[int]) -> float:
    """Σ over tracks of P(some camera of `subset` finds it)."""
    if not len(subset):
        return 0.0
    return float(np.sum(1.0 - np.prod(1.0 - q[list(subset)], axis=0)))


def greedy_found(q: np.ndarray, k: int) -> tuple[int, ...]:
    """Add, k times, the camera that raises the expected number of tracks found the most (ties: lowest index)."""
    chosen: list[int] = []
    for _ in range(k):
        rest = [c for c in range(q.shape[0]) if c not in chosen]
        values = [expected_found(q, chosen + [c]) for c in rest]
        chosen.append(rest[int(np.argmax(values))])
    return tuple(chosen)


def optimal_found(q: np.ndarray, k: int) -> tuple[int, ...]:
    """The exact maximum over every k-subset."""
    return tuple(max(itertools.combinations(range(q.shape[0]), k), key=lambda s: expected_found(q, s)))
