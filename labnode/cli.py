"""``labnode`` command line: the dispatcher. Each command is a module of labnode/commands/ (`run`,
`list-cameras`, `query`, `record`, `replay-measurements`) with `add_parser(subparsers)` and `run(args) -> int`."""

from __future__ import annotations

import argparse
import logging
import sys

from camnet.cli import OneLineParser
from camnet.errors import run_cli
from labnode._version import __version__
from labnode.commands import list_cameras, query, record, replay_measurements, run

COMMANDS = (run, list_cameras, query, record, replay_measurements)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="labnode", description="camnet lab node: cameras -> scan-line -> zenoh")
    parser.add_argument("--version", action="version", version=f"labnode {__version__}")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return int(args.func(args) or 0)


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
