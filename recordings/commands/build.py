"""``python -m recordings.build demo | calib-demo | all [--check] [--out DIR]``: regenerate the bundled
sessions bit for bit, or (``--check``) render them into a temporary folder and compare every byte."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Sequence

from camnet.cli import OneLineParser
from camnet.errors import UserError
from recordings.build import NAMES, RECORDINGS, build, compare_folders, folder_bytes, recipe, render

DESCRIPTION = "Recipes of the bundled sessions; regenerates them bit-for-bit."


def _check(name: str, out: str | None) -> bool:
    """Render `name` afresh and compare it with the bundled folder; prints one line; True if identical."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / name
        render(recipe(name), fresh)
        bundled = Path(out) if out else RECORDINGS / name
        diff = compare_folders(fresh, bundled) if bundled.is_dir() else ["(no bundled folder)"]
    dt = time.perf_counter() - t0
    if diff:
        print(f"{name}: DIFFERS from {bundled} in {', '.join(diff)} ({dt:.1f} s)")
        return False
    print(f"{name}: identical to {bundled} ({dt:.1f} s)")
    return True


def main(argv: Sequence[str] | None = None) -> int:
    p = OneLineParser(prog="python -m recordings.build", description=DESCRIPTION)
    p.add_argument("name", choices=[*NAMES, "all"])
    p.add_argument("--out", help="write here instead of recordings/NAME (one session only)")
    p.add_argument("--check", action="store_true", help="regenerate into a temporary folder and compare bytes")
    args = p.parse_args(argv)
    names = NAMES if args.name == "all" else (args.name,)
    if args.out and len(names) > 1:
        raise UserError("give one session name with --out", source="--out")
    status = 0
    for name in names:
        if args.check:
            status = status if _check(name, args.out) else 1
        else:
            t0 = time.perf_counter()
            s = build(name, Path(args.out) if args.out else None)
            dt = time.perf_counter() - t0
            print(f"{name}: {s.path} ({len(s.cameras)} cameras x {s.n_frames} frames, "
                  f"{folder_bytes(s.path) / 1e6:.2f} MB) in {dt:.1f} s")
    return status
