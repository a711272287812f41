"""``python -m recordings.dataset DIR [DIR ...]``: validate dataset folders (recordings.dataset)
and describe them. Exit codes: 0 all good, 2 and one line on the first bad folder, 130 interrupted."""

from __future__ import annotations

import numpy as np

from camnet.cli import OneLineParser
from recordings.dataset import Dataset, load_dataset
from recordings.dataset.reader import describe as one_line


def describe(d: Dataset) -> str:
    """A few human lines about a dataset: its frames, people, and boxes per camera."""
    lines = [one_line(d)]
    if d.scene is not None:
        lines.append(f"  scene: {d.scene.source} ({len(d.scene.cameras)} cameras, {d.scene.units})")
    seen = d.seen
    for ci, cam in enumerate(d.cameras):
        lines.append(f"  {cam.camera_id}: {cam.width}x{cam.height}, {int(seen[:, ci].sum())} boxes")
    if d.n_rows:
        per_frame = np.bincount(d.row_frame, minlength=d.n_frames)
        lines.append(f"  people per frame: {per_frame.min()}-{per_frame.max()} (mean {per_frame.mean():.1f}); "
                     f"boxes per person-frame: mean {seen.sum(1).mean():.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m recordings.dataset",
                      description="Validate dataset folders and describe them (exit 2 on the first bad one).")
    p.add_argument("datasets", nargs="+", metavar="DIR")
    args = p.parse_args(argv)
    for path in args.datasets:
        print(describe(load_dataset(path)))
    return 0
