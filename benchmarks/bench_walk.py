"""Greedy k = 9 over a tracker's walked priors in the paper's room (issue 22: "incremental (a
tracker's next prior) <= 1 ms"; "N = 30, new prior, warm <= 5 ms").

    python -m benchmarks.bench_walk [--ticks 150] [--rounds 2] [--baseline REV|none]

The paper-fig6 room (30 cameras, 10 moving and 3 static occluders); a prior of 0.05 of the scene's
covariance whose mean walks 0.3 % of the scene's spread per tick; each tick builds the metric for
its prior and runs greedy, as the live head does today (from scratch: docs/performance.md says why
nothing is reused). The figure is the median thread CPU time per tick (`time.thread_time`, so it
holds on a busy machine) in a child process per tree; `--baseline REV` (default: the tree this
round of issue 22 started from) runs REV's tree too, in alternating rounds, prints the ratio and
checks both trees choose the same subsets with the same MSEs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.bench_selection import export_tree  # noqa: E402

BASELINE = "e5eb63b"
GOAL_NEW_MS, GOAL_INCREMENTAL_MS = 5.0, 1.0

_CHILD = r"""
import json, sys, time
import numpy as np
from clusterhead.blas import limit_blas_threads
limit_blas_threads()
from camnet.presets import paper_fig6_scene
from camnet.scene import GaussianPrior
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.selection import greedy
scene = paper_fig6_scene(np.random.default_rng(3))
room, occ = RoomModel.from_scene(scene), scene.moving_occluders
cov = np.asarray(scene.target.cov) * 0.05
spread = float(np.sqrt(np.trace(np.asarray(scene.target.cov))))
rng, mean, priors = np.random.default_rng(0), np.asarray(scene.target.mean, float).copy(), []
for _ in range(int(sys.argv[1])):
    mean = mean + rng.normal(0.0, 0.003 * spread, 2)
    priors.append(GaussianPrior(mean.copy(), cov))
tick = lambda p: greedy(prepare_metric(room, p, occ.priors, occ.diameter, MetricConfig()), 9)
tick(priors[0])
cpu, chosen = [], []
for p in priors:
    c0 = time.thread_time()
    s = tick(p)
    cpu.append(time.thread_time() - c0)
    chosen.append([list(map(int, s.cameras)), s.mse])
print(json.dumps({"cpu_ms": sorted(x * 1e3 for x in cpu)[len(cpu) // 2], "chosen": chosen}))
"""


def child(tree: Path, ticks: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", _CHILD, str(ticks)], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=150)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--baseline", default=BASELINE, metavar="REV", help="none: only this tree")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-walk-") as tmp:
        trees = {"working tree": ROOT}
        if args.baseline != "none":
            trees[args.baseline] = export_tree(args.baseline, Path(tmp))
            child(trees[args.baseline], 2)  # numba's cache for the exported tree
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                runs[name].append(child(tree, args.ticks))
    print(f"bench_walk: greedy k = 9, paper-fig6 room (30 cameras), {args.ticks} walked priors, metric from scratch "
          f"every tick; thread CPU per tick, median (load average {os.getloadavg()[0]:.1f})")
    med = {}
    for name, rs in runs.items():
        med[name] = statistics.mean(r["cpu_ms"] for r in rs)
        rounds = ", ".join(f"{r['cpu_ms']:.2f}" for r in rs)
        print(f"  {name}: {rounds} ms (new prior goal <= {GOAL_NEW_MS:g} ms: ratio {med[name] / GOAL_NEW_MS:.2f}; "
              f"incremental goal <= {GOAL_INCREMENTAL_MS:g} ms: ratio {med[name] / GOAL_INCREMENTAL_MS:.2f})")
    if len(trees) > 1:
        same = all(r["chosen"] == runs[args.baseline][0]["chosen"] for rs in runs.values() for r in rs)
        print(f"  working tree / {args.baseline}: {med['working tree'] / med[args.baseline]:.2f}; "
              f"same subsets and MSEs: {'yes' if same else 'NO'}")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
