"""``labnode`` command line: the dispatcher. Each command is a module of labnode/commands/ (`run`,
`list-cameras`, `query`, `record`, `replay-measurements`) with `add_parser(subparsers)` and `run(args) -> int`;
only the module of the command given is imported (`camnet.cli.command_modules`)."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Sequence

from camnet.cli import OneLineParser, command_modules
from camnet.errors import run_cli
from labnode._version import __version__

COMMANDS: dict[str, str] = {"run": "labnode.commands.run", "list-cameras": "labnode.commands.list_cameras",
                            "query": "labnode.commands.query", "record": "labnode.commands.record",
                            "replay-measurements": "labnode.commands.replay_measurements"}
"""Command name -> its module, in the order `labnode --help` lists them."""


def build_parser(argv: Sequence[str] | None = ()) -> argparse.ArgumentParser:
    """The parser of the command `argv` names (every command's when it names none: `build_parser()`)."""
    parser = OneLineParser(prog="labnode", description="camnet lab node: cameras -> scan-line -> zenoh")
    parser.add_argument("--version", action="version", version=f"labnode {__version__}")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in command_modules(COMMANDS, argv):
        command.add_parser(sub)
    return parser


def _main(argv=None) -> int:
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return int(args.func(args) or 0)


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
