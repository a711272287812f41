"""The cluster head's commands: select and evaluate camera subsets, the paper's simulation study,
the live head, the replay of recorded sessions, the demo.

A dispatcher only: each command is a module of `clusterhead.commands` with `add_parser(subparsers)`
(its sub-parser, `set_defaults(func=run)`) and `run(args) -> int`; `COMMANDS` is the whole list."""

from __future__ import annotations

import argparse
import sys
from types import ModuleType

from camnet.cli import OneLineParser
from camnet.errors import run_cli
from clusterhead.blas import limit_blas_threads
from clusterhead.commands import demo, evaluate, keys, replay, router, run, select, simulate

COMMANDS: tuple[ModuleType, ...] = (select, evaluate, simulate, run, replay, demo, keys, router)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="clusterhead", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    """The `clusterhead` entry point: the BLAS limit of the head's entry points, then the command."""
    limit_blas_threads()
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
