"""``python -m recordings.session DIR [DIR ...]``: validate session folders and describe them (exit
code 2 and one line on the first bad one)."""

from __future__ import annotations

import argparse

import numpy as np

from recordings.session import Session, load_session


def describe(session: Session) -> str:
    """A few human lines about a session."""
    lines = [f"{session.path}: {session.kind} session, format {session.format_version}, {session.status}"
             + (f" ({session.end_reason})" if session.end_reason else "") + f", {session.fps:g} fps"]
    if session.scene is not None:
        lines.append(f"  scene: {session.scene.source} ({len(session.scene.cameras)} cameras, {session.scene.units})")
    for c in session.cameras:
        span = f"{c.timestamps[-1] - c.timestamps[0]:.2f} s" if c.n_frames > 1 else "-"
        lines.append(f"  {c.camera_id}: {c.n_frames} frames {c.width}x{c.height}, {span}, {c.video.name}"
                     + (f", background {c.background.name}" if c.background else ""))
    gt = session.ground_truth
    if gt is not None:
        lines.append(f"  ground truth: {gt.n_frames} frames, {len(gt.placements)} placements, "
                     f"{int(np.isfinite(gt.positions).all(1).sum())} frames with the target"
                     + (f", {len(gt.people)} people" if gt.people else "")
                     + (f", noise sigma_o={gt.noise_sigma_o:g} zeta={gt.noise_zeta:g}" if gt.noise_sigma_o is not None
                        else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m recordings.session",
                                description="Validate session folders and describe them (exit 2 on the first bad one).")
    p.add_argument("sessions", nargs="+", metavar="DIR")
    args = p.parse_args(argv)
    for path in args.sessions:
        print(describe(load_session(path)))
    return 0
