"""`clusterhead replay LOGS --scene SCENE`: the flags of a replay of measurement logs
(`clusterhead.offline.log_replay`), and its report. `clusterhead replay` sends a path here when
`input_kind` says it holds measurement logs; the session replay's own flags are refused in one line."""

from __future__ import annotations

import argparse
import json
import math

from camnet.cli import signals_interrupt
from camnet.errors import UserError
from camnet.files import atomic_write_text
from camnet.scene import load_scene
from clusterhead.commands.flags import parse_ks
from clusterhead.commands.run import RATE_RANGE, head_config, in_range
from clusterhead.offline.log_replay import log_paths, replay_logs

# dest -> flag of the options only a session replay has (the Fig. 9 experiment's)
SESSION_ONLY = {"methods": "--methods", "trials": "--trials", "static_occluders": "--static-occluders",
                "moving_occluders": "--moving-occluders", "seed": "--seed", "speed": "--speed", "show_k": "--show-k",
                "external": "--external", "kill_node": "--kill-node", "start_timeout": "--start-timeout",
                "keys": "--keys", "bayes_trials": "--bayes-trials"}


def session_defaults(p: argparse.ArgumentParser) -> dict:
    """The session-only options' defaults (to tell which were given)."""
    return {dest: p.get_default(dest) for dest in SESSION_ONLY}


def _checked(args: argparse.Namespace) -> None:
    if args.scene is None:
        raise UserError("measurement logs hold no scene: give --scene SCENE.toml (the room they were logged in)",
                        field="--scene")
    for dest, flag in SESSION_ONLY.items():
        if getattr(args, dest) != args.session_defaults[dest]:
            raise UserError("only for a session replay (a session folder), not for measurement logs", field=flag)


def run_logs(args: argparse.Namespace, sink: str | None) -> int:
    """Replay measurement logs to a live head; print one summary line (and --json)."""
    _checked(args)
    scene = load_scene(args.scene)
    rate = in_range(args.rate, "--rate", *RATE_RANGE, unit="ticks/s")
    ks = parse_ks(args.k, len(scene.cameras), flag="--k") if args.k is not None else (None,)
    if len(ks) != 1:
        raise UserError(f"a live head asks one number of cameras per tick, got {args.k!r}", field="--k")
    config = head_config(scene, ks[0], None, "bayes")
    paths = log_paths(args.session, scene)
    with signals_interrupt():
        result = replay_logs(paths, scene, config, rate=rate, rerun=sink, listen=args.listen)
    if args.json_path:
        atomic_write_text(args.json_path, json.dumps(result.as_dict(), indent=2) + "\n")
    s = result.summary
    print(f"{s.ticks} ticks over the measurement logs of {len(result.cameras)} cameras; capture->estimate latency "
          f"p50 {_ms(s.latency_ms.p50)}, p99 {_ms(s.latency_ms.p99)}; {s.link.timeouts} timeouts; "
          f"{s.failed_ticks} failed ticks")
    return 0


def _ms(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.1f} ms"
