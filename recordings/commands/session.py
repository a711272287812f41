"""``python -m recordings.session [--repair [--dry-run]] DIR [DIR ...]``: validate session folders and
describe them, or first commit the frames a hard-stopped recording wrote after its last checkpoint
(`recordings.session.repair_session`). Exit codes: 0 all good, 2 and one line on the first bad
folder, 130 interrupted (Ctrl-C or SIGTERM)."""

from __future__ import annotations

import numpy as np

from camnet.cli import OneLineParser
from camnet.errors import UserError
from recordings.session import Session, load_session, repair_session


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
    if session.status == "recording":
        pending = repair_session(session.path, dry_run=True).recovered
        if pending:
            lines.append(f"  {pending} frames on disk after the last checkpoint: "
                         f"python -m recordings.session --repair {session.path}")
    if session.repair:
        lines.append(f"  repaired: {session.repair.get('recovered_frames', 0)} frames recovered after the last "
                     f"checkpoint (was {session.repair.get('previous_status', 'recording')})")
    gt = session.ground_truth
    if gt is not None:
        lines.append(f"  ground truth: {gt.n_frames} frames, {len(gt.placements)} placements, "
                     f"{int(np.isfinite(gt.positions).all(1).sum())} frames with the target"
                     + (f", {len(gt.people)} people" if gt.people else "")
                     + (f", noise sigma_o={gt.noise_sigma_o:g} zeta={gt.noise_zeta:g}" if gt.noise_sigma_o is not None
                        else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m recordings.session",
                      description="Validate session folders and describe them (exit 2 on the first bad one).")
    p.add_argument("sessions", nargs="+", metavar="DIR")
    p.add_argument("--repair", action="store_true",
                   help="commit the frames a killed recording wrote after its last checkpoint (status 'repaired')")
    p.add_argument("--dry-run", action="store_true", help="with --repair: say what would be recovered, write nothing")
    args = p.parse_args(argv)
    if args.dry_run and not args.repair:
        raise UserError("only with --repair", source="--dry-run")
    for path in args.sessions:
        if args.repair:
            load_session(path)  # the folder must be a valid session before anything is written
            print(repair_session(path, dry_run=args.dry_run).describe())
            if args.dry_run:
                continue
        print(describe(load_session(path)))
    return 0
