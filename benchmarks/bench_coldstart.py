"""Cold start of `clusterhead select` (issue 22: whole process <= 0.5 s, its own elapsed_ms <= 300).

    python -m benchmarks.bench_coldstart [--runs 7] [--scene docs/examples/paper-fig9.toml] [--baseline REV|none]

Runs `python -m clusterhead.cli select SCENE -k 9 --json` as a fresh process `--runs` times and
prints the medians of its wall time and of the `elapsed_ms` it reports, then, in one more child
process, where the time goes: the interpreter, the command's imports (numpy, the head's core),
loading the kernels (the module built ahead of time by `python -m clusterhead.kernels_aot`, `make
kernels`; numba's JIT, its import and compiler context, when the module is missing or stale: the
line says which), the scene, the first metric and selection and the same selection warm.
`--baseline REV` (default: the tree this work started from) times the tree of git revision REV
too, run by run in turn with the working tree, and prints the ratios, so they hold on a busy machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.bench_selection import export_tree  # noqa: E402

SCENE = ROOT / "docs" / "examples" / "paper-fig9.toml"
GOAL_WHOLE_S, GOAL_ELAPSED_MS = 0.5, 300.0
ISSUE22_BASE = "e5eb63b"  # the tree this round of issue 22 started from: numba loaded by every select

_PHASES = r"""
import sys, time, json
t0 = time.perf_counter()
import numpy
t1 = time.perf_counter()
from clusterhead.commands import select as S
from clusterhead import aot
from clusterhead.core import kernels
t2 = time.perf_counter()
aot.load() or kernels._resolve()
t3 = time.perf_counter()
from camnet.scene import load_scene
scene = load_scene(sys.argv[1]); room, build = S.scene_metric(scene, None, None)
t4 = time.perf_counter()
S.select(scene.selection.method, build(), 9)
t5 = time.perf_counter()
S.select(scene.selection.method, build(), 9)
t6 = time.perf_counter()
ms = lambda a, b: (b - a) * 1e3
print(json.dumps({"numpy import": ms(t0, t1), "the command's imports": ms(t1, t2),
                  f"kernels loaded ({kernels.mode()}; numba imported: {'numba' in sys.modules})": ms(t2, t3),
                  "scene": ms(t3, t4), "first metric + selection": ms(t4, t5), "warm metric + selection": ms(t5, t6)}))
"""


def _children_cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def one_run(tree: Path, scene: Path) -> tuple[float, float, float]:
    """(whole process s, its elapsed_ms, its CPU s) of one `clusterhead select` in `tree`. The CPU
    time (user + system) is what the wall time would be on a free core: it holds on a busy machine."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0, c0 = time.perf_counter(), _children_cpu_s()
    out = subprocess.run([sys.executable, "-m", "clusterhead.cli", "select", str(scene), "-k", "9", "--json"],
                         cwd=tree, env=env, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, float(json.loads(out)["elapsed_ms"]), _children_cpu_s() - c0


def phases(tree: Path, scene: Path) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], env=env, check=True)
    start = (time.perf_counter() - t0) * 1e3
    out = subprocess.run([sys.executable, "-c", _PHASES, str(scene)], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    return {"interpreter start and exit": start, **json.loads(out.strip().splitlines()[-1])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=7)
    p.add_argument("--scene", type=Path, default=SCENE)
    p.add_argument("--baseline", default=ISSUE22_BASE, metavar="REV",
                   help="also time git revision REV, run by run in turn (none: only this tree)")
    args = p.parse_args(argv)
    if args.baseline == "none":
        args.baseline = None
    scene = args.scene.resolve()
    with tempfile.TemporaryDirectory(prefix="bench-coldstart-") as tmp:
        trees = {"working tree": ROOT}
        if args.baseline:
            trees[args.baseline] = export_tree(args.baseline, Path(tmp))
        for tree in trees.values():
            one_run(tree, scene)  # numba's cache compiled and the files in the page cache
        runs: dict[str, list[tuple[float, float, float]]] = {name: [] for name in trees}
        for _ in range(args.runs):
            for name, tree in trees.items():
                runs[name].append(one_run(tree, scene))
        load = os.getloadavg()[0]
        print(f"bench_coldstart: `clusterhead select {scene.name} -k 9 --json`, {args.runs} fresh processes per tree "
              f"(load average {load:.1f})")
        med = {}
        for name, rs in runs.items():
            whole, elapsed, cpu = (np.median([r[i] for r in rs]) for i in range(3))
            med[name] = (whole, elapsed, cpu)
            print(f"  {name}: whole process {whole * 1e3:.0f} ms (goal <= {GOAL_WHOLE_S * 1e3:.0f}: ratio "
                  f"{whole / GOAL_WHOLE_S:.2f}), elapsed_ms {elapsed:.0f} (goal <= {GOAL_ELAPSED_MS:.0f}: ratio "
                  f"{elapsed / GOAL_ELAPSED_MS:.2f}); min {min(r[0] for r in rs) * 1e3:.0f} / "
                  f"{min(r[1] for r in rs):.0f} ms; process CPU {cpu * 1e3:.0f} ms (ratio to the goal "
                  f"{cpu / GOAL_WHOLE_S:.2f})")
        if args.baseline:
            (w, e, c), (bw, be, bc) = med["working tree"], med[args.baseline]
            print(f"  working tree / {args.baseline}: whole process {w / bw:.2f}, elapsed_ms {e / be:.2f}, "
                  f"process CPU {c / bc:.2f}")
        print("  where the time goes (one process, ms):")
        for what, ms in phases(ROOT, scene).items():
            print(f"    {what:52s} {ms:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
