"""The flags the `calibrate` commands share, spelled once, and the map from the library's inputs
to them: library code raises `calibration.errors.BadInput` naming its input ("board", "floor"),
and `naming_flags` turns it into the one-line error naming the flag the value came from."""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from calibration.errors import BadInput
from camnet.cli import number
from camnet.errors import UserError
from camnet.fields import check_number
from camnet.scene import METRES_PER_UNIT
from recordings.session.model import MAX_MARKER_M

MAX_BOOTSTRAP = 100_000
"""Bootstrap resamples (`calibrate noise --bootstrap`): 300 give 95 % intervals to about a percent."""
MAX_CLIP = 100.0
"""`--clip` in sigma_v: beyond 100 sigma nothing is clipped (0 also keeps all)."""
MAX_EVERY = 1_000_000
"""`--every`: a video frame stride."""

WORLD_UNITS = tuple(METRES_PER_UNIT)
"""Length units a calibration file's world may be in (the scene's own table)."""


def add_scene_arguments(parser: argparse.ArgumentParser, *, writes: bool = True, required: bool = True) -> None:
    """--scene, --json and (for the commands that write the scene) --dry-run."""
    if writes and not required:
        parser.add_argument("--scene", help="scene file (TOML) to update in place (default: the dataset's)")
    elif writes:
        parser.add_argument("--scene", required=True, help="scene file (TOML) to update in place")
    else:
        parser.add_argument("--scene", required=True, help="scene file (TOML) to read")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    if writes:
        parser.add_argument("--dry-run", action="store_true", help="compute and print, do not write the scene")


def add_cameras_argument(parser: argparse.ArgumentParser) -> None:
    """--cameras ID,ID: only these cameras."""
    parser.add_argument("--cameras", help="only these camera ids (comma separated)")


def add_session_arguments(parser: argparse.ArgumentParser, scene_required: bool = True) -> None:
    """The recorded calibration session and how to read it (pose and noise; noise also takes a dataset)."""
    parser.add_argument("session", help="recorded calibration session (folder)" if scene_required else
                        "recorded calibration session, or dataset (folder with dataset.toml)")
    add_scene_arguments(parser, required=scene_required)
    add_cameras_argument(parser)
    parser.add_argument("--plot", help="write a PNG of the residuals")
    parser.add_argument("--placements", metavar="CSV",
                        help="x,y,t_start,t_end per line: where the target stood and when (session seconds), for a "
                             "live recording without [ground_truth]")
    parser.add_argument("--marker-height", type=number(above=0, unit="scene units"), default=None,
                        help="the marker's centre above the floor (scene units; default: the session's)")
    parser.add_argument("--node-config", action="append", metavar="node.toml",
                        help="the lab nodes' config files: their scan-line settings per camera (repeatable; "
                             "default: the scan-line defaults)")


def add_world_units_argument(parser: argparse.ArgumentParser, default: str | None, help_text: str) -> None:
    """--world-units: the calibration file's length unit."""
    parser.add_argument("--world-units", default=default, choices=WORLD_UNITS, help=help_text)


def id_list(value: str | None) -> list[str] | None:
    """'a, b,c' -> ['a', 'b', 'c']; None or empty -> None."""
    if not value:
        return None
    return [v.strip() for v in value.split(",") if v.strip()]


def marker_height(value: float | None, session, scene=None) -> float | None:
    """--marker-height (scene units, > 0 and at most MAX_MARKER_M metres in the scene's units), else
    the session's ground truth's, else None."""
    if value is not None:
        check_number(value, "--marker-height", above=0)
        if scene is not None:
            check_number(value, "--marker-height", maximum=MAX_MARKER_M / METRES_PER_UNIT[scene.units],
                         unit=f"{scene.units}: {MAX_MARKER_M:g} m")
        return value
    return session.ground_truth.marker_height if session.ground_truth is not None else None


def units_scale(world_units: str, scene_units: str) -> float:
    """Scene length per world length for --world-units."""
    if world_units not in METRES_PER_UNIT:
        raise UserError(f"unknown unit {world_units!r} (one of {', '.join(METRES_PER_UNIT)})", source="--world-units")
    return METRES_PER_UNIT[world_units] / METRES_PER_UNIT[scene_units]


@contextmanager
def naming_flags(flags: Mapping[str, str]) -> Iterator[None]:
    """Inside: a `BadInput` whose input is in `flags` (input name -> flag) becomes the same
    one-line error naming that flag."""
    try:
        yield
    except BadInput as exc:
        if exc.parameter not in flags:
            raise
        raise UserError(exc.reason, source=flags[exc.parameter], field=exc.field) from None
