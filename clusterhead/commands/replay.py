"""`clusterhead replay SESSION`: the paper's experiment (section 3.2, Fig. 9) on a recorded session,
through real lab-node processes, with virtual occluders; `clusterhead replay LOGS --scene SCENE`: a
live head over measurement logs (`clusterhead.commands.replay_logs`). The path says which.

The flags become `ReplayOptions` for `clusterhead.offline.replay`; a setting the replay cannot meet
(`ExperimentError`) is refused in one line naming the flag that set it. SIGTERM ends it like Ctrl-C
(its nodes stopped, its folder removed, "interrupted", exit code 130); a SIGKILL takes its nodes
with it (a parent-death signal) and the next replay removes the folder it left.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from contextlib import contextmanager
from typing import Any, Iterator

from camnet.cli import signals_interrupt
from camnet.errors import UserError
from camnet.keys import HEAD, KeysError, load_identity
from camnet.scene import SELECTION_METHODS
from clusterhead.commands.flags import add_rerun_arguments, checked_exposure, parse_ks, parse_methods, rerun_sink
from clusterhead.core.experiment import ExperimentError
from clusterhead.commands.replay_logs import run_logs, session_defaults
from clusterhead.offline.log_replay import input_kind
from clusterhead.offline.replay import ReplayOptions, replay
from clusterhead.offline.reports import format_replay_report

LOG_RATE = 15.0  # ticks/s of a head over measurement logs, as `clusterhead run`'s default
# ReplayOptions field (ExperimentError.setting) -> the flag that sets it
OPTION_FLAGS = {
    "ks": "--k", "methods": "--methods", "trials": "--trials", "static_occluders": "--static-occluders",
    "moving_occluders": "--moving-occluders", "seed": "--seed", "speed": "--speed", "show_k": "--show-k",
    "rerun": "--rerun", "json_path": "--json", "kill": "--kill-node", "external": "--external",
    "listen": "--listen", "start_timeout": "--start-timeout", "bayes_trials": "--bayes-trials", "keys": "--keys",
}


@contextmanager
def flag_errors(flags: dict[str, str] = OPTION_FLAGS) -> Iterator[None]:
    """Turn the replay's ExperimentError into a UserError naming the flag (one line, exit code 2)."""
    try:
        yield
    except ExperimentError as exc:
        raise UserError(str(exc), field=flags.get(exc.setting, exc.setting)) from None


def replay_options(**settings: Any) -> ReplayOptions:
    """ReplayOptions(**settings), a bad value refused as a UserError naming its flag."""
    with flag_errors():
        return ReplayOptions(**settings)


def parse_kill(text: str) -> tuple[str, int]:
    """'cam03@40' -> ('cam03', 40): kill that camera's node at that placement."""
    cam, sep, at = text.partition("@")
    if not sep or not at.isdigit():
        raise UserError(f"expected CAMERA@PLACEMENT, e.g. cam03@40, got {text!r}", field="--kill-node")
    return cam, int(at)


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("replay", help="replay a recorded session through real node processes (Fig. 9)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session", metavar="SESSION|LOGS",
                   help="session folder (recordings/<name>/), or measurement logs (a <camera>.jsonl of labnode run "
                        "--log-measurements, or a folder of them: a live head over them, with --scene)")
    p.add_argument("--k", default=None,
                   help="subset sizes: a range 2-7, a list 2,3,5 or a mix (default 2-7, those the session has "
                        "cameras for); measurement logs: the cameras asked per tick (default: the scene's)")
    p.add_argument("--scene", default=None, help="measurement logs: the scene file of the room they were logged in")
    p.add_argument("--rate", type=float, default=LOG_RATE,
                   help="measurement logs: the head's ticks per second, the logged frame rate (default 15)")
    p.add_argument("--methods", default=",".join(SELECTION_METHODS), help="comma-separated (default: all four)")
    p.add_argument("--trials", type=int, default=100, help="random moving-occluder priors (default 100, as the paper)")
    p.add_argument("--static-occluders", type=int, default=None,
                   help="virtual static occluders (default: the scene's that are not in the footage)")
    p.add_argument("--moving-occluders", type=int, default=10, help="virtual moving occluders (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0, help="play the videos this many times faster (default 1)")
    p.add_argument("--show-k", type=int, default=None, help="k shown in the Rerun recording (default 3)")
    add_rerun_arguments(p)
    p.add_argument("--json", dest="json_path", default=None, help="write the report here")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of the head (default: a free 127.0.0.1 port)")
    p.add_argument("--external", action="append", default=[], metavar="CAMERA",
                   help="do not start a node for this camera (its node runs elsewhere)")
    p.add_argument("--kill-node", action="append", default=[], metavar="CAM@PLACEMENT",
                   help="fault injection: SIGKILL this camera's node when the replay reaches that placement")
    p.add_argument("--start-timeout", type=float, default=60.0,
                   help="seconds to wait for the nodes (default 60; 0.1 to 3600)")
    p.add_argument("--keys", default=None, metavar="DIR",
                   help="the lab's keys folder (clusterhead keys init): the head and its nodes talk mutual TLS "
                        "on tls/127.0.0.1 with the lab's access control")
    p.add_argument("--bayes-trials", type=int, default=0, metavar="N",
                   help="also localize the first N trials with the Bayesian estimator (about 25 s per trial)")
    p.set_defaults(func=run, session_defaults=session_defaults(p))
    return p


def checked_sink(args: argparse.Namespace) -> str | None:
    """The Rerun sink of --rerun (or the deprecated --rrd), checked before the replay starts."""
    sink = rerun_sink(args)
    if sink is not None:
        checked_exposure(sink, "--rrd" if args.rrd is not None else "--rerun", getattr(args, "insecure", False))
    return sink


def options_from_args(args: argparse.Namespace) -> ReplayOptions:
    """The replay's options from its flags (UserError naming the flag when one is bad)."""
    ks = parse_ks(args.k, flag="--k") if args.k is not None else None  # None: the default, clamped to the session
    return replay_options(ks=ks, methods=parse_methods(args.methods), trials=args.trials,
                          static_occluders=args.static_occluders, moving_occluders=args.moving_occluders,
                          seed=args.seed, speed=args.speed, show_k=args.show_k, rerun=checked_sink(args),
                          json_path=args.json_path, kill=tuple(parse_kill(k) for k in args.kill_node),
                          external=tuple(args.external), listen=args.listen, start_timeout=args.start_timeout,
                          bayes_trials=args.bayes_trials, keys=_keys(args.keys))


def _keys(folder: str | None) -> Path | None:
    """The keys folder of --keys, with the head's identity in it (else one line naming the flag)."""
    if folder is None:
        return None
    try:
        load_identity(folder, HEAD)
    except KeysError as exc:
        raise UserError(exc.reason, source=exc.source, field="--keys") from None
    return Path(folder)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if input_kind(args.session) == "measurements":
        return run_logs(args, checked_sink(args))
    for flag, given in (("--scene", args.scene is not None), ("--rate", args.rate != LOG_RATE)):
        if given:
            raise UserError("only for measurement logs (a session has its scene and frame rate)", field=flag)
    options = options_from_args(args)
    with flag_errors(), signals_interrupt():  # SIGTERM and SIGINT: the nodes stopped, the folder removed
        report = replay(args.session, options)
    print(format_replay_report(report))
    return 0
