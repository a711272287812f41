"""Selection speed: greedy and optimal at k = 9 in the paper's simulation room (30 cameras, 10
moving and 3 static occluders) on one core, and greedy with 1000 cameras on one core and on two
(the metric's camera rows split over threads, `clusterhead.core.parallel`, CAMNET_SELECTION_THREADS).

Every timing includes all that a new prior costs (the priors change every tick): building the
tick's metric tables from the target and occluder priors, then selecting. The room model
(cameras, static occluders) is built once, as in the running cluster head. Each figure is
printed with its ratio to a straightforward implementation of the paper's Fig. 5 that
recomputes p_ij on the full quadrature for every candidate.

The N = 1000 figures are medians over the same `--ticks` priors (the circle also with the next
lattices down, 9 x 9 and 5 x 5, and the default metric's MSE of the subsets they choose; the
two-thread figures in a child process on two CPUs, with a check that they choose the same
subsets); `--baseline REV` measures them also on the tree of git revision REV (exported with
`git archive` into a temporary folder and run in a child process, alternating with the working
tree's), so that today's figure and the new one come from one run, and checks that both choose
the same subsets.

Run: `.venv/bin/python -m benchmarks.bench_selection [--ticks N] [--quick] [--baseline REV]`
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from math import comb
from pathlib import Path

import numpy as np

from camnet.presets import paper_fig6_scene, random_occluder_priors, rotated_cov
from camnet.scene import Camera, GaussianPrior, MovingOccluders, Room, Scene, SelectionConfig
from camnet.polygons import circle_polygon
from clusterhead.blas import limit_blas_threads
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric, solve_psd
from clusterhead.core.occlusion import (
    OccluderTables, cover_probability, lens_geometry, lens_probability, stadium_probability,
)
from clusterhead.core.quadrature import place_rule, unit_rule
from clusterhead.core.selection import greedy, optimal


def pin_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned"


def tick_priors(scene: Scene, rng: np.random.Generator):
    """A new target prior and new moving-occluder priors, as the paper draws them."""
    r = 50.0 * math.sqrt(rng.uniform())
    a = rng.uniform(0, 2 * math.pi)
    target = GaussianPrior(np.array([r * math.cos(a), r * math.sin(a)]),
                           rotated_cov((100.0, 12.5), rng.uniform(0, math.pi)))

    def in_disc(g):
        rr, aa = 80.0 * math.sqrt(g.uniform()), g.uniform(0, 2 * math.pi)
        return np.array([rr * math.cos(aa), rr * math.sin(aa)])

    return target, random_occluder_priors(rng, len(scene.moving_occluders.priors) or 10, in_disc)


def ring_room(n: int) -> Scene:
    center, radius = np.zeros(2), 100.0
    ang = 2 * np.pi * np.arange(n) / n
    cams = tuple(Camera(f"cam{i:04d}", radius * np.array([math.cos(t), math.sin(t)]), t + math.pi,
                        math.radians(60.0), 5.0, 0.01) for i, t in enumerate(ang))
    base = paper_fig6_scene(np.random.default_rng(0))
    return Scene("inch", Room(circle_polygon(center, radius), (center, radius), "ring"), cams, base.static_occluders,
                 base.target, MovingOccluders(2.0, base.moving_occluders.priors), SelectionConfig(), "ring")


def hall_room(n: int, seed: int = 7) -> Scene:
    """n cameras at random places and headings in a 1000 x 1000 hall (a building-wide network):
    only the cameras whose FOV reaches the prior take part, the rest are pruned."""
    rng = np.random.default_rng(seed)
    side = 1000.0
    cams = tuple(Camera(f"cam{i:04d}", rng.uniform(0, side, 2), rng.uniform(-math.pi, math.pi), math.radians(60.0),
                        5.0, 0.01) for i in range(n))
    boundary = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])
    base = paper_fig6_scene(np.random.default_rng(0))
    return Scene("inch", Room(boundary, None, "hall"), cams, (), base.target,
                 MovingOccluders(2.0, base.moving_occluders.priors), SelectionConfig(), "hall")


def naive_greedy(room: RoomModel, target: GaussianPrior, priors, diameter: float, k: int,
                 points: int = 512) -> tuple[tuple[int, ...], float]:
    """Fig. 5 as written: for every candidate, compute p_ij(x_l) for all pairs in S ∪ {i} on
    the full quadrature and MSE(S ∪ {i}) from scratch. Same models, no reuse."""
    occ = OccluderTables.from_priors(priors, diameter)
    rule = unit_rule(points, 0)
    pts, off, _ = place_rule(rule, target.mean, target.cov)
    w = rule.weights
    cams = room.cameras
    noise = cams.noise_variance(target.mean)
    chosen: list[int] = []
    best_mse = float(np.trace(target.cov))
    for _ in range(k):
        best = (math.inf, -1)
        for cand in range(room.n):
            if cand in chosen:
                continue
            s = np.array(chosen + [cand])
            vis = room.static_visibility(pts, s)
            q = stadium_probability(cams.position[s][:, None, :], pts[None], occ)
            cover = cover_probability(pts, occ)
            toward = cams.position[s][:, None, :] - pts[None]
            length = np.linalg.norm(toward, axis=-1)
            toward = toward / length[..., None]
            a = cams.a[s]
            proj = off @ a.T
            kz = np.zeros((len(s), len(s)))
            b = np.zeros((len(s), 2))
            rho = np.zeros(len(s))
            pii = vis * np.prod(1 - q, axis=-1)
            for i in range(len(s)):
                rho[i] = (w * pii[i] * proj[:, i]).sum()
                b[i] = np.einsum("l,la,lb,b->a", w * pii[i], off, off, a[i])
            for i in range(len(s)):
                for j in range(len(s)):
                    if i == j:
                        kz[i, i] = (w * pii[i] * proj[:, i] ** 2).sum() - rho[i] ** 2 + (w * pii[i]).sum() * noise[s[i]]
                        continue
                    geometry = lens_geometry(toward[i], toward[j], np.minimum(length[i], length[j]), diameter / 2)
                    rows = np.repeat(np.arange(len(pts)), occ.m)
                    lens = lens_probability(pts[rows], geometry.take(rows), occ,
                                            np.tile(np.arange(occ.m), len(pts))).reshape(len(pts), occ.m)
                    both = np.minimum(cover + lens, np.minimum(q[i], q[j]))
                    pij = vis[i] * vis[j] * np.prod(np.maximum(1 - q[i] - q[j] + both, 0), axis=-1)
                    kz[i, j] = (w * pij * proj[:, i] * proj[:, j]).sum() - rho[i] * rho[j]
            mse = float(np.trace(target.cov - b.T @ solve_psd(kz, b)))
            if mse < best[0]:
                best = (mse, cand)
        chosen.append(best[1])
        best_mse = best[0]
    return tuple(chosen), best_mse


# Run in a child process with a tree on its path (the working tree or a baseline's): only names
# that every tree since the N = 1000 cases were added has, so one driver measures both.
_N1000_DRIVER = """
import json, os, statistics, sys, time
import numpy as np
from clusterhead.blas import limit_blas_threads
limit_blas_threads()
from benchmarks.bench_selection import hall_room, pin_one_core, ring_room, tick_priors
from camnet.presets import paper_fig6_scene
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import prepare_metric
from clusterhead.core.selection import greedy, optimal
ticks, threads = int(sys.argv[1]), int(sys.argv[2])
if threads > 1:  # this tree's metric on `threads` CPUs (a tree without threads: none)
    os.sched_setaffinity(0, range(min(threads, os.cpu_count() or 1)))  # (the parent may be pinned to one)
    try:
        from clusterhead.core import parallel
    except ImportError:
        print(json.dumps(None))
        sys.exit(0)
    parallel.set_threads(threads)
else:
    pin_one_core()
scene = paper_fig6_scene(np.random.default_rng(1))
rng = np.random.default_rng(2)
priors = [tick_priors(scene, rng) for _ in range(ticks)]
d = scene.moving_occluders.diameter
shift = np.array([500.0, 500.0])
out = {}
for name, room, offset in (("circle", RoomModel(ring_room(1000)), None), ("hall", RoomModel(hall_room(1000)), shift)):
    cases = []
    for target, occ in priors:
        if offset is not None:
            target = type(target)(target.mean + offset, target.cov)
            occ = [type(o)(o.mean + offset, o.cov) for o in occ]
        cases.append((target, occ))
    greedy(prepare_metric(room, cases[0][0], cases[0][1], d), 9)  # warm the caches
    times, chosen, active = [], [], []
    for target, occ in cases:
        t0 = time.perf_counter()
        m = prepare_metric(room, target, occ, d)
        sel = greedy(m, 9)
        times.append(time.perf_counter() - t0)
        chosen.append([int(c) for c in sel.cameras])
        active.append(len(m.active))
    out[name] = {"median_ms": statistics.median(times) * 1e3, "chosen": chosen, "active": statistics.median(active)}
room = RoomModel(scene)
for name, method, cases in (("fig6 greedy", greedy, priors), ("fig6 optimal", optimal, priors[:8])):
    method(prepare_metric(room, cases[0][0], cases[0][1], d), 9)
    times, chosen = [], []
    for target, occ in cases:
        t0 = time.perf_counter()
        sel = method(prepare_metric(room, target, occ, d), 9)
        times.append(time.perf_counter() - t0)
        chosen.append([int(c) for c in sel.cameras])
    out[name] = {"median_ms": statistics.median(times) * 1e3, "chosen": chosen}
print(json.dumps(out))
"""

CASES = {"circle": "greedy k=9, N=1000 circle", "hall": "greedy k=9, N=1000 hall", "fig6 greedy": "greedy k=9, N=30",
         "fig6 optimal": "optimal k=9, N=30"}


def n1000_figures(tree: Path, ticks: int, threads: int = 1) -> dict | None:
    """Greedy k = 9 over 1000 cameras (circle and hall), and greedy and optimal k = 9 over the 30
    cameras of the paper's room, timed in a child process on `tree` with the metric on `threads`
    threads and CPUs (one: pinned to one core): medians (ms) and subsets; None when the tree has
    no threads."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    run = subprocess.run([sys.executable, "-c", _N1000_DRIVER, str(ticks), str(threads)], cwd=tree, env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def export_tree(rev: str, into: Path) -> Path:
    """The files of git revision `rev` of this repository, under `into` (git archive: no checkout)."""
    root = Path(__file__).resolve().parent.parent
    archive = subprocess.run(["git", "-C", str(root), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def compare_n1000(rev: str, ticks: int, rounds: int) -> None:
    """Today's (rev) and the working tree's figures of n1000_figures, alternating, in one run; the
    working tree's also on two threads where this machine has two CPUs."""
    here = Path(__file__).resolve().parent.parent
    two = (os.cpu_count() or 1) >= 2
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as tmp:
        base = export_tree(rev, Path(tmp))
        n1000_figures(base, 1)  # compiles the baseline's kernels into its own cache
        new, old, par = [], [], []
        for _ in range(rounds):
            old.append(n1000_figures(base, ticks))
            new.append(n1000_figures(here, ticks))
            if two:
                par.append(n1000_figures(here, ticks, 2))
    for name, what in CASES.items():
        same = all(o[name]["chosen"] == n[name]["chosen"] for o, n in zip(old, new))
        o_ms = ", ".join(f"{o[name]['median_ms']:.1f}" for o in old)
        n_ms = ", ".join(f"{n[name]['median_ms']:.1f}" for n in new)
        count = len(old[0][name]["chosen"])
        line = (f"  {what:26s} median over {count} priors: {rev} {o_ms} ms; working tree {n_ms} ms; "
                f"same subsets: {'yes' if same else 'NO'}")
        if par and par[0] is not None:
            p_ms = ", ".join(f"{p[name]['median_ms']:.1f}" for p in par)
            p_same = all(o[name]["chosen"] == p[name]["chosen"] for o, p in zip(old, par))
            line += f"; 2 threads {p_ms} ms, same subsets: {'yes' if p_same else 'NO'}"
        print(line)


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv=None) -> int:
    limit_blas_threads()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=30, help="priors timed per figure")
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--baseline", metavar="REV", help="also time the N = 1000 cases on git revision REV, same run")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of --baseline (default 2)")
    args = ap.parse_args(argv)
    ticks = 8 if args.quick else args.ticks
    print(f"selection benchmark ({pin_one_core()}; BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')})")
    scene = paper_fig6_scene(np.random.default_rng(1))
    room = RoomModel(scene)
    rng = np.random.default_rng(2)
    priors = [tick_priors(scene, rng) for _ in range(ticks)]
    config = MetricConfig()
    d = scene.moving_occluders.diameter

    def run(method, k, p):
        m = prepare_metric(room, p[0], p[1], d, config)
        return greedy(m, k) if method == "greedy" else optimal(m, k)

    run("greedy", 9, priors[0])  # warm caches (quadrature rule)
    g = [timed(lambda p=p: run("greedy", 9, p), 1)[0] for p in priors]
    n_opt = 3 if args.quick else 8
    opt_results = []
    o = []
    for p in priors[:n_opt]:
        t0 = time.perf_counter()
        opt_results.append(run("optimal", 9, p))
        o.append(time.perf_counter() - t0)
    naive_runs = 1 if args.quick else 3
    naive = [timed(lambda p=p: naive_greedy(room, p[0], p[1], d, 9), 1)[0] for p in priors[:naive_runs]]
    naive_med = statistics.median(naive)

    big = ring_room(1000)
    big_room = RoomModel(big)
    g1000, coarse_ms, coarse_excess, circle_chosen = [], [], [], []
    coarse = MetricConfig(coarse_nodes=9, pair_nodes=5)  # the next lattices down (docs/math.md section 3)
    greedy(prepare_metric(big_room, priors[0][0], priors[0][1], d, coarse), 9)
    for p in priors:
        t0 = time.perf_counter()
        m = prepare_metric(big_room, p[0], p[1], d, config)
        best = greedy(m, 9)
        g1000.append(time.perf_counter() - t0)
        circle_chosen.append(list(best.cameras))
        t0 = time.perf_counter()
        other = greedy(prepare_metric(big_room, p[0], p[1], d, coarse), 9)
        coarse_ms.append(time.perf_counter() - t0)
        coarse_excess.append(m.mse(other.cameras) / best.mse - 1)  # its subset, judged by the default metric

    hall = hall_room(1000)
    hall_model = RoomModel(hall)
    shift = np.array([500.0, 500.0])  # the priors, moved to the middle of the hall
    g_hall, active, hall_chosen = [], [], []
    for p in priors:
        target = type(p[0])(p[0].mean + shift, p[0].cov)
        occ = [type(o)(o.mean + shift, o.cov) for o in p[1]]
        t0 = time.perf_counter()
        m = prepare_metric(hall_model, target, occ, d, config)
        hall_chosen.append(list(greedy(m, 9).cameras))
        g_hall.append(time.perf_counter() - t0)
        active.append(len(m.active))

    gm, om, bm = statistics.median(g), statistics.median(o), statistics.median(g1000)
    nodes = statistics.median(r.nodes for r in opt_results)
    print(f"paper-fig6 room: 30 cameras, 10 moving + 3 static occluders, quadrature {config.quadrature_points} "
          f"points, model {config.occlusion_model}; {ticks} priors")
    print(f"  greedy  k=9         median {gm * 1e3:8.2f} ms   (target <= 5 ms)     "
          f"ratio to naive Fig. 5: 1/{naive_med / gm:,.0f}")
    print(f"  optimal k=9         median {om * 1e3:8.2f} ms   (target <= 250 ms)   "
          f"ratio to naive Fig. 5: 1/{naive_med / om:,.1f}   "
          f"nodes {nodes:,.0f} of {comb(30, 9):,} subsets")
    print(f"  greedy  k=9 N=1000  median {bm * 1e3:8.2f} ms   (target <= 100 ms)   1000 cameras on the circle, "
          f"all facing the prior")
    print(f"  greedy  k=9 N=1000  median {statistics.median(coarse_ms) * 1e3:8.2f} ms   the same circle, 9 x 9 and "
          f"5 x 5 lattices: its subsets' MSE (default metric) {100 * statistics.mean(coarse_excess):+.3f}% on average, "
          f"{100 * max(coarse_excess):+.3f}% at most")
    print(f"  greedy  k=9 N=1000  median {statistics.median(g_hall) * 1e3:8.2f} ms   (target <= 100 ms)   1000 cameras "
          f"scattered over a 1000 x 1000 hall; {statistics.median(active):.0f} can see the prior, the rest pruned")
    if (os.cpu_count() or 1) >= 2:
        par = n1000_figures(Path(__file__).resolve().parent.parent, ticks, 2)
        for name, chosen in (("circle", circle_chosen), ("hall", hall_chosen)):
            same = "yes" if par[name]["chosen"] == chosen else "NO"
            print(f"  greedy  k=9 N=1000  median {par[name]['median_ms']:8.2f} ms   (target <= 100 ms)   the {name}, "
                  f"metric on 2 threads and 2 CPUs (CAMNET_SELECTION_THREADS=2); same subsets: {same}")
    print(f"  naive Fig. 5 greedy k=9 (N=30)  median {naive_med * 1e3:8.1f} ms over {len(naive)} priors")
    if args.baseline:
        compare_n1000(args.baseline, ticks, args.rounds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
