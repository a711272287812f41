"""`clusterhead demo` (and `python -m clusterhead.demo`, what `make demo` runs): the main job on
the bundled default.

With the bundled session `recordings/demo/` (the paper's experimental room, 16 cameras, the target
placed 100 times) it replays it through 16 real lab-node processes with the paper's virtual
occluders (`clusterhead replay`, default settings) and prints the Fig. 9 analogue: RMS error per
selection method and k, with the metric's prediction; it writes the JSON, a PNG plot and a Rerun
recording into --out. Without the session it prints the selection comparison on the paper's room
(`camnet.presets.paper_fig9_scene`): the predicted RMS of greedy / optimal / closest / uniform
for k = 2..7, averaged over random moving-occluder priors.

    python -m clusterhead.demo --out out
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from camnet.cli import OneLineParser, signals_interrupt
from camnet.errors import UserError, run_cli
from camnet.files import atomic_write_bytes, atomic_write_text
from clusterhead.blas import limit_blas_threads
from clusterhead.commands.replay import flag_errors, replay_options
from clusterhead.core.simulation import selection_comparison
from clusterhead.offline.replay import replay
from clusterhead.offline.reports import format_comparison, format_replay_report, rms_plot_png

DEMO_SESSION = Path(__file__).resolve().parents[2] / "recordings" / "demo"


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out", help="output folder (default out/)")
    p.add_argument("--session", default=str(DEMO_SESSION), help="session to replay (default: recordings/demo)")
    p.add_argument("--trials", type=int, default=100, help="replay trials (default 100, as the paper)")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (default 1: the recorded frame rate)")
    p.add_argument("--selection-only", action="store_true", help="only the selection comparison (no replay)")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("demo", help="make demo: replay the bundled session (or compare selections)",
                              description=__doc__.split("\n\n")[0])
    _add_arguments(p)
    p.set_defaults(func=run)
    return p


def _selection_only(out: Path) -> int:
    result = selection_comparison().as_json()
    print(format_comparison(result))
    atomic_write_text(out / "selection.json", json.dumps(result, indent=1) + "\n")
    atomic_write_bytes(out / "selection.png", rms_plot_png(result))
    print(f"\nwrote {out / 'selection.json'} and {out / 'selection.png'}")
    return 0


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot make the output folder {out}: {exc.strerror}", field="--out") from None
    session = Path(args.session)
    if args.selection_only or not (session / "session.toml").is_file():
        if not args.selection_only:
            print(f"no session at {session}: showing the selection comparison instead of a replay\n")
        return _selection_only(out)
    rrd = out / "replay.rrd"
    js = out / "replay.json"
    options = replay_options(trials=args.trials, speed=args.speed, rerun=f"save:{rrd}", json_path=str(js))
    print(f"replaying {session} through one lab-node process per camera ({args.trials} trials of virtual "
          "occluders); this takes about a minute...", flush=True)
    with flag_errors(), signals_interrupt():
        report = replay(session, options)
    print()
    print(format_replay_report(report))
    atomic_write_bytes(out / "replay.png", rms_plot_png(report.as_json()))
    print(f"wrote {js}, {out / 'replay.png'} and {rrd}")
    return 0


def _main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m clusterhead.demo", description=__doc__.split("\n\n")[0])
    _add_arguments(p)
    return run(p.parse_args(argv))


def main(argv: list[str] | None = None) -> int:
    """`python -m clusterhead.demo`: the BLAS limit of the head's entry points, then the command."""
    limit_blas_threads()
    return run_cli(_main, argv)
