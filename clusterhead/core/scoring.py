"""Scoring the head on an annotated dataset (`clusterhead score`), free of I/O: one target at a time.

The protocol (issue 19, docs/results.md "WILDTRACK"): each annotated person of each frame is the
target in turn. Its prior is N(truth + e, s²I) with e ~ N(0, s²I), drawn from a stream seeded by
(seed, frame, person), so a target's numbers do not depend on which others are scored or on the
number of worker processes. Every other annotated person of the frame is a moving occluder
N(truth, σ_occ²I) of diameter D. The metric (`clusterhead.core.metric`) is built on those priors,
each selector picks its k cameras (`clusterhead.core.selection`; `all` takes every camera), and
a selected camera reports its box's centre (column, row) when the annotation has a box for the
person in that view, else nothing. With `seen="geometric"` a camera whose floor sight line to the
person passes within D/2 of another person (at truth) does not report either. The reports are
localized with each localizer (`clusterhead.core.fusion.localize`) and the error is the distance
to the truth.

Positions and lengths are in the scene's units; `summarize` turns them into the rows of
`clusterhead score --json`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from camnet.camera import BeyondHorizonError
from camnet.scene import GaussianPrior
from clusterhead.core.bayes import CameraModel, FirstPass
from clusterhead.core.fusion import LOCALIZERS, Answer, camera_models, localize, prepare_bayes
from clusterhead.core.geometry import RoomModel, discs_block
from clusterhead.core.metric import Metric, MetricConfig, prepare_metric
from clusterhead.core.selection import METHODS, select

ALL = "all"  # not a selector: every camera of the scene
SELECTORS = tuple(METHODS) + (ALL,)
SEEN_MODES = ("boxes", "geometric")  # who reports: an annotated box; and, geometric, no other person in the way
FALLBACK_BELOW = 2  # a target with fewer selected cameras reporting is a fallback (prior-dominated)

Box = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax (pixels)


@dataclass(frozen=True)
class AnnotatedPerson:
    """One annotated person of one frame: the ground truth and the boxes of the views that have one."""

    id: int
    position: np.ndarray  # (2,) floor position, scene units
    boxes: Mapping[int, Box]  # scene camera index -> box (pixels)


@dataclass(frozen=True)
class Protocol:
    """What a score run does for each target (lengths in scene units)."""

    prior_sd: float  # s: the target prior's standard deviation, and its mean's offset's
    occluder_sd: float  # every other person's prior standard deviation
    occluder_diameter: float  # D, of the moving occluders and of the geometric blocking discs
    selectors: tuple[str, ...] = SELECTORS
    ks: tuple[int, ...] = (2, 3, 4)
    localizers: tuple[str, ...] = LOCALIZERS
    seen: str = "boxes"
    seed: int = 0
    metric: MetricConfig = field(default_factory=MetricConfig)
    target_height: float | None = None  # of the reported box centre above the floor; None: the scene's

    def __post_init__(self) -> None:
        for name in self.selectors:
            if name not in SELECTORS:
                raise ValueError(f"unknown selector {name!r} (expected some of {', '.join(SELECTORS)})")
        for name in self.localizers:
            if name not in LOCALIZERS:
                raise ValueError(f"unknown localizer {name!r} (expected some of {', '.join(LOCALIZERS)})")
        if self.seen not in SEEN_MODES:
            raise ValueError(f"unknown seen mode {self.seen!r} (expected one of {', '.join(SEEN_MODES)})")
        if not (self.prior_sd > 0 and self.occluder_sd > 0 and self.occluder_diameter >= 0):
            raise ValueError("the prior and occluder standard deviations must be > 0, the diameter >= 0")


# ============================================================================ one target


def box_centre(box: Box) -> tuple[float, float]:
    """The box's centre (column, row), pixels: what a node's detector reports for a person."""
    xmin, ymin, xmax, ymax = box
    return 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)


def target_rng(seed: int, frame: int, person: int) -> np.random.Generator:
    """The target's own random stream: the same whatever else is scored, in whatever process."""
    return np.random.default_rng([int(seed), int(frame), int(person)])


def target_prior(truth: np.ndarray, sd: float, rng: np.random.Generator) -> GaussianPrior:
    """N(truth + e, sd²I) with e ~ N(0, sd²I): a prior as wrong as it is wide."""
    truth = np.asarray(truth, float)
    return GaussianPrior(truth + rng.normal(0.0, sd, 2), np.eye(2) * sd * sd)


def occluder_priors(others: np.ndarray, sd: float) -> tuple[GaussianPrior, ...]:
    """Every other person as a moving occluder N(truth, sd²I)."""
    return tuple(GaussianPrior(np.asarray(p, float).copy(), np.eye(2) * sd * sd) for p in np.asarray(others, float))


def reporting(person: AnnotatedPerson, others: np.ndarray, room: RoomModel, seen: str,
              diameter: float) -> dict[int, tuple]:
    """Camera index -> (column, row) of every camera that would report the person.

    A camera reports when the annotation has the person's box in its view; with `seen="geometric"`
    also only when no other person's disc (diameter D, at truth) crosses its floor sight line.
    """
    cams = sorted(i for i in person.boxes if 0 <= i < room.n)
    if seen == "geometric" and cams and len(others):
        blocked = discs_block(room.cameras.position[cams], np.asarray(person.position, float)[None, :],
                              np.asarray(others, float)[None, :, :], diameter)[0]
        cams = [c for c, b in zip(cams, blocked) if not b]
    return {c: box_centre(person.boxes[c]) for c in cams}


@dataclass(frozen=True)
class Pick:
    """One selector's subset for one target."""

    selector: str
    k: int
    cameras: tuple[int, ...]
    select_s: float


def picks(metric: Metric, protocol: Protocol) -> list[Pick]:
    """Every selector's subset for every k (k above the number of cameras: all of them); `all` once."""
    n = metric.n
    out = []
    for name in protocol.selectors:
        if name == ALL:
            out.append(Pick(ALL, n, tuple(range(n)), 0.0))
            continue
        for k in protocol.ks:
            sel = select(name, metric, min(k, n))
            out.append(Pick(name, k, tuple(sel.cameras), sel.elapsed_s))
    return out


def _answer(camera: int, report: tuple | None) -> Answer:
    """The camera's answer: its box centre's column and row, or nothing."""
    if report is None:
        return Answer(camera, None)
    return Answer(camera, float(report[0]), row=float(report[1]))


@dataclass(frozen=True)
class Outcome:
    """One target localized by one selector, k and localizer."""

    selector: str
    k: int
    localizer: str
    error: float  # distance from the estimate to the truth, scene units
    reported: int  # selected cameras that reported
    selected: int
    select_s: float


def score_target(room: RoomModel, person: AnnotatedPerson, others: np.ndarray, protocol: Protocol,
                 rng: np.random.Generator, models: Mapping[int, CameraModel] | None = None) -> list[Outcome]:
    """Every selector, k and localizer on one target (`others`: (M, 2) the frame's other people;
    `models`: `camera_models(room)`, when the caller has them)."""
    others = np.asarray(others, float).reshape(-1, 2)
    models = models if models is not None else camera_models(room)
    prior = target_prior(person.position, protocol.prior_sd, rng)
    metric = prepare_metric(room, prior, list(occluder_priors(others, protocol.occluder_sd)),
                            protocol.occluder_diameter, protocol.metric)
    reports = reporting(person, others, room, protocol.seen, protocol.occluder_diameter)
    height = protocol.target_height if protocol.target_height is not None else room.scene.target_centre_height
    shared = None  # the Bayes first pass of every camera: a subset's is its rows (each camera's row is its own)
    fixes: dict[tuple[str, frozenset], np.ndarray] = {}  # the same subset is localized once
    out = []
    for pick in picks(metric, protocol):
        answers = [_answer(c, reports.get(c)) for c in pick.cameras]
        reported = sum(a.column is not None for a in answers)
        for loc in protocol.localizers:
            key = (loc, frozenset(pick.cameras))
            mean = fixes.get(key)
            if mean is None:
                first = None
                if loc == "bayes":
                    if shared is None:
                        shared = prepare_bayes(room, metric, range(room.n), models, prior, target_height=height)
                    first = subset_first_pass(shared, pick.cameras)
                mean = localize(loc, room, metric, answers, models, target_height=height, first_pass=first).mean
                fixes[key] = mean
            error = float(np.linalg.norm(np.asarray(mean, float) - person.position))
            out.append(Outcome(pick.selector, pick.k, loc, error, reported, len(pick.cameras), pick.select_s))
    return out


def subset_first_pass(shared: FirstPass, cameras: Sequence[int]) -> FirstPass:
    """The Bayes first pass of some of the cameras `shared` was prepared for (in that order)."""
    idx = list(cameras)
    return FirstPass(tuple(shared.cameras[i] for i in idx), shared.grid, shared.prior_log, shared.p_seen[idx],
                     tuple(shared.projections[i] for i in idx))


class ScoreInputError(ValueError):
    """A dataset the protocol cannot score (a box centre no floor point at the target's height can
    have made); the message names the frame and the person."""


def score_frame(room: RoomModel, people: Sequence[AnnotatedPerson], frame: int, protocol: Protocol) -> list[Outcome]:
    """Every annotated person of one frame as the target, the others as its occluders."""
    positions = np.array([p.position for p in people], float).reshape(-1, 2)
    models = camera_models(room)
    out: list[Outcome] = []
    for j, person in enumerate(people):
        others = np.delete(positions, j, axis=0)
        try:
            out += score_target(room, person, others, protocol, target_rng(protocol.seed, frame, person.id), models)
        except BeyondHorizonError as exc:
            views = ", ".join(room.cameras.ids[c] for c in sorted(person.boxes) if 0 <= c < room.n)
            raise ScoreInputError(f"frame {frame}, person {person.id} (boxes in {views}): {exc}") from None
    return out


# ============================================================================ the rows


@dataclass
class Tally:
    """Outcomes accumulated per (selector, k, localizer), mergeable across frames and processes."""

    errors: dict[tuple[str, int, str], list[float]] = field(default_factory=dict)
    reported: dict[tuple[str, int, str], int] = field(default_factory=dict)
    selected: dict[tuple[str, int, str], int] = field(default_factory=dict)
    fallbacks: dict[tuple[str, int, str], int] = field(default_factory=dict)
    select_s: dict[tuple[str, int, str], float] = field(default_factory=dict)
    targets: int = 0

    def add(self, outcomes: Sequence[Outcome], targets: int) -> None:
        self.targets += targets
        for o in outcomes:
            key = (o.selector, o.k, o.localizer)
            self.errors.setdefault(key, []).append(o.error)
            self.reported[key] = self.reported.get(key, 0) + o.reported
            self.selected[key] = self.selected.get(key, 0) + o.selected
            self.fallbacks[key] = self.fallbacks.get(key, 0) + (o.reported < FALLBACK_BELOW)
            self.select_s[key] = self.select_s.get(key, 0.0) + o.select_s

    def merge(self, other: "Tally") -> None:
        self.targets += other.targets
        for key, errs in other.errors.items():
            self.errors.setdefault(key, []).extend(errs)
            for name in ("reported", "selected", "fallbacks", "select_s"):
                mine, theirs = getattr(self, name), getattr(other, name)
                mine[key] = mine.get(key, 0) + theirs[key]


def summarize(tally: Tally, protocol: Protocol, to_cm: float) -> list[dict]:
    """The rows of `score --json`, in the protocol's order (selectors, then k, then localizers).

    Lengths times `to_cm` (the scene unit in cm); `select_ms` the selector's mean time per target
    (the metric, shared by all selectors, not included); `seen_fraction` the share of selected
    cameras that reported; `fallbacks` the targets with fewer than 2 reports.
    """
    order = {name: i for i, name in enumerate(protocol.selectors)}
    lorder = {name: i for i, name in enumerate(protocol.localizers)}
    rows = []
    for key in sorted(tally.errors, key=lambda t: (order[t[0]], t[1], lorder[t[2]])):
        selector, k, loc = key
        err = np.asarray(tally.errors[key], float) * to_cm
        n = len(err)
        rows.append({
            "selector": selector, "k": int(k), "localizer": loc, "seen": protocol.seen, "n": n,
            "rms": float(math.sqrt(float(np.mean(err**2)))) if n else None,
            "median": float(np.median(err)) if n else None,
            "p90": float(np.percentile(err, 90)) if n else None,
            "fallbacks": int(tally.fallbacks[key]),
            "seen_fraction": tally.reported[key] / tally.selected[key] if tally.selected[key] else 0.0,
            "select_ms": 1e3 * tally.select_s[key] / n if n else 0.0,
        })
    return rows
