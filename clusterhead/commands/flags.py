"""The head's shared flags, spelled once: subset sizes, selection methods and the Rerun sink.

(The zenoh network flags every camnet command shares are in `camnet.flags`.)
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from camnet.errors import UserError
from camnet.fields import check_number
from camnet.scene import MIN_QUADRATURE_POINTS, OCCLUSION_MODELS, SELECTION_METHODS

RERUN_SINK_HELP = "Rerun output: save:FILE.rrd | serve[:PORT] | connect[:URL]"
DEFAULT_LAB = "lab"  # the lab's name when neither --lab nor a lab file gives one


def parse_ks(text: str, n_cameras: int | None = None, flag: str = "--k") -> tuple[int, ...]:
    """'3-9', '2,4,6', '5' or a mix ('2-4,7') -> sorted unique subset sizes, each >= 1 (and at most
    `n_cameras` when it is known)."""
    ks: set[int] = set()
    example = f"expected sizes like 3-9 or 2,4,6, got {text!r}"
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        try:
            if "-" in part:
                low_text, high_text = part.split("-", 1)
                low, high = int(low_text), int(high_text)
                if low > high:
                    raise UserError(f"empty range {part!r} (write LOW-HIGH)", field=flag)
                ks.update(range(low, high + 1))
            else:
                ks.add(int(part))
        except ValueError:
            raise UserError(example, field=flag) from None
    if not ks:
        raise UserError(example, field=flag)
    if min(ks) < 1:
        raise UserError(f"k must be >= 1, got {text!r}", field=flag)
    if n_cameras is not None and max(ks) > n_cameras:
        raise UserError(f"k = {max(ks)} is outside 1..{n_cameras} (the number of cameras)", field=flag)
    return tuple(sorted(ks))


def parse_methods(text: str, flag: str = "--methods") -> tuple[str, ...]:
    """'greedy,optimal' -> the selection methods in the order given, without repeats."""
    out: list[str] = []
    for method in (p.strip() for p in str(text).split(",")):
        if not method:
            continue
        if method not in SELECTION_METHODS:
            raise UserError(f"unknown method {method!r} (expected some of {', '.join(SELECTION_METHODS)})", field=flag)
        if method not in out:
            out.append(method)
    if not out:
        raise UserError(f"give at least one of {', '.join(SELECTION_METHODS)}", field=flag)
    return tuple(out)


def add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    """--rerun SINK, the one spelling of the Rerun output (--rrd FILE still works, deprecated).

    Rerun's own `script_add_args` flags are not used: its --connect would collide with zenoh's."""
    parser.add_argument("--rerun", default=None, metavar="SINK", help=RERUN_SINK_HELP)
    parser.add_argument("--rrd", default=None, metavar="FILE", help=argparse.SUPPRESS)


def rerun_sink(args: argparse.Namespace) -> str | None:
    """The sink the user asked for; `--rrd FILE` is read as `--rerun save:FILE`, with one warning."""
    rrd = getattr(args, "rrd", None)
    if rrd is None:
        return args.rerun
    if args.rerun is not None:
        raise UserError("give --rerun save:FILE.rrd only (--rrd is its deprecated spelling)", field="--rrd")
    print(f"warning: --rrd is deprecated; use --rerun save:{rrd}", file=sys.stderr)
    return f"save:{rrd}"


@dataclass(frozen=True)
class LabViewSettings:
    """`--lab-view SINK --lab NAME --floor-offset X,Y`: the lab-level view a head logs its room to."""

    sink: str  # a Rerun sink (RERUN_SINK_HELP), checked
    lab: str  # the lab's name: heads of one lab merge into one recording
    offset: tuple[float, float]  # where the room's scene origin sits on the floor plan (scene units)


def add_lab_view_arguments(parser: argparse.ArgumentParser) -> None:
    """--lab-view SINK, --lab NAME, --floor-offset X,Y (`clusterhead.views.labview`)."""
    parser.add_argument("--lab-view", default=None, metavar="SINK",
                        help="also log this room into the lab-level view (every room's estimates on one floor plan, "
                             "merged with the other heads' by --lab): " + RERUN_SINK_HELP.split(": ", 1)[1])
    parser.add_argument("--lab", default=None, metavar="NAME",
                        help="the lab's name: every head of one lab gives the same (default: the name in --keys "
                             f"DIR's lab.json, else in ./lab.json, else {DEFAULT_LAB})")
    parser.add_argument("--floor-offset", default="0,0", metavar="X,Y",
                        help="where this room's scene origin sits on the lab's floor plan, scene units (default 0,0)")


def checked_exposure(sink: str, flag: str, insecure: bool = False) -> None:
    """A Rerun sink checked before anything opens: well formed, and not sent beyond this machine
    in the clear unless `insecure` (then one warning); a refusal names `flag`."""
    from clusterhead.views.viz import SinkError, parse_sink, sink_exposure  # loads rerun: only when a sink is given

    try:
        warning = sink_exposure(parse_sink(sink), insecure)
    except SinkError as exc:
        raise UserError(exc.reason, field=flag) from None
    if warning:
        print(f"warning: {flag}: {warning}", file=sys.stderr)


def lab_view_settings(args: argparse.Namespace) -> LabViewSettings | None:
    """The lab view the flags ask for (None without --lab-view); a bad value names its flag."""
    if args.lab_view is None:
        if args.lab is not None or args.floor_offset != "0,0":
            raise UserError("only means something with --lab-view SINK", field="--lab" if args.lab is not None
                            else "--floor-offset")
        return None
    checked_exposure(args.lab_view, "--lab-view", getattr(args, "insecure", False))
    lab = args.lab if args.lab is not None else lab_name_from_file(getattr(args, "keys", None))
    if not lab.strip():
        raise UserError("give the lab's name (the same for every head of the lab)", field="--lab")
    return LabViewSettings(args.lab_view, lab, parse_offset(args.floor_offset))


def lab_name_from_file(keys: str | None) -> str:
    """The lab's name when --lab is not given: from the lab file (`lab.json`, `clusterhead keys init`
    writes it) of the keys folder, else of the working directory, said in one log line; else
    DEFAULT_LAB. A lab file that is there but unreadable is one line naming it, not a silent default."""
    from camnet.access import read_lab_rooms  # cryptography (70 ms), these two: only for a head with a lab view
    from camnet.keys import LAB_FILE

    for folder in ([Path(keys)] if keys else []) + [Path(".")]:
        path = folder / LAB_FILE
        if path.is_file():
            name = read_lab_rooms(folder).name
            logging.getLogger("clusterhead").info("lab view: lab %r, from %s (--lab NAME to give another)", name,
                                                  path if folder != Path(".") else f"./{LAB_FILE}")
            return name
    return DEFAULT_LAB


def parse_offset(text: str, flag: str = "--floor-offset") -> tuple[float, float]:
    """'X,Y' -> two finite numbers (scene units)."""
    parts = str(text).split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"expected X,Y (two numbers in scene units, e.g. 300,0), got {text!r}", field=flag) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UserError(f"must be finite, got {text!r}", field=flag)
    return x, y


def add_metric_arguments(parser: argparse.ArgumentParser) -> None:
    """--occlusion-model and --quadrature-points: the metric's settings, overriding the scene's [selection]."""
    parser.add_argument("--occlusion-model", choices=OCCLUSION_MODELS, default=None,
                        help="the metric's moving-occluder model (default: the scene's [selection], else exact)")
    parser.add_argument("--quadrature-points", type=int, default=None,
                        help="the metric's quadrature size (default: converged)")


def check_quadrature_points(points: int | None, flag: str = "--quadrature-points") -> int | None:
    """None (the default) or a quadrature size the metric accepts, else one line naming the flag."""
    return None if points is None else check_number(points, field=flag, integer=True, minimum=MIN_QUADRATURE_POINTS)
