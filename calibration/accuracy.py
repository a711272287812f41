"""How accurate is `calibrate pose` / `calibrate noise` for a given number of floor points?

Monte Carlo on synthetic measurements (calibration.synthetic): 4 of the paper's lab cameras
(inches, 640x480, barrel distortion, 3 deg tilt), target placements uniform over the room, two
noise levels. Prints a table and writes the plot used in docs/calibration.md:

    python -m calibration.accuracy --out docs/calibration-accuracy.png
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from tqdm import tqdm

from calibration.noise import camera_residuals, fit_noise
from calibration.plots import pyplot, save_png
from calibration.pose import fit_pose
from calibration.synthetic import TrueNoise, fig9_cameras, synthetic_measurements

REGIMES = {"modern (σo=1 in, ζ=1e-4)": TrueNoise(1.0, 1e-4), "paper (σo=1 in, ζ=0.0012)": TrueNoise(1.0, 0.0012)}
ROOM = (np.array([6.0, 6.0]), np.array([258.0, 222.0]))


def run(counts=(100, 300, 1000, 3000), seeds: int = 20, progress: bool = True) -> dict:
    """{regime: {n: dict of error arrays}} over seeds x cameras."""
    cams = fig9_cameras()
    out: dict = {}
    jobs = [(name, n, s) for name in REGIMES for n in counts for s in range(seeds)]
    for name, n, seed in tqdm(jobs, desc="monte carlo", file=sys.stderr, disable=None if progress else True):
        noise = REGIMES[name]
        rng = np.random.default_rng((seed, n))
        pts = rng.uniform(*ROOM, size=(n, 2))
        meas = synthetic_measurements(cams, {c.id: noise for c in cams}, pts, rng)
        cell = out.setdefault(name, {}).setdefault(n, {"theta": [], "sigma_o": [], "zeta": [], "seen": [],
                                                        "pooled_sigma_o": [], "pooled_zeta": []})
        rs, ds, gs = [], [], []
        for cam in cams:
            m = meas[cam.id].visible()
            fit = fit_pose(cam.id, m.points, m.columns, cam.intrinsics, cam.position, None, cam.tilt)
            cell["theta"].append(abs(math.degrees(fit.theta - cam.theta)))
            cr = camera_residuals(cam.id, m.points, m.columns, m.groups, cam, cam.intrinsics)
            nf = fit_noise(cam.id, cr.residuals, cr.distances, cr.groups, bootstrap=0)
            cell["sigma_o"].append(abs(nf.sigma_o / noise.sigma_o - 1))
            cell["zeta"].append(abs(nf.zeta / noise.zeta - 1))
            cell["seen"].append(nf.n_points)
            rs.append(cr.residuals)
            ds.append(cr.distances)
            gs.append(np.char.add(cam.id, cr.groups.astype(str)))
        pooled = fit_noise("pooled", np.concatenate(rs), np.concatenate(ds), np.concatenate(gs), bootstrap=0)
        cell["pooled_sigma_o"].append(abs(pooled.sigma_o / noise.sigma_o - 1))
        cell["pooled_zeta"].append(abs(pooled.zeta / noise.zeta - 1))
    return out


def table(results: dict) -> str:
    lines = ["| noise | placements | seen per camera | θ error 95 % (deg) | σo error 95 % | ζ error 95 % "
             "| pooled σo 95 % | pooled ζ 95 % |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, by_n in results.items():
        for n, c in by_n.items():
            p = {k: np.percentile(v, 95) for k, v in c.items()}
            lines.append(f"| {name} | {n} | {np.median(c['seen']):.0f} | {p['theta']:.2f} | {p['sigma_o']:.0%} | "
                         f"{p['zeta']:.0%} | {p['pooled_sigma_o']:.0%} | {p['pooled_zeta']:.0%} |")
    return "\n".join(lines)


def plot(results: dict, path) -> None:
    fig, axes = pyplot().subplots(1, 3, figsize=(12, 3.4))
    for name, by_n in results.items():
        seen = [np.median(c["seen"]) for c in by_n.values()]
        for ax, key, scale in zip(axes, ("theta", "sigma_o", "zeta"), (1.0, 100.0, 100.0)):
            ax.plot(seen, [np.percentile(c[key], 95) * scale for c in by_n.values()], "o-", label=name)
    for ax, title, unit, limit in zip(axes, ("θ", "σo (per camera)", "ζ (per camera)"), ("deg", "%", "%"),
                                      (0.2, 20, 20)):
        ax.axhline(limit, color="k", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("placements seen by the camera")
        ax.set_ylabel(f"95th percentile error ({unit})")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m calibration.accuracy", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--out", help="write the PNG here")
    args = p.parse_args(argv)
    res = run(seeds=args.seeds)
    print(table(res))
    if args.out:
        plot(res, args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
