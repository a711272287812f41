"""The replay's report: a typed record (`ReplayReport`) whose `as_json()` is the JSON that
`clusterhead replay --json` writes (its keys and their order are what users' scripts read), and its
text tables. RMS errors in the scene's units, times in seconds."""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

# method -> "predicted_rms" | "rms" | "rms_visibility" | "rms_bayes" -> one value per k (None: nothing localized)
MethodsTable = Mapping[str, Mapping[str, Sequence[float | None]]]


@dataclass(frozen=True)
class NodeEventRecord:
    """A node appearing or disappearing, seen through its liveliness token."""

    camera: str
    event: str  # "alive" | "lost"
    time_s: float  # since the replay started


@dataclass(frozen=True)
class NodeLoss:
    """A node lost during the placements, and from which placement on the head selected without it."""

    camera: str
    time_s: float  # since the replay started
    noticed_at_placement: int | None
    killed_by_fault_injection: bool


@dataclass(frozen=True)
class NodesReport:
    started: list[str]  # cameras whose node this replay started
    external: list[str]  # cameras whose node runs elsewhere
    events: list[NodeEventRecord]
    lost: list[NodeLoss]


@dataclass(frozen=True)
class Reselection:
    """The alive set changed before a placement: the plans that had to be selected again."""

    placement: int
    lost: list[str]
    back: list[str]
    plans_reselected: int
    time_s: float  # since the replay started


@dataclass(frozen=True)
class VirtualOccludersReport:
    static: list[list[list[float]]]  # polygons, units
    moving: int  # discs per trial
    diameter: float  # units


@dataclass(frozen=True)
class ReplayTiming:
    total: float  # wall time of the whole replay, s
    selection: float  # s
    selections: int  # plans selected
    evaluation: float  # s


@dataclass(frozen=True)
class ReplayAnswers:
    """What the nodes answered over the replay (the link's side of the report)."""

    answered_fraction: float
    seen_fraction: float
    asked: list[list[str]]  # per placement, the cameras asked
    dropped: dict[str, Any]  # the link's counts of dropped answers (clusterhead.live.link.LinkStats)
    frame_requeries: int
    clock_offsets_ms: dict[str, float] = field(default_factory=dict)  # camera -> node clock minus head clock


REPORT_KEYS = ("session", "scene", "units", "fps", "speed", "placements", "trials", "k", "localizer", "bayes_trials",
               "methods", "virtual_occluders", "seed", "answered_fraction", "seen_fraction", "nodes", "reselections",
               "asked", "dropped", "frame_requeries", "timing_s", "rrd", "clock_offsets_ms")
"""`clusterhead replay --json`'s keys, in order (one flat object, `answers` spread into it)."""


@dataclass(frozen=True)
class ReplayReport:
    """What `clusterhead replay` measured (its JSON: `as_json`, keys in REPORT_KEYS' order)."""

    session: str
    scene: str | None
    units: str
    fps: float  # the recording's frame rate
    speed: float
    placements: int
    trials: int
    k: list[int]
    localizer: str
    bayes_trials: int
    methods: dict[str, dict[str, list[float | None]]]
    virtual_occluders: VirtualOccludersReport
    seed: int
    nodes: NodesReport
    reselections: list[Reselection]
    answers: ReplayAnswers
    timing_s: ReplayTiming
    rrd: str | None = field(default=None)  # the Rerun recording written, when one was saved

    def as_json(self) -> dict[str, Any]:
        """The report as plain JSON types (`rrd` only when a recording was saved)."""
        flat = asdict(self)
        flat.update(flat.pop("answers"))
        return {k: flat[k] for k in REPORT_KEYS if k != "rrd" or self.rrd is not None}


def format_table(methods: MethodsTable, ks: Sequence[int], units: str, key: str = "rms", title: str = "") -> str:
    """One localizer's measured RMS [predicted RMS] per method (columns) and k (rows)."""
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


def format_replay_report(report: ReplayReport) -> str:
    """What `clusterhead replay` and `make demo` print: the tables, lost nodes, drops, timing."""
    methods, ks, units = report.methods, report.k, report.units
    parts = [format_table(methods, ks, units, "rms",
                          f"Replay of {report.session}: {report.trials} trials x {report.placements} placements, "
                          "paper's linear estimator")]
    if any("rms_visibility" in v for v in methods.values()):
        parts += ["", format_table(methods, ks, units, "rms_visibility", "visibility-aware linear estimator")]
    if any("rms_bayes" in v for v in methods.values()):
        parts += ["", format_table(methods, ks, units, "rms_bayes",
                                   f"Bayesian estimator (first {report.bayes_trials} trials)")]
    for e in report.nodes.lost:
        parts.append(f"node {e.camera} lost at t = {e.time_s:.1f} s (from placement {e.noticed_at_placement} on, "
                     "the head selected among the rest)")
    d = report.answers.dropped
    if d["malformed"]:
        parts.append(f"dropped {d['malformed']} malformed/unexpected answers: {d['malformed_by_reason']}")
    if report.rrd:
        parts.append(f"Rerun recording: {report.rrd}  (view: rerun {report.rrd})")
    t = report.timing_s
    parts.append(f"took {t.total:.1f} s ({t.selections} selections in {t.selection:.1f} s)")
    return "\n".join(parts)


def format_comparison(result: Mapping[str, Any]) -> str:
    """The selection comparison (`SelectionComparison.as_json()`) as the demo prints it."""
    names = list(result["methods"])
    lines = [f"Predicted RMS localization error ({result['units']}) on the paper's room, "
             f"{result['scenes']} random moving-occluder priors (prior RMS {result['prior_rms']:.1f}):",
             f"{'k':>3}  " + "  ".join(f"{n:>8}" for n in names)]
    for j, k in enumerate(result["k"]):
        lines.append(f"{k:>3}  " + "  ".join(f"{result['methods'][n]['predicted_rms'][j]:8.2f}" for n in names))
    return "\n".join(lines)


def rms_plot_png(report: Mapping[str, Any]) -> bytes:
    """RMS vs k per method (solid: measured, dashed: predicted), like the paper's Fig. 9, of a
    replay's JSON report or a selection comparison's."""
    import matplotlib  # ~0.3 s to import: only when a plot is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ks = report["k"]
    for i, (name, v) in enumerate(report["methods"].items()):
        color = f"C{i}"
        if "rms" in v:
            ax.plot(ks, v["rms"], "-o", color=color, label=f"{name}")
        ax.plot(ks, v["predicted_rms"], "--", color=color, alpha=0.7,
                label=f"{name} (predicted)" if "rms" in v else name)
    ax.set_xlabel("number of cameras k")
    ax.set_ylabel(f"RMS localization error ({report['units']})")
    ax.set_title("Replay of the demo session" if "trials" in report else "Selection on the paper's room")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
