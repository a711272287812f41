"""`clusterhead replay SESSION`: the paper's experiment (section 3.2, Fig. 9) on a recorded session,
through real lab-node processes, with virtual occluders. This module is the orchestration; the
experiment's math is `clusterhead.core.experiment`, the node processes `clusterhead.offline.nodes`, the
report `clusterhead.offline.reports`, the flags `clusterhead.commands.replay`.

1. One real `labnode run` process per camera of the session plays its video (`file:` source,
   paced at the recorded rate times `speed`, looping), all talking zenoh to this head over
   127.0.0.1 with explicit ports.
2. Virtual occluders as in the paper: fixed virtual static occluders (the scene's static occluders
   that are not physically in the footage, plus random boxes up to `static_occluders`), and for
   each trial random priors for `moving_occluders` discs (diameter from the scene), from which
   the discs are drawn anew at each placement of the target.
3. For every trial, method and k the head selects with the occluders' priors known, among the
   cameras alive at that moment. At each placement it queries the cameras that any of those
   selections chose (one recorded frame serves every trial and method, as in the paper), for
   the frame in the middle of the placement. Measurements of cameras that would have been
   occluded, had the occluders been real, are thrown away; the target is localized with the paper's
   linear estimator (and the visibility-aware one) for every trial, method and k.
4. Returns the RMS error per method and k over all trials × placements next to the metric's
   prediction (`ReplayReport`), writes the JSON and a Rerun recording (trial 0, every method at
   `show_k`).

Faults: a node that dies is noticed through its liveliness token; the head reselects among the
rest from the next placement on and the report names the node and when it was lost. Malformed
answers are dropped, counted and logged. `kill` (CAM, PLACEMENT) injects such a failure (SIGKILL
of that node's process) to see it happen. Times are in seconds.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from camnet import protocol as P
from camnet.files import atomic_write_text
from camnet.errors import UserError
from camnet.keys import HEAD
from camnet.network import Security, zenoh_config
from camnet.scene import Scene
from clusterhead.core.experiment import (DEFAULT_KS, REPLAY_LOCALIZERS, ExperimentConfig, ExperimentError, Selections,
                                         ShownFix, Virtual, columns_z, draw_virtual, evaluate, results_table,
                                         with_static)
from clusterhead.core.fusion import scaled_column
from clusterhead.core.metric import MetricConfig
from clusterhead.core.quadrature import DEFAULT_POINTS
from clusterhead.core.selection import METHODS
from clusterhead.live.link import NodeLink
from clusterhead.live.monitor import Monitor
from clusterhead.live.session import session_error
from clusterhead.offline.nodes import NodeProcess, free_port, last_log_line, make_workdir, start_nodes, stop_nodes
from clusterhead.offline.reports import (NodeEventRecord, NodeLoss, NodesReport, ReplayAnswers, ReplayReport,
                                         ReplayTiming, Reselection, VirtualOccludersReport, format_table)
from recordings.session import GroundTruth, Session, load_session

log = logging.getLogger("clusterhead.offline.replay")


OPTION_RANGES = (("trials", 1, 100_000), ("moving_occluders", 0, 1000), ("static_occluders", 0, 1000),
                 ("speed", 0.01, 100.0), ("start_timeout", 0.1, 3600.0), ("query_timeout", 0.001, 10.0),
                 ("bayes_trials", 0, 100_000), ("seed", 0, 2**32 - 1))
"""Each numeric option's documented range (inclusive; docs/clusterhead.md)."""


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay. A value out of range is an `ExperimentError` naming its field (the command
    that made the options maps it to its flag)."""

    ks: tuple[int, ...] | None = None  # None: DEFAULT_KS, those the session has cameras for
    methods: tuple[str, ...] = METHODS
    trials: int = 100
    static_occluders: int | None = None
    moving_occluders: int = 10
    seed: int = 0
    speed: float = 1.0  # times the recorded frame rate
    show_k: int | None = None
    localizers: tuple[str, ...] = REPLAY_LOCALIZERS
    rerun: str | None = None  # Rerun sink: save:FILE.rrd | serve[:PORT] | connect[:URL]
    json_path: str | None = None
    kill: tuple[tuple[str, int], ...] = ()  # (camera, placement index): SIGKILL that node there
    external: tuple[str, ...] = ()  # cameras whose node runs elsewhere (not started here)
    listen: str | None = None  # zenoh endpoint of the head (default: a free 127.0.0.1 port)
    start_timeout: float = 60.0  # s
    query_timeout: float = 0.25  # s
    progress: bool = True
    bayes_trials: int = 0  # also localize the first N trials with the Bayesian estimator (slow)
    keys: Path | None = None  # the lab's keys folder: the head and its nodes talk mutual TLS (tls/127.0.0.1)

    def __post_init__(self) -> None:
        for name, low, high in OPTION_RANGES:
            value = getattr(self, name)
            if value is None and name == "static_occluders":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low <= value <= high:
                raise ExperimentError(f"must be a finite number between {low:g} and {high:g}, got {value!r}", name)


def placement_frames(gt: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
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
        self.period = n_frames / fps  # s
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


# ============================================================================ set-up


@dataclass(frozen=True)
class _Setup:
    """The session, the scene the head selects in, the placements and the virtual occluders."""

    session: Session
    scene: Scene  # the session's cameras, real plus virtual static occluders
    source: str | None  # the session's scene file
    truth: np.ndarray  # (P, 2) placements, units
    frames: np.ndarray  # (P,) the frame queried for each placement
    virtual: Virtual
    experiment: ExperimentConfig
    show_k: int


def _check_options(session: Session, options: ReplayOptions) -> None:
    for k in options.ks:
        if not 1 <= k <= len(session.cameras):
            raise ExperimentError(f"k = {k} must be between 1 and the {len(session.cameras)} cameras", "ks")
    for cam, _ in options.kill:
        if cam not in session.camera_ids:
            raise ExperimentError(f"no camera {cam!r} in the session", "kill")


def _set_up(session_path: str | os.PathLike, options: ReplayOptions) -> _Setup:
    session = load_session(session_path)
    scene0 = session.scene
    gt = session.ground_truth
    if scene0 is None:
        raise UserError("the session has no scene", source=str(session_path), field="scene")
    if not any(cam.n_frames for cam in session.cameras):
        raise UserError("holds no frame (every camera's n_frames = 0: an empty recording): record it again",
                        source=str(session_path), field="cameras")
    if gt is None or len(gt.placements) == 0:
        raise UserError("the session has no placements in its ground truth (a replay needs them)",
                        source=str(session_path), field="ground_truth")
    if options.ks is None:  # the default sizes, clamped as `simulate` and `score` clamp theirs
        n = len(session.cameras)
        options = replace(options, ks=tuple(k for k in DEFAULT_KS if k <= n) or (n,))
    _check_options(session, options)
    pids, frames = placement_frames(gt)
    virtual = draw_virtual(scene0, gt.real_static_occluders, options.static_occluders, options.moving_occluders,
                           options.trials, len(pids), options.seed)
    scene = with_static(scene0, virtual.static, gt.real_static_occluders)
    # Cameras of the scene without a recording cannot be asked: the candidates are the session's.
    scene = replace(scene, cameras=tuple(c for c in scene.cameras if c.id in set(session.camera_ids)))
    sel = scene.selection
    metric_cfg = MetricConfig(sel.occlusion_model, sel.quadrature_points or DEFAULT_POINTS)
    exp = ExperimentConfig(tuple(options.ks), tuple(options.methods), metric_cfg)
    show_k = options.show_k if options.show_k is not None else (3 if 3 in options.ks else options.ks[0])
    return _Setup(session, scene, scene0.source, gt.placements[pids], frames, virtual, exp, show_k)


# ============================================================================ the placements


@dataclass
class _Collected:
    """What querying the nodes gathered, placement by placement."""

    columns: np.ndarray  # (P, C) reported centre columns, NaN: not seen / no answer
    answered: np.ndarray  # (P, C) bool
    alive_at: list[frozenset] = field(default_factory=list)  # the candidates at each placement
    asked: list[list[str]] = field(default_factory=list)
    reselections: list[Reselection] = field(default_factory=list)
    frame_requeries: int = 0
    started: list[str] = field(default_factory=list)
    events: list[NodeEventRecord] = field(default_factory=list)
    lost: list[NodeLoss] = field(default_factory=list)
    dropped: dict[str, Any] = field(default_factory=dict)
    clock_offsets_ms: dict[str, float] = field(default_factory=dict)


class _Placements:
    """The replay's loop over the placements, against running nodes."""

    def __init__(self, setup: _Setup, options: ReplayOptions, link: NodeLink, nodes: dict[str, NodeProcess],
                 selections: Selections, t_start: float):
        self.setup, self.options, self.link, self.nodes, self.selections = setup, options, link, nodes, selections
        self.t_start = t_start  # time.time() when the replay began
        self.want = set(setup.session.camera_ids)
        self.index = {c.id: i for i, c in enumerate(setup.scene.cameras)}
        self.fps = setup.session.fps * options.speed
        self.clock = FrameClock(self.fps, setup.session.n_frames)
        self.margin = 0.03 + 0.5 / self.fps  # processing time of the frame at the node
        self.kills: dict[int, list[str]] = {}
        for cam, p in options.kill:
            self.kills.setdefault(p, []).append(cam)
        shape = (len(setup.frames), len(setup.scene.cameras))
        self.out = _Collected(np.full(shape, np.nan), np.zeros(shape, bool))

    def wait_for_nodes(self) -> frozenset:
        alive = self.link.wait_for(self.want, self.options.start_timeout)
        missing = self.want - alive
        if missing:
            dead = [n for n in self.nodes.values() if n.proc.poll() is not None]
            tail = f" (node {dead[0].camera_id} exited: {last_log_line(dead[0])})" if dead else ""
            raise UserError(f"nodes {', '.join(sorted(missing))} did not come up within "
                            f"{self.options.start_timeout:.0f} s{tail}", field="replay")
        # Each node's clock offset first (requests and answers are then on this head's clock),
        # then its frame clock from its latest measurement.
        Monitor(self.link, 1.0 / self.fps).exchange(sorted(alive), 6)
        first = self.link.query({c: P.MeasurementRequest() for c in alive}, timeout=1.0, record=False)
        for m in first.values():
            if m is not None:
                self.clock.observe(m)
        return frozenset(alive)

    def _kill_due(self, j: int) -> None:
        for cam in self.kills.get(j, ()):
            victim = self.nodes.get(cam)
            if victim is None or victim.proc.poll() is not None:
                continue
            victim.proc.send_signal(signal.SIGKILL)
            victim.killed_at = time.time()
            log.warning("fault injection: killed node %s (pid %d) at placement %d", victim.camera_id,
                        victim.proc.pid, j)

    def _reselect(self, j: int, last_alive: frozenset, alive_now: frozenset) -> None:
        lost = sorted(last_alive - alive_now)
        back = sorted(alive_now - last_alive)
        log.warning("placement %d: candidates changed (lost %s, back %s): reselecting", j,
                    ", ".join(lost) or "-", ", ".join(back) or "-")
        before = self.selections.count
        self.selections.union(alive_now)
        self.out.reselections.append(Reselection(j, lost, back, self.selections.count - before,
                                                 round(time.time() - self.t_start, 3)))

    def _query(self, j: int, frame: int, asked: set[str]) -> None:
        clock, margin, timeout = self.clock, self.margin, self.options.query_timeout
        # Wait until every asked node has captured this frame at least once.
        now = time.time()
        due = [clock.due(c, frame, now, margin) for c in asked if clock.known(c)]
        if due and max(due) > now:
            time.sleep(max(due) - now)
        now = time.time()
        reqs = {c: (P.MeasurementRequest(timestamp=clock.request_time(c, frame, now, margin))
                    if clock.known(c) else P.MeasurementRequest()) for c in asked}
        answers = self.link.query(reqs, timeout, record=False) if reqs else {}
        cameras = self.setup.scene.cameras
        for c, m in answers.items():
            if m is not None and m.frame_index != frame:
                self.out.frame_requeries += 1
                m = _fetch_frame(self.link, clock, c, frame, m, self.fps, margin, timeout)
            if m is None:
                continue
            clock.observe(m)
            i = self.index[c]
            self.out.answered[j, i] = True
            if m.seen:
                self.out.columns[j, i] = scaled_column(cameras[i], m.center_col, m.image_width)

    def run(self, alive: frozenset) -> None:
        bar = _progress(len(self.setup.frames), self.options.progress)
        last_alive = alive
        for j, frame in enumerate(self.setup.frames):
            self._kill_due(j)
            alive_now = frozenset(self.link.alive() & self.want)
            if alive_now != last_alive:
                self._reselect(j, last_alive, alive_now)
                last_alive = alive_now
            asked = self.selections.union(alive_now) if alive_now else set()
            self.out.asked.append(sorted(asked))
            self._query(j, int(frame), asked)
            self.out.alive_at.append(alive_now)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()

    def finish(self, t_ready: float) -> _Collected:
        """The node events and losses (after the nodes stopped), and the link's drop counts."""
        out, n_place = self.out, len(self.setup.frames)
        out.started = sorted(self.nodes)
        out.events = [NodeEventRecord(e.camera_id, e.kind, round(e.time - self.t_start, 3)) for e in self.link.events]
        for e in self.link.events:
            if e.kind == "lost" and e.time >= t_ready:
                placement = next((j for j in range(n_place) if e.camera_id not in out.alive_at[j]), None)
                node = self.nodes.get(e.camera_id)
                out.lost.append(NodeLoss(e.camera_id, round(e.time - self.t_start, 3), placement,
                                         bool(node and node.killed_at)))
        out.dropped = self.link.stats.as_dict()
        out.clock_offsets_ms = {c: round(smp.offset * 1e3, 3) for c, smp in sorted(self.link.clock_table().items())}
        return out


def _collect(setup: _Setup, options: ReplayOptions, selections: Selections) -> _Collected:
    """Start the nodes, query them at every placement, stop them."""
    scheme = "tls" if options.keys is not None else "tcp"
    listen = options.listen or f"{scheme}/127.0.0.1:{free_port()}"
    security = None if options.keys is None else Security(Path(options.keys), HEAD)
    try:
        zenoh_conf = zenoh_config(listen=[listen], security=security)
    except P.ProtocolError as exc:
        raise ExperimentError(str(exc), "listen") from None
    t_start = time.time()
    try:
        zs = zenoh.open(zenoh_conf)
    except zenoh.ZError as exc:
        raise ExperimentError(session_error(exc).reason, "listen") from None
    tmp = make_workdir()
    try:
        with zs:
            return _run_nodes(setup, options, selections, zs, listen, tmp, t_start)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run_nodes(setup: _Setup, options: ReplayOptions, selections: Selections, zs, listen: str, tmp: Path,
               t_start: float) -> _Collected:
    """On the open session: start the nodes (their files in `tmp`), query every placement, stop them."""
    room = setup.scene.room.name
    link = NodeLink(zs, room, setup.scene.camera_ids)
    # Select for every trial with all cameras alive first (the bulk of the compute), so that
    # the nodes' playback does not compete with it for the CPU.
    selections.union(frozenset(setup.session.camera_ids))
    fps = setup.session.fps * options.speed
    nodes = start_nodes(setup.session, room, listen, fps, tmp, skip=options.external, keys=options.keys)
    loop = _Placements(setup, options, link, nodes, selections, t_start)
    try:
        alive = loop.wait_for_nodes()
        t_ready = time.time()
        loop.run(alive)
    finally:
        link.close()
        stop_nodes(nodes)
    return loop.finish(t_ready)


def replay(session_path: str | os.PathLike, options: ReplayOptions) -> ReplayReport:
    """Run the whole replay; returns the report (also written to options.json_path as JSON)."""
    t_wall = time.monotonic()
    setup = _set_up(session_path, options)
    selections = Selections(setup.scene, setup.virtual, setup.experiment)
    got = _collect(setup, options, selections)

    t_eval = time.perf_counter()
    scene = setup.scene
    sizes = {c.camera_id: (c.width, c.height) for c in setup.session.cameras}
    z = columns_z(scene, got.columns, sizes)
    bayes_trials = min(options.bayes_trials, options.trials)
    acc, details = evaluate(selections, setup.truth, z, got.alive_at, options.localizers, (0, setup.show_k),
                            got.columns, bayes_trials, sizes, setup.session.ground_truth.marker_height)
    eval_s = time.perf_counter() - t_eval
    virtual = setup.virtual
    report = ReplayReport(
        session=str(Path(session_path)), scene=setup.source, units=scene.units, fps=setup.session.fps,
        speed=options.speed, placements=len(setup.frames), trials=options.trials, k=list(setup.experiment.ks),
        localizer="linear", bayes_trials=bayes_trials,
        methods=results_table(acc, setup.experiment, options.localizers),
        virtual_occluders=VirtualOccludersReport([p.tolist() for p in virtual.static], options.moving_occluders,
                                                 virtual.diameter),
        seed=options.seed,
        nodes=NodesReport(got.started, list(options.external), got.events, got.lost),
        reselections=got.reselections,
        answers=ReplayAnswers(float(got.answered.sum() / max(sum(len(a) for a in got.asked), 1)),
                              float((~np.isnan(z)).sum() / max(got.answered.sum(), 1)), got.asked, got.dropped,
                              got.frame_requeries, got.clock_offsets_ms),
        timing_s=ReplayTiming(round(time.monotonic() - t_wall, 2), round(selections.elapsed_s, 2),
                              selections.count, round(eval_s, 2)))
    if options.rerun:
        report = replace(report, rrd=write_recording(options.rerun, scene, virtual, setup.truth, details, report,
                                                     setup.show_k))
    if options.json_path:
        atomic_write_text(options.json_path, json.dumps(report.as_json(), indent=1) + "\n")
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
        m = link.query({camera_id: P.MeasurementRequest(timestamp=ts)}, timeout, record=False).get(camera_id)
        if m is None or m.frame_index == frame:
            return m
    return None


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm  # optional: no progress bar without it
    except ImportError:
        return None
    return tqdm(total=total, desc="placements", unit="pl", file=sys.stderr, disable=not sys.stderr.isatty())


def write_recording(sink: str, scene: Scene, virtual: Virtual, truth: np.ndarray,
                    details: dict[int, dict[str, ShownFix]], report: ReplayReport, show_k: int) -> str | None:
    """The Rerun recording of trial 0 (every method at `show_k`) to `sink`; returns the file
    written for a `save:` sink, else None."""
    from clusterhead.views.viz import RoomViz  # imports rerun (~0.5 s): only for --rerun

    viz = RoomViz(scene, sink)
    for e in report.nodes.lost:
        viz.rec.set_time("placement", sequence=int(e.noticed_at_placement or 0))
        viz.log_event(f"node {e.camera} lost at t = {e.time_s:.1f} s", level="WARN")
    for p in sorted(details):
        d = details[p]
        viz.set_time(p, None, placement=p)
        viz.log_priors(scene.target, virtual.trial_priors[0])
        viz.log_occluders(virtual.drawn[0, p], virtual.diameter)
        viz.log_truth(truth[p])
        main = d.get("greedy") or d[next(iter(d))]
        viz.log_selection(main.cameras, main.visibility, label="greedy", seen=main.seen)
        viz.log_estimate(main.mean, main.cov, "linear")
        viz.log_errors(main.predicted_mse, float(np.linalg.norm(main.mean - truth[p])))
        for m in report.methods:
            if m in d:
                viz.log_series(f"error/by_method/{m}", float(np.linalg.norm(d[m].mean - truth[p])))
    table = format_table(report.methods, report.k, report.units)
    viz.log_document("summary", f"# Replay of {report.session}\n\n"
                     f"{report.trials} trials × {report.placements} placements; trial 0 at k = {show_k} "
                     f"is shown on the map.\n\n```\n{table}\n```\n")
    viz.close()
    return str(viz.sink.target) if viz.sink.kind == "save" else None
