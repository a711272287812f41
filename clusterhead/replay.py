"""`clusterhead replay SESSION`: the paper's experiment (section 3.2, Fig. 9) on a recorded session,
through real lab-node processes, with virtual occluders.

1. One real `labnode run` process per camera of the session plays its video (`file:` source,
   paced at the recorded rate times `--speed`, looping), all talking zenoh to this head over
   127.0.0.1 with explicit ports.
2. Virtual occluders as in the paper: fixed virtual static occluders (the scene's static occluders
   that are not physically in the footage, plus random boxes up to `--static-occluders`), and for
   each trial random priors for `--moving-occluders` discs (diameter from the scene), from which
   the discs are drawn anew at each placement of the target.
3. For every trial, method and k the head selects with the occluders' priors known, among the
   cameras alive at that moment. At each placement it queries the cameras that any of those
   selections chose (one recorded frame serves every trial and method, as in the paper), for
   the frame in the middle of the placement. Measurements of cameras that would have been
   occluded, had the occluders been real, are thrown away; the target is localized with the paper's
   linear estimator (and the visibility-aware one) for every trial, method and k.
4. Prints the RMS error per method and k over all trials × placements next to the metric's
   prediction, writes the JSON and a Rerun recording (trial 0, every method at `--show-k`).

Faults: a node that dies is noticed through its liveliness token; the head reselects among the
rest from the next placement on and the report names the node and when it was lost. Malformed
answers are dropped, counted and logged. `--kill-node CAM@PLACEMENT` injects such a failure
(SIGKILL of that node's process) to see it happen.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from camnet.errors import UserError
from clusterhead.core.fusion import column_z, linear_batch, scaled_column, visibility_batch
from clusterhead.core.geometry import discs_block, polygon_edges, segments_cross
from clusterhead.core.metric import MetricConfig
from camnet.presets import random_occluder_priors, rotation
from clusterhead.core.quadrature import DEFAULT_POINTS
from camnet.scene import GaussianPrior, Scene, StaticOccluder
from clusterhead.core.selection import METHODS
from clusterhead.service import Candidates, NodeLink, Plan, plan_tick
from clusterhead.simulate import parse_methods
from camnet import protocol as P
from camnet.network import zenoh_config

log = logging.getLogger("clusterhead.replay")

DEFAULT_KS = (2, 3, 4, 5, 6, 7)
REPLAY_LOCALIZERS = ("linear", "visibility")
PAPER_ROOM_SIZE = 264.0  # inches: the paper's priors (eigenvalue 100 in^2) scale with the room


# ============================================================================ virtual occluders (pure)


@dataclass(frozen=True)
class Virtual:
    """The experiment's virtual occluders."""

    static: tuple[np.ndarray, ...]  # polygons
    trial_priors: tuple[tuple[GaussianPrior, ...], ...]  # (trials, M)
    drawn: np.ndarray  # (trials, placements, M, 2) disc centres
    diameter: float


def room_scale(scene: Scene) -> float:
    return float(np.ptp(scene.room.boundary, axis=0).max())


def virtual_static_occluders(scene: Scene, real: Iterable[int], n: int | None,
                             rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """The scene's static occluders that are not in the footage, then random boxes up to `n`."""
    real = set(real)
    existing = [o.polygon for i, o in enumerate(scene.static_occluders) if i not in real]
    if n is None:
        return tuple(existing)
    out = existing[:n]
    scale = room_scale(scene)
    lo, hi = scene.room.boundary.min(0), scene.room.boundary.max(0)
    sd = math.sqrt(float(np.linalg.eigvalsh(scene.target.cov).max()))
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 10_000:
            raise UserError(f"cannot place {n} virtual static occluders off the target prior in this room",
                            field="--static-occluders")
        c = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
        if np.linalg.norm(c - scene.target.mean) < 2.5 * sd + 0.05 * scale:
            continue  # keep boxes off the target prior's core so the scene stays informative
        half = np.array([rng.uniform(0.03, 0.06), rng.uniform(0.015, 0.03)]) * scale
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        poly = c + corners @ rotation(rng.uniform(0, math.pi)).T
        if not scene.room.contains(poly).all():
            continue
        out.append(poly)
    return tuple(out)


def draw_virtual(scene: Scene, real_static: Iterable[int], n_static: int | None, n_moving: int, trials: int,
                 placements: int, seed: int) -> Virtual:
    """The virtual occluders of a replay. Each trial has its own random stream, so trial t is the
    same whatever the number of trials (a short run is a prefix of a long one)."""
    static = virtual_static_occluders(scene, real_static, n_static, np.random.default_rng([seed, 0]))
    scale = room_scale(scene)
    margin = 0.09 * scale
    lo, hi = scene.room.boundary.min(0) + margin, scene.room.boundary.max(0) - margin
    eig = 100.0 * (scale / PAPER_ROOM_SIZE) ** 2
    diameter = scene.moving_occluders.diameter or 12.0 * scale / PAPER_ROOM_SIZE

    def mean(g):
        return g.uniform(lo, hi)

    priors = []
    drawn = np.zeros((trials, placements, n_moving, 2))
    for t in range(trials):
        rng = np.random.default_rng([seed, 1, t])
        pr = random_occluder_priors(rng, n_moving, mean, large_eig=eig, small_eig_range=(eig / 100, eig))
        for s, p in enumerate(pr):
            drawn[t, :, s, :] = rng.multivariate_normal(p.mean, p.cov, size=placements)
        priors.append(tuple(pr))
    return Virtual(static, tuple(priors), drawn, float(diameter))


def virtually_blocked(cam_pos: np.ndarray, targets: np.ndarray, discs: np.ndarray, diameter: float,
                      static: Sequence[np.ndarray], eps: float = 1e-9) -> np.ndarray:
    """(P, C): would camera c's view of target p be blocked by a virtual static occluder or disc?

    cam_pos (C, 2), targets (P, 2), discs (P, M, 2). Field of view and real occluders are the
    camera's business (it did or did not see); only the virtual ones are decided here.
    """
    blocked = discs_block(cam_pos, targets, discs, diameter)
    if static:
        blocked |= segments_cross(cam_pos[None, :, :], targets[:, None, :], polygon_edges(static), eps)
    return blocked


def with_static(scene: Scene, polygons: Sequence[np.ndarray], real: Iterable[int]) -> Scene:
    """The scene the head selects in: real static occluders plus the virtual ones."""
    real = set(real)
    kept = [o for i, o in enumerate(scene.static_occluders) if i in real]
    return replace(scene, static_occluders=tuple(kept) + tuple(StaticOccluder(np.asarray(p, float)) for p in polygons))


# ============================================================================ the experiment (pure)


@dataclass(frozen=True)
class ExperimentConfig:
    ks: tuple[int, ...] = DEFAULT_KS
    methods: tuple[str, ...] = METHODS
    metric: MetricConfig = field(default_factory=MetricConfig)


class Selections:
    """Selections per (trial, alive set): every method and k, computed once per alive set."""

    def __init__(self, scene: Scene, virtual: Virtual, config: ExperimentConfig):
        self.scene = scene
        self.virtual = virtual
        self.config = config
        self.candidates = Candidates(scene)
        self._cache: dict[tuple[int, frozenset], dict[tuple[str, int], Plan]] = {}
        self.elapsed_s = 0.0
        self.count = 0

    def plans(self, trial: int, alive: frozenset) -> dict[tuple[str, int], Plan]:
        key = (trial, alive)
        out = self._cache.get(key)
        if out is None:
            t0 = time.perf_counter()
            base = next((v for (t, a), v in self._cache.items() if t == trial and alive < a), None)
            if base is not None:
                out = self._derive(trial, alive, base)
            else:
                out = self._compute(trial, alive)
                self.count += len(out)
            self._cache[key] = out
            self.elapsed_s += time.perf_counter() - t0
        return out

    def _derive(self, trial: int, alive: frozenset, base: dict) -> dict[tuple[str, int], Plan]:
        """After cameras are lost: a greedy, optimal or closest subset that holds none of them is
        still what the method picks among the rest (greedy's argmax at every step is still there;
        the optimum over fewer candidates that still contain it is it); only the others, and
        uniform (which spreads over the candidates), are selected again."""
        out: dict[tuple[str, int], Plan] = {}
        fresh: dict | None = None
        for (method, k), plan in base.items():
            if method != "uniform" and set(plan.camera_ids) <= alive:
                out[(method, k)] = plan
                continue
            if fresh is None:
                fresh = self._compute(trial, alive)
            if (method, k) in fresh:
                out[(method, k)] = fresh[(method, k)]
                self.count += 1
        return out

    def _compute(self, trial: int, alive: frozenset) -> dict[tuple[str, int], Plan]:
        out = {}
        first = plan_tick(self.candidates, alive, self.scene.target, self.virtual.trial_priors[trial],
                          self.virtual.diameter, "closest", 1, self.config.metric, 0.0)
        if first is not None:  # every method and k share this trial's metric
            for method in self.config.methods:
                if method in NESTED:  # greedy and closest: the k-subset is the prefix of the largest
                    big = _reuse(first, method, max(self.config.ks))
                    for k in self.config.ks:
                        out[(method, k)] = _prefix(big, k)
                else:
                    for k in self.config.ks:
                        out[(method, k)] = _reuse(first, method, k)
        return out

    def union(self, alive: frozenset) -> set[str]:
        ids: set[str] = set()
        for t in range(len(self.virtual.trial_priors)):
            for plan in self.plans(t, alive).values():
                ids.update(plan.camera_ids)
        return ids


NESTED = ("greedy", "closest")


def _prefix(plan: Plan, k: int) -> Plan:
    cams = plan.selection.cameras[:k]
    sel = replace(plan.selection, cameras=cams, mse=plan.metric.mse(cams))
    return replace(plan, selection=sel, camera_ids=plan.camera_ids[:k])


def _reuse(previous: Plan, method: str, k: int) -> Plan:
    """Another selection on the same tick's metric (same priors, same alive cameras)."""
    from clusterhead.core.selection import select

    sel = select(method, previous.metric, min(k, previous.room.n))
    return Plan(previous.time, previous.room, previous.metric, sel, tuple(previous.room.cameras.ids[i] for i in sel.cameras))


@dataclass
class Accumulator:
    sq_err: dict = field(default_factory=dict)  # (localizer, method, k) -> sum of squared errors
    predicted: dict = field(default_factory=dict)  # (method, k) -> sum of predicted MSE
    count: dict = field(default_factory=dict)  # (method, k) -> draws
    count_bayes: dict = field(default_factory=dict)  # (method, k) -> draws localized by Bayes

    def add(self, localizer: str, method: str, k: int, sq: np.ndarray) -> None:
        key = (localizer, method, k)
        self.sq_err[key] = self.sq_err.get(key, 0.0) + float(sq.sum())

    def add_predicted(self, method: str, k: int, mse: float, n: int) -> None:
        self.predicted[(method, k)] = self.predicted.get((method, k), 0.0) + mse * n
        self.count[(method, k)] = self.count.get((method, k), 0) + n


def evaluate(selections: Selections, truth: np.ndarray, z: np.ndarray, alive_at: Sequence[frozenset],
             localizers: Sequence[str] = REPLAY_LOCALIZERS, show: tuple[int, int] | None = None,
             columns: np.ndarray | None = None, bayes_trials: int = 0, image_sizes: dict | None = None,
             target_height: float | None = None) -> tuple[Accumulator, dict]:
    """Localize every placement for every trial, method and k.

    truth (P, 2); z (P, C) the paper's z_i per scene camera (NaN: not seen / not asked / no answer);
    alive_at[p] the alive set when placement p was queried. Returns the accumulated errors and, for
    the `show` trial and k, per-placement details for the Rerun recording. With `columns` (P, C)
    (the reported centre columns, NaN when not seen) the Bayesian localizer also runs on the first
    `bayes_trials` trials (it costs about 10 ms per placement, method and k, so it is opt-in); a
    camera virtually occluded is then an asked camera that did not see: negative information.
    """
    scene = selections.scene
    virtual = selections.virtual
    cam_pos = np.array([c.position for c in scene.cameras])
    index = {c.id: i for i, c in enumerate(scene.cameras)}
    acc = Accumulator()
    details: dict = {}
    groups: dict[frozenset, list[int]] = {}
    for p, alive in enumerate(alive_at):
        groups.setdefault(alive, []).append(p)
    for t in range(len(virtual.trial_priors)):
        blocked = virtually_blocked(cam_pos, truth, virtual.drawn[t], virtual.diameter, virtual.static)
        for alive, plist in groups.items():
            ps = np.array(plist)
            for (method, k), plan in selections.plans(t, alive).items():
                cols = [index[c] for c in plan.camera_ids]
                zz = z[np.ix_(ps, cols)]
                seen = ~np.isnan(zz) & ~blocked[np.ix_(ps, cols)]
                sel_idx = list(plan.selection.cameras)
                acc.add_predicted(method, k, plan.predicted_mse, len(ps))
                for loc in localizers:
                    if loc == "linear":
                        mean, cov = linear_batch(plan.metric, sel_idx, zz, seen)
                    else:
                        mean, cov = visibility_batch(plan.room, plan.prior, sel_idx, zz, seen)
                    sq = ((mean - truth[ps]) ** 2).sum(1)
                    acc.add(loc, method, k, sq)
                    if show is not None and t == show[0] and k == show[1] and loc == "linear":
                        visibility = plan.visibility()  # the plan's, the same at every placement
                        for j, p in enumerate(ps):
                            details.setdefault(int(p), {})[method] = {
                                "mean": mean[j], "cov": cov[j], "cameras": plan.camera_ids,
                                "seen": tuple(c for c, s in zip(plan.camera_ids, seen[j]) if s),
                                "predicted_mse": plan.predicted_mse, "visibility": visibility}
                if columns is not None and t < bayes_trials:
                    sq = _bayes_errors(plan, columns[np.ix_(ps, cols)], seen, truth[ps], image_sizes or {},
                                       target_height)
                    acc.add("bayes", method, k, sq)
                    acc.count_bayes[(method, k)] = acc.count_bayes.get((method, k), 0) + len(ps)
    return acc, details


def _bayes_errors(plan: Plan, cols: np.ndarray, seen: np.ndarray, truth: np.ndarray, sizes: dict,
                  target_height: float | None) -> np.ndarray:
    from clusterhead.core.fusion import Answer, camera_models, localize

    index = {cid: i for i, cid in enumerate(plan.room.cameras.ids)}
    idx = [index[c] for c in plan.camera_ids]
    models = camera_models(plan.room, {index[c]: sizes[c] for c in plan.camera_ids if c in sizes}, only=idx)
    out = np.empty(len(truth))
    for p in range(len(truth)):
        answers = [Answer(i, float(cols[p, j]) if seen[p, j] else None) for j, i in enumerate(idx)]
        fix = localize("bayes", plan.room, plan.metric, answers, models, target_height=target_height)
        out[p] = float(((fix.mean - truth[p]) ** 2).sum())
    return out


def results_table(acc: Accumulator, config: ExperimentConfig, localizers: Sequence[str]) -> dict:
    methods = {}
    if acc.count_bayes:
        localizers = tuple(localizers) + ("bayes",)
    for m in config.methods:
        entry = {"predicted_rms": []}
        for loc in localizers:
            entry["rms" if loc == "linear" else f"rms_{loc}"] = []
        for k in config.ks:
            n = acc.count.get((m, k), 0)
            entry["predicted_rms"].append(math.sqrt(acc.predicted[(m, k)] / n) if n else None)
            for loc in localizers:
                key = "rms" if loc == "linear" else f"rms_{loc}"
                nk = acc.count_bayes.get((m, k), 0) if loc == "bayes" else n
                entry[key].append(math.sqrt(acc.sq_err[(loc, m, k)] / nk) if nk else None)
        methods[m] = entry
    return methods


def format_table(methods: dict, ks: Sequence[int], units: str, key: str = "rms", title: str = "") -> str:
    names = list(methods)
    lines = [title] if title else []
    lines.append(f"{'k':>3}  " + "  ".join(f"{n:>17}" for n in names))
    for j, k in enumerate(ks):
        cells = []
        for n in names:
            v = methods[n][key][j]
            pr = methods[n]["predicted_rms"][j]
            cells.append(f"{v:8.2f} [{pr:6.2f}]" if v is not None else f"{'-':>17}")
        lines.append(f"{k:>3}  " + "  ".join(cells))
    lines.append(f"RMS error in {units}; [predicted RMS from the metric]")
    return "\n".join(lines)


# ============================================================================ the processes


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class NodeProcess:
    camera_id: str
    proc: subprocess.Popen
    log_path: Path
    config_path: Path
    killed_at: float | None = None


def node_toml(room: str, camera_id: str, video: Path, background: Path | None, connect: str, fps: float,
              ring_size: int) -> str:
    lines = [f'room = "{room}"', f'connect = ["{connect}"]', f"ring_size = {int(ring_size)}", "",
             "[[camera]]", f'id = "{camera_id}"', f'source = "file:{video.resolve().as_posix()}"',
             f"options = {{ loop = true, pace = true, fps = {float(fps)!r} }}"]
    if background is not None:
        lines.append(f'background = "{background.resolve().as_posix()}"')
    return "\n".join(lines) + "\n"


def start_nodes(session, room: str, connect: str, fps: float, workdir: Path, skip: Iterable[str] = (),
                nice: int = 0) -> dict[str, NodeProcess]:
    """One `labnode run` process per camera of the session (`file:` sources), logging to workdir.
    `nice` > 0 runs them at a lower CPU priority than the head, as if they had their own PCs."""
    skip = set(skip)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    out = {}
    ring = max(256, 2 * max(c.n_frames for c in session.cameras) + 64)
    for cam in session.cameras:
        if cam.camera_id in skip:
            continue
        cfg = workdir / f"node-{cam.camera_id}.toml"
        cfg.write_text(node_toml(room, cam.camera_id, cam.video, cam.background, connect, fps, ring))
        log_path = workdir / f"node-{cam.camera_id}.log"
        fh = open(log_path, "wb")
        proc = subprocess.Popen([sys.executable, "-m", "labnode", "--log-level", "warning", "run", "--config", str(cfg)],
                                stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        if nice > 0:  # after the start: a preexec_fn is unsafe while other threads run
            os.setpriority(os.PRIO_PROCESS, proc.pid, nice)
        fh.close()
        out[cam.camera_id] = NodeProcess(cam.camera_id, proc, log_path, cfg)
    return out


def stop_nodes(nodes: dict[str, NodeProcess], timeout: float = 5.0) -> None:
    for n in nodes.values():
        if n.proc.poll() is None:
            n.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for n in nodes.values():
        try:
            n.proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            n.proc.kill()
            n.proc.wait()


# ============================================================================ the replay


@dataclass(frozen=True)
class ReplayOptions:
    ks: tuple[int, ...] = DEFAULT_KS
    methods: tuple[str, ...] = METHODS
    trials: int = 100
    static_occluders: int | None = None
    moving_occluders: int = 10
    seed: int = 0
    speed: float = 1.0
    show_k: int | None = None
    localizers: tuple[str, ...] = REPLAY_LOCALIZERS
    rrd: str | None = None
    json_path: str | None = None
    kill: tuple[tuple[str, int], ...] = ()  # (camera, placement index): SIGKILL that node there
    external: tuple[str, ...] = ()  # cameras whose node runs elsewhere (not started here)
    listen: str | None = None
    start_timeout: float = 60.0
    query_timeout: float = 0.25
    progress: bool = True
    bayes_trials: int = 0  # also localize the first N trials with the Bayesian estimator (slow)

    def __post_init__(self):
        """Bad values are the user's (flags of `clusterhead replay` or the demo): one-line errors."""
        if self.trials < 1:
            raise UserError(f"must be >= 1, got {self.trials}", field="--trials")
        if self.moving_occluders < 0:
            raise UserError(f"must be >= 0, got {self.moving_occluders}", field="--moving-occluders")
        if self.static_occluders is not None and self.static_occluders < 0:
            raise UserError(f"must be >= 0, got {self.static_occluders}", field="--static-occluders")
        if not self.speed > 0:
            raise UserError(f"must be > 0, got {self.speed}", field="--speed")


def placement_frames(gt) -> tuple[np.ndarray, np.ndarray]:
    """For each placement present in the footage: its index and the frame in the middle of its run."""
    ids, frames = [], []
    for p in range(len(gt.placements)):
        f = np.flatnonzero(gt.placement == p)
        if len(f):
            ids.append(p)
            frames.append(int(f[len(f) // 2]))
    order = np.argsort(frames)
    return np.array(ids, int)[order], np.array(frames, int)[order]


class FrameClock:
    """Where each node's looping video is: frame index -> capture time (time.time()), from its answers.

    A node plays frame i of loop m at t0_m + i/fps. Each answer (frame_index, timestamp) tells the
    current loop's start; pacing sleeps until the due time, so the earliest offset within a loop
    is the truest (later ones carry processing delay).
    """

    def __init__(self, fps: float, n_frames: int):
        self.fps = fps
        self.period = n_frames / fps
        self.first: dict[str, float] = {}  # start of the first loop seen
        self.current: dict[str, float] = {}  # start of the latest loop seen

    def observe(self, m: P.Measurement) -> None:
        t0 = m.timestamp - m.frame_index / self.fps
        cur = self.current.get(m.camera_id)
        if cur is None:
            self.first[m.camera_id] = self.current[m.camera_id] = t0
        elif t0 > cur + 0.5 * self.period:  # a new loop (or the source re-opened)
            self.current[m.camera_id] = t0
        elif t0 < cur and t0 > cur - 0.5 * self.period:
            self.current[m.camera_id] = t0
            if abs(self.first[m.camera_id] - cur) < 1e-9:
                self.first[m.camera_id] = t0

    def known(self, camera_id: str) -> bool:
        return camera_id in self.current

    def due(self, camera_id: str, frame: int, now: float, margin: float) -> float:
        """When frame `frame` will have been captured (now or in the past: already there)."""
        first = self.first[camera_id] + frame / self.fps
        if first + margin > now and self.current[camera_id] == self.first[camera_id]:
            return first + margin  # not played yet since the node started
        return now

    def request_time(self, camera_id: str, frame: int, now: float, margin: float) -> float:
        """The capture time of the latest occurrence of `frame` at or before now - margin."""
        t = self.current[camera_id] + frame / self.fps
        if t > now - margin and self.current[camera_id] > self.first[camera_id]:
            t -= self.period  # this loop has not reached it yet: the previous loop's
        return t


def replay(session_path: str | os.PathLike, options: ReplayOptions) -> dict:
    """Run the whole replay; returns the report (also written to options.json_path)."""
    import zenoh

    from recordings.session import load_session

    t_wall = time.monotonic()
    session = load_session(session_path)
    scene0 = session.scene
    gt = session.ground_truth
    if scene0 is None:
        raise UserError("the session has no scene", source=str(session_path), field="scene")
    if gt is None or len(gt.placements) == 0:
        raise UserError("the session has no placements in its ground truth (a replay needs them)",
                        source=str(session_path), field="ground_truth")
    for k in options.ks:
        if not 1 <= k <= len(session.cameras):
            raise UserError(f"k = {k} must be between 1 and the {len(session.cameras)} cameras", field="--k")
    for cam, _ in options.kill:
        if cam not in session.camera_ids:
            raise UserError(f"no camera {cam!r} in the session", field="--kill-node")
    pids, frames = placement_frames(gt)
    truth = gt.placements[pids]
    n_place = len(pids)
    virtual = draw_virtual(scene0, gt.real_static_occluders, options.static_occluders, options.moving_occluders,
                           options.trials, n_place, options.seed)
    scene = with_static(scene0, virtual.static, gt.real_static_occluders)
    # Cameras of the scene without a recording cannot be asked: the candidates are the session's.
    scene = replace(scene, cameras=tuple(c for c in scene.cameras if c.id in set(session.camera_ids)))
    sel = scene.selection
    metric_cfg = MetricConfig(sel.occlusion_model, sel.quadrature_points or DEFAULT_POINTS)
    exp = ExperimentConfig(tuple(options.ks), tuple(options.methods), metric_cfg)
    selections = Selections(scene, virtual, exp)
    show_k = options.show_k if options.show_k is not None else (3 if 3 in options.ks else options.ks[0])

    room = scene.room.name
    fps = session.fps * options.speed
    listen = options.listen or f"tcp/127.0.0.1:{free_port()}"
    try:
        zenoh_conf = zenoh_config(listen=[listen])
    except P.ProtocolError as exc:
        raise UserError(str(exc), field="--listen") from None
    kills: dict[int, list[str]] = {}
    for cam, p in options.kill:
        kills.setdefault(p, []).append(cam)
    answered = np.zeros((n_place, len(scene.cameras)), bool)
    columns = np.full((n_place, len(scene.cameras)), np.nan)
    alive_at: list[frozenset] = []
    index = {c.id: i for i, c in enumerate(scene.cameras)}
    clock = FrameClock(fps, session.n_frames)
    frame_mismatch = 0
    reselections: list[dict] = []
    asked_log: list[list[str]] = []
    t_start_wall = time.time()

    with tempfile.TemporaryDirectory(prefix="camnet-replay-") as tmp, \
            zenoh.open(zenoh_conf) as zs:
        workdir = Path(tmp)
        link = NodeLink(zs, room, scene.camera_ids)
        want = set(session.camera_ids)
        # Select for every trial with all cameras alive first (the bulk of the compute), so that
        # the nodes' playback does not compete with it for the CPU.
        selections.union(frozenset(want))
        nodes = start_nodes(session, room, listen, fps, workdir, skip=options.external)
        try:
            alive = link.wait_for(want, options.start_timeout)
            missing = want - alive
            if missing:
                tail = ""
                dead = [n for n in nodes.values() if n.proc.poll() is not None]
                if dead:
                    last = dead[0].log_path.read_text(errors="replace").strip().splitlines()[-1:]
                    tail = f" (node {dead[0].camera_id} exited: {last[0] if last else 'no output'})"
                raise UserError(f"nodes {', '.join(sorted(missing))} did not come up within "
                                f"{options.start_timeout:.0f} s{tail}", field="replay")
            t_ready = time.time()
            # Learn each node's frame clock from its latest measurement.
            first = link.query({c: P.MeasurementRequest() for c in alive}, timeout=1.0)
            for m in first.values():
                if m is not None:
                    clock.observe(m)
            bar = _progress(n_place, options.progress)
            last_alive = frozenset(alive)
            margin = 0.03 + 0.5 / fps  # processing time of the frame at the node
            for j, (pid, frame) in enumerate(zip(pids, frames)):
                for cam in kills.get(j, ()):
                    victim = nodes.get(cam)
                    if victim is None or victim.proc.poll() is not None:
                        continue
                    victim.proc.send_signal(signal.SIGKILL)
                    victim.killed_at = time.time()
                    log.warning("fault injection: killed node %s (pid %d) at placement %d", victim.camera_id,
                                victim.proc.pid, j)
                alive_now = frozenset(link.alive() & want)
                if alive_now != last_alive:
                    lost = sorted(last_alive - alive_now)
                    back = sorted(alive_now - last_alive)
                    log.warning("placement %d: candidates changed (lost %s, back %s): reselecting", j,
                                ", ".join(lost) or "-", ", ".join(back) or "-")
                    before = selections.count
                    selections.union(alive_now)
                    reselections.append({"placement": j, "lost": lost, "back": back,
                                         "plans_reselected": selections.count - before,
                                         "time_s": round(time.time() - t_start_wall, 3)})
                    last_alive = alive_now
                asked = selections.union(alive_now) if alive_now else set()
                asked_log.append(sorted(asked))
                # Wait until every asked node has captured this frame at least once.
                now = time.time()
                due = [clock.due(c, frame, now, margin) for c in asked if clock.known(c)]
                if due and max(due) > now:
                    time.sleep(max(due) - now)
                now = time.time()
                reqs = {c: (P.MeasurementRequest(timestamp=clock.request_time(c, frame, now, margin))
                            if clock.known(c) else P.MeasurementRequest()) for c in asked}
                answers = link.query(reqs, options.query_timeout) if reqs else {}
                for c, m in answers.items():
                    if m is not None and m.frame_index != frame:
                        frame_mismatch += 1
                        m = _fetch_frame(link, clock, c, frame, m, fps, margin, options.query_timeout)
                    if m is None:
                        continue
                    clock.observe(m)
                    answered[j, index[c]] = True
                    if m.seen:
                        columns[j, index[c]] = scaled_column(scene.cameras[index[c]], m.center_col, m.image_width)
                alive_at.append(alive_now)
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        finally:
            link.close()
            stop_nodes(nodes)
        node_events = [{"camera": e.camera_id, "event": e.kind, "time_s": round(e.time - t_start_wall, 3)}
                       for e in link.events]
        lost = []
        for e in link.events:
            if e.kind == "lost" and e.time >= t_ready:
                placement = next((j for j in range(n_place) if e.camera_id not in alive_at[j]), None)
                lost.append({"camera": e.camera_id, "time_s": round(e.time - t_start_wall, 3),
                             "noticed_at_placement": placement,
                             "killed_by_fault_injection": bool(nodes.get(e.camera_id) and nodes[e.camera_id].killed_at)})
        stats = link.stats.as_dict()

    t_eval = time.perf_counter()
    sizes = {c.camera_id: (c.width, c.height) for c in session.cameras}
    z = columns_z(scene, columns, sizes)
    acc, details = evaluate(selections, truth, z, alive_at, options.localizers, (0, show_k), columns,
                            min(options.bayes_trials, options.trials), sizes, gt.marker_height)
    eval_s = time.perf_counter() - t_eval
    methods = results_table(acc, exp, options.localizers)
    report = {
        "session": str(Path(session_path)),
        "scene": scene0.source,
        "units": scene.units,
        "fps": session.fps,
        "speed": options.speed,
        "placements": n_place,
        "trials": options.trials,
        "k": list(exp.ks),
        "localizer": "linear",
        "bayes_trials": min(options.bayes_trials, options.trials),
        "methods": methods,
        "virtual_occluders": {"static": [p.tolist() for p in virtual.static], "moving": options.moving_occluders,
                              "diameter": virtual.diameter},
        "seed": options.seed,
        "answered_fraction": float(answered.sum() / max(sum(len(a) for a in asked_log), 1)),
        "seen_fraction": float((~np.isnan(z)).sum() / max(answered.sum(), 1)),
        "nodes": {"started": sorted(nodes), "external": list(options.external), "events": node_events,
                  "lost": lost},
        "reselections": reselections,
        "asked": asked_log,
        "dropped": stats,
        "frame_requeries": frame_mismatch,
        "timing_s": {"total": round(time.monotonic() - t_wall, 2), "selection": round(selections.elapsed_s, 2),
                     "selections": selections.count, "evaluation": round(eval_s, 2)},
    }
    if options.rrd:
        write_rrd(options.rrd, scene, virtual, truth, details, report, show_k)
        report["rrd"] = str(options.rrd)
    if options.json_path:
        from camnet.files import atomic_write_text

        atomic_write_text(options.json_path, json.dumps(report, indent=1) + "\n")
    return report


def _fetch_frame(link: NodeLink, clock: FrameClock, camera_id: str, frame: int, m: P.Measurement, fps: float,
                 margin: float, timeout: float, attempts: int = 4) -> P.Measurement | None:
    """The clock's guess returned another frame (jitter, a loop boundary, an overloaded node that
    fell behind its pace): step from that answer to the wanted frame, waiting if it is still due."""
    for _ in range(attempts):
        clock.observe(m)
        ts = m.timestamp + (frame - m.frame_index) / fps
        wait = ts + margin - time.time()
        if wait > 0:
            time.sleep(min(wait, 1.0))
        m = link.query({camera_id: P.MeasurementRequest(timestamp=ts)}, timeout).get(camera_id)
        if m is None or m.frame_index == frame:
            return m
    return None


def columns_z(scene: Scene, columns: np.ndarray, sizes: dict[str, tuple[int, int]]) -> np.ndarray:
    """The paper's z_i (P, C) of the reported centre columns (P, C) (NaN: not seen), each camera's
    bearing model for its recorded image size."""
    from clusterhead.core.bayes import CameraModel

    z = np.empty_like(columns)
    for i, cam in enumerate(scene.cameras):
        z[:, i] = column_z(cam, CameraModel.from_camera(cam, *sizes[cam.id]), scene.target, columns[:, i])
    return z


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc="placements", unit="pl", file=sys.stderr, disable=not sys.stderr.isatty())


def write_rrd(path: str, scene: Scene, virtual: Virtual, truth: np.ndarray, details: dict, report: dict,
              show_k: int) -> None:
    from clusterhead.viz import RoomViz

    viz = RoomViz(scene, f"save:{path}")
    methods = list(report["methods"])
    for e in report["nodes"]["lost"]:
        viz.rec.set_time("placement", sequence=int(e["noticed_at_placement"] or 0))
        viz.log_event(f"node {e['camera']} lost at t = {e['time_s']:.1f} s", level="WARN")
    for p in sorted(details):
        d = details[p]
        viz.set_time(p, None, placement=p)
        viz.log_priors(scene.target, virtual.trial_priors[0])
        viz.log_occluders(virtual.drawn[0, p], virtual.diameter)
        viz.log_truth(truth[p])
        main = d.get("greedy") or d[next(iter(d))]
        viz.log_selection(main["cameras"], main["visibility"], label="greedy", seen=main["seen"])
        viz.log_estimate(main["mean"], main["cov"], "linear")
        viz.log_errors(main["predicted_mse"], float(np.linalg.norm(main["mean"] - truth[p])))
        for m in methods:
            if m in d:
                viz.log_series(f"error/by_method/{m}", float(np.linalg.norm(d[m]["mean"] - truth[p])))
    table = format_table(report["methods"], report["k"], report["units"])
    viz.log_document("summary", f"# Replay of {report['session']}\n\n"
                     f"{report['trials']} trials × {report['placements']} placements; trial 0 at k = {show_k} "
                     f"is shown on the map.\n\n```\n{table}\n```\n")
    viz.close()


# ============================================================================ command line


def parse_ks(text: str) -> tuple[int, ...]:
    try:
        if "-" in text:
            a, b = text.split("-", 1)
            ks = tuple(range(int(a), int(b) + 1))
        else:
            ks = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(f"expected a range like 2-7 or a list like 2,3,5, got {text!r}", field="--k") from None
    if not ks or min(ks) < 1:
        raise UserError(f"k must be >= 1, got {text!r}", field="--k")
    return ks


def parse_kill(text: str) -> tuple[str, int]:
    cam, sep, at = text.partition("@")
    if not sep or not at.isdigit():
        raise UserError(f"expected CAMERA@PLACEMENT, e.g. cam03@40, got {text!r}", field="--kill-node")
    return cam, int(at)


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="replay a recorded session through real node processes (Fig. 9)",
                              description=__doc__.split("\n\n")[0])
    add_replay_arguments(p)
    p.set_defaults(func=_cmd_replay)


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session folder (recordings/<name>/)")
    p.add_argument("--k", default="2-7", help="subset sizes: a range 2-7 or a list 2,3,5 (default 2-7)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated (default: all four)")
    p.add_argument("--trials", type=int, default=100, help="random moving-occluder priors (default 100, as the paper)")
    p.add_argument("--static-occluders", type=int, default=None,
                   help="virtual static occluders (default: the scene's that are not in the footage)")
    p.add_argument("--moving-occluders", type=int, default=10, help="virtual moving occluders (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0, help="play the videos this many times faster (default 1)")
    p.add_argument("--show-k", type=int, default=None, help="k shown in the Rerun recording (default 3)")
    p.add_argument("--rrd", default=None, help="write the Rerun recording here")
    p.add_argument("--json", dest="json_path", default=None, help="write the report here")
    p.add_argument("--listen", default=None, metavar="ENDPOINT", help="zenoh endpoint of the head (default: a free 127.0.0.1 port)")
    p.add_argument("--external", action="append", default=[], metavar="CAMERA",
                   help="do not start a node for this camera (its node runs elsewhere)")
    p.add_argument("--kill-node", action="append", default=[], metavar="CAM@PLACEMENT",
                   help="fault injection: SIGKILL this camera's node when the replay reaches that placement")
    p.add_argument("--start-timeout", type=float, default=60.0, help="seconds to wait for the nodes (default 60)")
    p.add_argument("--bayes-trials", type=int, default=0, metavar="N",
                   help="also localize the first N trials with the Bayesian estimator (about 25 s per trial)")


def options_from_args(args) -> ReplayOptions:
    return ReplayOptions(ks=parse_ks(args.k), methods=parse_methods(args.methods), trials=args.trials,
                         static_occluders=args.static_occluders, moving_occluders=args.moving_occluders,
                         seed=args.seed, speed=args.speed, show_k=args.show_k, rrd=args.rrd,
                         json_path=args.json_path, kill=tuple(parse_kill(k) for k in args.kill_node),
                         external=tuple(args.external), listen=args.listen, start_timeout=args.start_timeout,
                         bayes_trials=max(0, args.bayes_trials))


def print_report(report: dict) -> None:
    methods, ks, units = report["methods"], report["k"], report["units"]
    print(format_table(methods, ks, units, "rms",
                       f"Replay of {report['session']}: {report['trials']} trials x {report['placements']} placements, "
                       "paper's linear estimator"))
    if any("rms_visibility" in v for v in methods.values()):
        print()
        print(format_table(methods, ks, units, "rms_visibility", "visibility-aware linear estimator"))
    if any("rms_bayes" in v for v in methods.values()):
        print()
        print(format_table(methods, ks, units, "rms_bayes",
                           f"Bayesian estimator (first {report.get('bayes_trials', 0)} trials)"))
    for e in report["nodes"]["lost"]:
        print(f"node {e['camera']} lost at t = {e['time_s']:.1f} s (from placement {e['noticed_at_placement']} on, "
              "the head selected among the rest)")
    d = report["dropped"]
    if d["malformed"]:
        print(f"dropped {d['malformed']} malformed/unexpected answers: {d['malformed_by_reason']}")
    if report.get("rrd"):
        print(f"Rerun recording: {report['rrd']}  (view: rerun {report['rrd']})")
    t = report["timing_s"]
    print(f"took {t['total']:.1f} s ({t['selections']} selections in {t['selection']:.1f} s)")


def _cmd_replay(args) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    options = options_from_args(args)
    report = replay(args.session, options)
    print_report(report)
    return 0
