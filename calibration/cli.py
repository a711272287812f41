"""`calibrate`: camera intrinsics, room pose and noise model into the scene file.

    calibrate intrinsics --scene SCENE --camera ID (--images DIR | --video FILE) --board SPEC
    calibrate pose SESSION --scene SCENE [--refine position,focal]
    calibrate noise SESSION --scene SCENE [--pooled] [--plot PNG]
    calibrate noise DATASET [--scene SCENE] [--pooled]
    calibrate import FILE [FILE ...] --scene SCENE --floor SPEC [--world-units m] [--map NAME=ID,...]
    calibrate export --scene SCENE -o calibration.toml
    calibrate dataset wildtrack DIR -o OUT [--intrinsics zero|original] [--frames N]
    calibrate reference SESSION --scene SCENE [--cameras ID,...] [--out DIR]
    calibrate repose CAMERA SESSION [--scene SCENE] [--reference FILE]

Every command but export, dataset and reference updates the scene's camera entries in place (atomically, keeping the
user's comments and other keys) unless --dry-run, prints a summary table (or --json), and on bad
input prints one line and exits with 2, leaving the scene file untouched. See docs/calibration.md.
Each command is a module of `calibration.commands`; this is only the dispatcher.
"""

from __future__ import annotations

import argparse
import sys

from calibration.commands import dataset, export, import_calibration, intrinsics, noise, pose, reference, repose
from camnet.cli import OneLineParser, interrupt_on_signals
from camnet.errors import run_cli

COMMANDS = (intrinsics, pose, noise, import_calibration, export, dataset, reference, repose)
"""The command modules, in the order `calibrate --help` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The `calibrate` parser with every command of `calibration.commands` (each sets `func`)."""
    p = OneLineParser(prog="calibrate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Procedure and expected accuracy: docs/calibration.md")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


def main(argv=None) -> int:
    """The console script: run one command. Exit codes: 0 done, 2 a user's error (one line), 130
    interrupted (Ctrl-C or SIGTERM; the scene file is then untouched: it is written atomically)."""
    interrupt_on_signals()
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
