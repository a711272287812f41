"""Reporting for `clusterhead simulate`: the JSON summary, the text table and the Fig. 6-style plot.

Aggregation over scenes: the RMS of a method at k is sqrt(mean over scenes of the per-scene MSE),
i.e. the RMS over all drops of all scenes (every scene has the same number of drops), as the
paper's "averaged over 100 x 100 runs". Error bars are the standard deviation over scenes of the
per-scene RMS (one scene: the Monte-Carlo standard error instead).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from clusterhead.offline.simulate import SimulationResult


def _floats(a) -> list[float]:
    return [float(v) for v in np.asarray(a, float).ravel()]


def summary_json(result: SimulationResult) -> dict[str, Any]:
    """Everything the run measured, as plain JSON types. Only `run` depends on the machine."""
    cfg = result.config
    scenes = result.scenes
    ks = list(cfg.ks)
    n_scenes = len(scenes)
    methods: dict[str, Any] = {}
    for m in cfg.methods:
        mse = np.array([s.mse[m] for s in scenes])  # (scenes, len(ks))
        pred = np.array([s.predicted_mse[m] for s in scenes])
        va = np.array([s.mse_visibility_aware[m] for s in scenes])
        se = np.array([s.mse_se[m] for s in scenes])
        rms = np.sqrt(mse.mean(0))
        rms_se = np.sqrt((se**2).sum(0)) / n_scenes / (2 * np.maximum(rms, 1e-300))
        per_scene_rms = np.sqrt(mse)
        spread = per_scene_rms.std(0, ddof=1) if n_scenes > 1 else np.zeros(len(ks))
        methods[m] = {
            "rms": _floats(rms),
            "predicted_rms": _floats(np.sqrt(pred.mean(0))),
            "rms_visibility_aware": _floats(np.sqrt(va.mean(0))),
            "rms_std_over_scenes": _floats(spread),
            "rms_standard_error": _floats(rms_se),
            "seen_fraction": _floats(np.mean([s.seen_fraction[m] for s in scenes], axis=0)),
            "per_scene": {
                "rms": [_floats(r) for r in per_scene_rms],
                "predicted_rms": [_floats(np.sqrt(p)) for p in pred],
                "rms_visibility_aware": [_floats(np.sqrt(v)) for v in va],
                "cameras": [[[s.camera_ids[c] for c in sub] for sub in s.cameras[m]] for s in scenes],
            },
        }
    out: dict[str, Any] = {
        "preset": cfg.preset,
        "scene": None if cfg.scene is None else str(cfg.scene.source),
        "units": scenes[0].units if scenes else None,
        "k": ks,
        "config": {
            "scenes": cfg.scenes, "drops": cfg.drops, "seed": cfg.seed, "methods": list(cfg.methods),
            "occlusion_model": cfg.metric.occlusion_model, "quadrature_points": cfg.metric.quadrature_points,
        },
        "prior_rms": math.sqrt(float(np.mean([s.prior_mse for s in scenes]))) if scenes else None,
        "methods": methods,
        "greedy_equals_optimal": None,
        "greedy_excess_over_optimal": None,
    }
    if "greedy" in methods and "optimal" in methods:
        same = np.array([[set(g) == set(o) for g, o in zip(s.cameras["greedy"], s.cameras["optimal"])]
                         for s in scenes])
        out["greedy_equals_optimal"] = _floats(same.mean(0))
        out["greedy_equals_optimal_per_scene"] = [[bool(v) for v in row] for row in same]
        g, o = methods["greedy"], methods["optimal"]
        out["greedy_excess_over_optimal"] = {
            "rms": _floats(np.array(g["rms"]) / np.array(o["rms"]) - 1.0),
            "predicted_rms": _floats(np.array(g["predicted_rms"]) / np.array(o["predicted_rms"]) - 1.0),
        }
    out["run"] = {
        "workers": result.workers,
        "elapsed_s": result.elapsed_s,
        "selection_ms_median": {m: _floats(np.median([s.selection_s[m] for s in scenes], axis=0) * 1e3)
                                for m in cfg.methods},
        "selection_ms_max": {m: _floats(np.max([s.selection_s[m] for s in scenes], axis=0) * 1e3)
                             for m in cfg.methods},
        "worker_s": {"setup": float(sum(s.setup_s for s in scenes)),
                  "monte_carlo": float(sum(s.monte_carlo_s for s in scenes)),
                  **{f"select_{m}": float(sum(s.selection_s[m].sum() for s in scenes)) for m in cfg.methods}},
    }
    return out


def _pct(v: float, digits: int) -> str:
    """Signed percentage without a '-0.00%' for a value that rounds to zero."""
    v = 100 * v
    return f"{0.0 if abs(v) < 0.5 * 10**-digits else v:+.{digits}f}%"


def _range_text(ks: list[int]) -> str:
    if len(ks) > 2 and ks == list(range(ks[0], ks[-1] + 1)):
        return f"{ks[0]}..{ks[-1]}"
    return ",".join(str(k) for k in ks)


def format_report(summary: dict[str, Any]) -> str:
    """The tables a user reads: RMS (predicted) per method and k, greedy vs optimal, baselines."""
    cfg, run, ks = summary["config"], summary["run"], summary["k"]
    methods = summary["methods"]
    names = list(methods)
    units = summary["units"] or ""
    what = summary["preset"] or summary["scene"]
    lines = [
        f"{what}: {cfg['scenes']} scene{'s' if cfg['scenes'] != 1 else ''} x {cfg['drops']} drops, "
        f"k = {_range_text(ks)}, seed {cfg['seed']}, {cfg['occlusion_model']} occlusion model "
        f"({run['workers']} worker{'s' if run['workers'] != 1 else ''}, {run['elapsed_s']:.1f} s)",
        "",
        f"RMS localization error [{units}], paper's linear estimator: measured (predicted by the metric)",
    ]
    width = 17
    lines.append(" k  " + "".join(f"{n:<{width}}" for n in names))
    for i, k in enumerate(ks):
        cells = [f"{methods[n]['rms'][i]:.3f} ({methods[n]['predicted_rms'][i]:.3f})" for n in names]
        lines.append(f"{k:>2}  " + "".join(f"{c:<{width}}" for c in cells))
    lines += ["", f"RMS [{units}], visibility-aware estimator (only the cameras that saw the target)"]
    lines.append(" k  " + "".join(f"{n:<{width}}" for n in names))
    for i, k in enumerate(ks):
        lines.append(f"{k:>2}  " + "".join(f"{methods[n]['rms_visibility_aware'][i]:<{width}.3f}" for n in names))
    if summary["greedy_excess_over_optimal"] is not None:
        exc, same = summary["greedy_excess_over_optimal"], summary["greedy_equals_optimal"]
        lines += ["", "greedy vs optimal (same subset: fraction of scenes; excess: greedy's RMS over optimal's)",
                  " k  same subset  excess measured  excess predicted"]
        for i, k in enumerate(ks):
            measured, predicted = _pct(exc['rms'][i], 2), _pct(exc['predicted_rms'][i], 2)
            lines.append(f"{k:>2}  {same[i]:>11.0%}  {measured:>15}  {predicted:>16}")
    ref = "optimal" if "optimal" in methods else ("greedy" if "greedy" in methods else None)
    if ref is not None and len(names) > 1:
        base = np.array(methods[ref]["rms"])
        parts = [f"{n} {_pct(np.mean(np.array(methods[n]['rms']) / base - 1), 1)}" for n in names if n != ref]
        lines += ["", f"mean RMS excess over {ref} (over k): " + ", ".join(parts)]
    if summary["prior_rms"] is not None:
        lines.append(f"no camera at all (predict the prior mean): RMS {summary['prior_rms']:.3f} {units}")
    return "\n".join(line.rstrip() for line in lines)


COLORS = {"greedy": "tab:blue", "optimal": "black", "closest": "tab:red", "uniform": "tab:green"}
MARKERS = {"greedy": "o", "optimal": "s", "closest": "^", "uniform": "v"}


def plot_png(summary: dict[str, Any]) -> bytes:
    """Fig. 6-style PNG: RMS vs k per method with error bars over scenes (and the metric's
    prediction dotted); beside it each method's per-scene RMS excess over the optimum."""
    import matplotlib  # ~0.3 s to import: only when a plot is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    ks = np.array(summary["k"], float)
    methods = summary["methods"]
    names = list(methods)
    ref = "optimal" if "optimal" in methods else ("greedy" if "greedy" in methods else None)
    paired = ref is not None and len(names) > 1
    n_scenes = summary["config"]["scenes"]
    fig, axes = plt.subplots(1, 2 if paired else 1, figsize=(11 if paired else 6.2, 4.4), squeeze=False)
    ax = axes[0, 0]
    shift = 0.06 * (np.arange(len(names)) - (len(names) - 1) / 2)
    for j, n in enumerate(names):
        m = methods[n]
        bars = m["rms_std_over_scenes"] if n_scenes > 1 else m["rms_standard_error"]
        color = COLORS.get(n)
        ax.errorbar(ks + shift[j], m["rms"], yerr=bars, label=n, color=color, marker=MARKERS.get(n, "o"),
                    markersize=5, capsize=3, linewidth=1.5)
        ax.plot(ks + shift[j], m["predicted_rms"], linestyle=":", color=color, linewidth=1.2)
    units = summary["units"] or "units"
    ax.set_xlabel("number of selected cameras k")
    ax.set_ylabel(f"RMS localization error [{units}]")
    bar_text = "error bars: std over scenes" if n_scenes > 1 else "error bars: Monte-Carlo standard error"
    what = summary["preset"] or Path(summary["scene"] or "scene").name
    ax.set_title(f"{what}: {n_scenes} scene{'s' if n_scenes != 1 else ''} x {summary['config']['drops']} drops",
                 fontsize=10)
    ax.plot([], [], linestyle=":", color="gray", label="predicted by the metric")
    if summary["prior_rms"] is not None:
        ax.axhline(summary["prior_rms"], color="gray", linestyle="--", linewidth=1,
                   label="no camera (predict the prior mean)")
    top = max([summary["prior_rms"] or 0.0]
              + [max(np.add(m["rms"], m["rms_std_over_scenes"])) for m in methods.values()])
    ax.set_ylim(0, 1.08 * top)
    ax.legend(fontsize=8, title=bar_text, title_fontsize=7, loc="lower left", ncol=2)
    ax.set_xticks(summary["k"])
    ax.grid(alpha=0.3)
    if paired:
        ax2 = axes[0, 1]
        base = np.array(methods[ref]["per_scene"]["rms"])
        for j, n in enumerate(names):
            if n == ref:
                continue
            rel = 100 * (np.array(methods[n]["per_scene"]["rms"]) / base - 1)
            sem = rel.std(0, ddof=1) / math.sqrt(len(rel)) if len(rel) > 1 else np.zeros(len(ks))
            ax2.errorbar(ks + shift[j], rel.mean(0), yerr=sem, label=n, color=COLORS.get(n),
                         marker=MARKERS.get(n, "o"), markersize=5, capsize=3)
        ax2.axhline(0, color=COLORS.get(ref, "black"), linewidth=1)
        ax2.set_xlabel("number of selected cameras k")
        ax2.set_ylabel(f"RMS excess over {ref} [%]")
        ax2.set_title("same drops for every method" + ("; mean over scenes ± standard error" if n_scenes > 1 else ""),
                      fontsize=10)
        ax2.set_xticks(summary["k"])
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
