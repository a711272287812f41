"""The cluster head's commands: select and evaluate camera subsets, the paper's simulation study,
the live head, the replay of recorded sessions, the demo.

A dispatcher only: each command is a module of `clusterhead.commands` with `add_parser(subparsers)`
(its sub-parser, `set_defaults(func=run)`) and `run(args) -> int`; `COMMANDS` is the whole list,
and only the module of the command given is imported (`camnet.cli.command_modules`)."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from camnet.cli import OneLineParser, command_modules
from camnet.errors import run_cli
from clusterhead.blas import limit_blas_threads

COMMANDS: dict[str, str] = {name: f"clusterhead.commands.{name}" for name in
                            ("select", "evaluate", "simulate", "run", "replay", "demo", "keys", "router", "score",
                             "track", "place")}
"""Command name -> its module, in the order `clusterhead --help` lists them."""


def build_parser(argv: Sequence[str] | None = ()) -> argparse.ArgumentParser:
    """The parser of the command `argv` names (every command's when it names none: `build_parser()`)."""
    parser = OneLineParser(prog="clusterhead", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in command_modules(COMMANDS, argv):
        command.add_parser(sub)
    return parser


def _main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    """The `clusterhead` entry point: the BLAS limit of the head's entry points, then the command."""
    limit_blas_threads()
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
