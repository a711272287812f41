"""`make demo`: the main job on the bundled default.

With the bundled session `recordings/demo/` (the paper's experimental room, 16 cameras, the target
placed 100 times) it replays it through 16 real lab-node processes with the paper's virtual
occluders (`clusterhead replay`, default settings) and prints the Fig. 9 analogue: RMS error per
selection method and k, with the metric's prediction; it writes the JSON, a PNG plot and a Rerun
recording into --out. Without the session it prints the selection comparison on the paper's room
(`camnet.presets.paper_fig9_scene`): the predicted RMS of greedy / optimal / closest / uniform
for k = 2..7, averaged over random moving-occluder priors.

    python -m clusterhead.demo --out out
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from camnet.errors import UserError, run_cli

DEMO_SESSION = Path(__file__).resolve().parents[1] / "recordings" / "demo"
KS = (2, 3, 4, 5, 6, 7)


def selection_comparison(scenes: int = 20, seed: int = 0, ks=KS, methods=("greedy", "optimal", "closest", "uniform")) -> dict:
    """Predicted RMS per method and k on the paper's room, over `scenes` random occluder priors."""
    from clusterhead.core.geometry import RoomModel
    from clusterhead.core.metric import prepare_metric
    from camnet.presets import paper_fig9_scene
    from clusterhead.core.selection import select

    rng = np.random.default_rng(seed)
    mse = {m: np.zeros(len(ks)) for m in methods}
    room = None
    t0 = time.perf_counter()
    for _ in range(scenes):
        scene = paper_fig9_scene(rng)
        room = room or RoomModel.from_scene(scene)  # the cameras and static occluders do not change
        metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
        for m in methods:
            for j, k in enumerate(ks):
                mse[m][j] += select(m, metric, k).mse / scenes
    return {"scene": "paper-fig9", "scenes": scenes, "k": list(ks), "units": "inch",
            "prior_rms": math.sqrt(float(np.trace(paper_fig9_scene().target.cov))),
            "methods": {m: {"predicted_rms": [math.sqrt(v) for v in mse[m]]} for m in methods},
            "elapsed_s": time.perf_counter() - t0}


def print_comparison(result: dict) -> None:
    names = list(result["methods"])
    print(f"Predicted RMS localization error ({result['units']}) on the paper's room, "
          f"{result['scenes']} random moving-occluder priors (prior RMS {result['prior_rms']:.1f}):")
    print(f"{'k':>3}  " + "  ".join(f"{n:>8}" for n in names))
    for j, k in enumerate(result["k"]):
        print(f"{k:>3}  " + "  ".join(f"{result['methods'][n]['predicted_rms'][j]:8.2f}" for n in names))


def plot(report: dict, path: Path) -> None:
    """RMS vs k per method (solid: measured, dashed: predicted), like the paper's Fig. 9."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from camnet.files import atomic_write_bytes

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
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _main(argv=None) -> int:
    from camnet.files import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m clusterhead.demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out", help="output folder (default out/)")
    p.add_argument("--session", default=str(DEMO_SESSION), help="session to replay (default: recordings/demo)")
    p.add_argument("--trials", type=int, default=100, help="replay trials (default 100, as the paper)")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (default 1: the recorded frame rate)")
    p.add_argument("--selection-only", action="store_true", help="only the selection comparison (no replay)")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot make the output folder {out}: {exc.strerror}", field="--out") from None
    session = Path(args.session)
    if args.selection_only or not (session / "session.toml").is_file():
        if not args.selection_only:
            print(f"no session at {session}: showing the selection comparison instead of a replay\n")
        result = selection_comparison()
        print_comparison(result)
        atomic_write_text(out / "selection.json", json.dumps(result, indent=1) + "\n")
        plot(result, out / "selection.png")
        print(f"\nwrote {out / 'selection.json'} and {out / 'selection.png'}")
        return 0

    from clusterhead.replay import ReplayOptions, print_report, replay

    rrd = out / "replay.rrd"
    js = out / "replay.json"
    options = ReplayOptions(trials=args.trials, speed=args.speed, rrd=str(rrd), json_path=str(js))
    print(f"replaying {session} through one lab-node process per camera ({args.trials} trials of virtual "
          "occluders); this takes about a minute...", flush=True)
    report = replay(session, options)
    print()
    print_report(report)
    plot(report, out / "replay.png")
    print(f"wrote {js}, {out / 'replay.png'} and {rrd}")
    return 0


def main(argv=None) -> int:
    from clusterhead.blas import limit_blas_threads

    limit_blas_threads()
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
