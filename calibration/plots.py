"""PNG plots of the calibration fits (matplotlib, Agg), written atomically."""

from __future__ import annotations

import io
import math

import numpy as np

from calibration.noise import NoiseFit
from calibration.pose import PoseFit
from camnet.files import atomic_write_bytes


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib  # 0.3 s: only a command asked for a plot loads it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    return plt


def save_png(fig, path) -> None:
    """Write the figure as a PNG, atomically, and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    pyplot().close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _grid(n: int):
    plt = pyplot()
    cols = min(4, max(n, 1))
    rows = math.ceil(max(n, 1) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    return fig, axes.ravel()


def plot_noise(fits: list[NoiseFit], data: dict[str, tuple[np.ndarray, np.ndarray]], path, units: str,
               clip: float = 5.0) -> None:
    """PNG of residual^2 against d^2 per camera: the fitted line, the pooled one, binned means,
    and the residuals the fit dropped as gross errors (beyond `clip` sigma_v) as red crosses."""
    cams = [f for f in fits if f.label in data]
    fig, axes = _grid(len(cams))
    pooled = next((f for f in fits if f.label == "pooled"), None)
    for ax, f in zip(axes, cams):
        r, d = data[f.label]
        d2, r2 = d ** 2, r ** 2
        var = f.sigma_o ** 2 + f.zeta * d2
        gross = r2 > clip ** 2 * var if clip and clip > 0 else np.zeros(len(r), bool)
        ax.scatter(d2[~gross], r2[~gross], s=5, alpha=0.35, color="tab:gray", label="residual²")
        kd2, kr2 = d2[~gross], r2[~gross]
        edges = np.quantile(kd2, np.linspace(0, 1, 9))
        which = np.clip(np.searchsorted(edges, kd2, side="right") - 1, 0, 7)
        mids = [kd2[which == k].mean() for k in range(8) if np.any(which == k)]
        means = [kr2[which == k].mean() for k in range(8) if np.any(which == k)]
        ax.plot(mids, means, "o", color="tab:blue", label="binned mean")
        x = np.linspace(0, d2.max() * 1.05, 50)
        ax.plot(x, f.sigma_o ** 2 + f.zeta * x, color="tab:red", label=f"σo={f.sigma_o:.3g}, ζ={f.zeta:.3g}")
        if pooled is not None:
            ax.plot(x, pooled.sigma_o ** 2 + pooled.zeta * x, "--", color="tab:green", label="pooled")
        top = max(float(np.percentile(kr2, 98)), max(means) * 1.5, 1e-12)
        if gross.any():
            ax.scatter(d2[gross], np.minimum(r2[gross], top * 0.98), s=14, marker="x", color="tab:red",
                       label=f"dropped ({int(gross.sum())})")
        ax.set_title(f"{f.label} ({f.n_points} points)", fontsize=9)
        ax.set_xlabel(f"d² ({units}²)")
        ax.set_ylabel(f"residual² ({units}²)")
        ax.set_ylim(0, top)
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)


def plot_pose(fits: list[PoseFit], predicted: dict[str, np.ndarray], path) -> None:
    """PNG of each camera's bearing residuals against the bearing, outliers marked."""
    fig, axes = _grid(len(fits))
    for ax, f in zip(axes, fits):
        b = np.degrees(predicted[f.camera_id])
        r = np.degrees(f.residuals)
        ok = ~f.outliers & ~f.edge
        ax.scatter(b[ok], r[ok], s=5, alpha=0.5, label="residual")
        near_edge = f.edge & ~f.outliers
        if near_edge.any():
            ax.scatter(b[near_edge], r[near_edge], s=10, marker="^", color="tab:gray", label="near the edge (unused)")
        if f.outliers.any():
            ax.scatter(b[f.outliers], r[f.outliers], s=12, marker="x", color="tab:red", label="outlier")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_title(f"{f.camera_id}: θ={math.degrees(f.theta):.2f}°, rms {f.rms_deg:.3f}°", fontsize=9)
        ax.set_xlabel("bearing (deg, + = image left)")
        ax.set_ylabel("measured − predicted (deg)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)
