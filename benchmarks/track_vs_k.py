"""MODA of `clusterhead track` against the number of cameras K, per selector, on a dataset, and its PNG.

Run: ``.venv/bin/python -m benchmarks.track_vs_k DATASET --out docs/results-track-k.png``
(``--ks 2,3,4`` and ``--selectors greedy,static`` to choose). Each point is one
`clusterhead.offline.track.run_tracking` over the whole dataset with `--runs boxes`; it prints one
JSON line per point. Minutes on WILDTRACK's even half: not a test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from recordings.dataset import load_dataset  # noqa: E402
from clusterhead.offline.track import run_tracking  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("--out", required=True, help="the PNG")
    p.add_argument("--ks", default="2,3,4,5,6")
    p.add_argument("--selectors", default="greedy,static")
    args = p.parse_args(argv)
    d = load_dataset(args.dataset)
    ks = [int(k) for k in args.ks.split(",")]
    every = run_tracking(d, d.scene, None, "greedy", "boxes").summary["MODA"]
    print(json.dumps({"cameras": "all", "MODA": every}), flush=True)
    curves: dict[str, list[float]] = {}
    for selector in args.selectors.split(","):
        for k in ks:
            s = run_tracking(d, d.scene, k, selector, "boxes").summary
            print(json.dumps(s), flush=True)
            curves.setdefault(selector, []).append(s["MODA"])
    import matplotlib  # the plot only, after minutes of tracking: keep the start fast

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after choosing the headless backend

    fig, ax = plt.subplots(figsize=(6, 4))
    for selector, moda in curves.items():
        ax.plot(ks, moda, marker="o", label=f"--selector {selector}")
    ax.axhline(every, color="grey", linestyle=":", label=f"all {len(d.cameras)} cameras")
    ax.set_xlabel("cameras reporting per frame (K)")
    ax.set_ylabel("MODA (50 cm)")
    ax.set_title(f"clusterhead track --runs boxes on {Path(args.dataset).name}")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
