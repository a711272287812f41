"""``labnode record``: record one or several cameras into a session folder (docs/recordings.md).

    labnode record --camera cam01 --source v4l2:serial=XXXX [--camera ID --source URI ...] --out DIR
                   [--frames N | --seconds S] [--scene SCENE.toml] [--kind tracking|placements|calibration]
    labnode record ... --points POINTS.csv [--frames-per-point N] [--background-frames N]

The flags become a `labnode.record.RecordSettings`; the recording itself is `labnode.record.Recorder`.
Ctrl-C (SIGINT) or SIGTERM stops after the current frame and closes the session: "(interrupted)"
in the summary line and exit code 130, for either signal. Exit codes: 0 done, 1 a camera was lost or
the disk filled, 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from camnet.cli import on_stop_signals
from camnet.errors import UserError
from camnet.fields import check_number
from camnet.protocol import ProtocolError, validate_name
from labnode.record import Recorder, RecordSettings, SourceProblem, check_scene_cameras
from recordings.session import KINDS, SESSION_FILE, SessionError
from recordings.synth.plans import read_points

EPILOG = "Interrupting (Ctrl-C) keeps what was captured."


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The `record` subcommand (dispatched by `args.func(args)`)."""
    p = subparsers.add_parser(
        "record", help="record cameras into a session folder",
        description="Record cameras (--camera ID --source URI, repeatable) into a session folder: one MJPEG "
                    "AVI and one timestamp file per camera plus session.toml. " + EPILOG)
    p.add_argument("--camera", action="append", default=[], metavar="ID", help="camera id (pairs with --source)")
    p.add_argument("--source", action="append", default=[], metavar="URI",
                   help="file:PATH, v4l2:/dev/videoN, v4l2:serial=XXXX or aravis:DEVICE-ID")
    p.add_argument("--out", required=True, metavar="DIR", help="new session folder")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--frames", type=int, metavar="N", help="stop after N frames per camera")
    stop.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--scene", metavar="SCENE.toml", help="scene file to store in the session")
    p.add_argument("--kind", default=None, choices=KINDS, help="default: calibration with --points, else tracking")
    p.add_argument("--points", metavar="CSV", help="step mode: floor points (x,y per line, scene units) to place "
                                                   "the target at, one prompt each")
    p.add_argument("--frames-per-point", type=int, default=15, metavar="N", help="step mode: frames per point")
    p.add_argument("--background-frames", type=int, default=15, metavar="N",
                   help="step mode: empty-room frames first (0: none)")
    p.add_argument("--quality", type=int, default=90, help="JPEG quality of the MJPG videos (1-100, default 90)")
    p.add_argument("--sync-every", type=float, default=1.0, metavar="S",
                   help="checkpoint interval: at most this many seconds of frames are lost on a hard kill")
    p.add_argument("--no-pace", action="store_true", help="file: sources run as fast as possible")
    p.set_defaults(func=run)
    return p


def _camera_pairs(args) -> tuple[tuple[str, str], ...]:
    if not args.camera:
        raise UserError("give at least one --camera ID --source URI pair", source="--camera")
    if len(args.camera) != len(args.source):
        raise UserError(f"{len(args.camera)} --camera but {len(args.source)} --source: give them in pairs",
                        source="--source")
    seen = set()
    for cid in args.camera:
        try:
            validate_name(cid, "camera id")  # before anything is written (the session's own check, said as the flag)
        except ProtocolError as exc:
            raise UserError(str(exc), source="--camera") from None
        if cid in seen:
            raise UserError(f"camera {cid!r} given twice", source="--camera")
        seen.add(cid)
    return tuple(zip(args.camera, args.source))


def _check_limits(args) -> None:
    if args.frames is not None:
        check_number(args.frames, "--frames", integer=True, minimum=1)
    if args.seconds is not None:
        check_number(args.seconds, "--seconds", above=0, unit="s")
    check_number(args.quality, "--quality", integer=True, minimum=1, maximum=100)
    check_number(args.sync_every, "--sync-every", above=0, unit="s")


def _points(args):
    """Step mode's floor points (P, 2), or None without --points."""
    if not args.points:
        return None
    if args.frames is not None or args.seconds is not None:
        raise UserError("step mode records --frames-per-point at each point; drop --frames/--seconds",
                        source="--points")
    if args.frames_per_point < 1 or args.background_frames < 0:
        raise UserError("needs --frames-per-point >= 1 and --background-frames >= 0", source="--points")
    return read_points(args.points, 2)


def settings_from_args(args):
    """The flags as `RecordSettings`, or one line naming the bad flag."""
    cams = _camera_pairs(args)
    _check_limits(args)
    points = _points(args)
    out = Path(args.out)
    if (out / SESSION_FILE).exists():
        raise SessionError("already holds a session; choose another --out or delete it", source=str(out))
    if args.scene:
        check_scene_cameras(args.scene, [cid for cid, _ in cams])
    kind = args.kind or ("calibration" if points is not None else "tracking")
    return RecordSettings(out=out, cameras=cams, kind=kind,
                          frames=args.frames, seconds=args.seconds, scene=args.scene, quality=args.quality,
                          sync_every_s=args.sync_every, pace=not args.no_pace, points=points,
                          frames_per_point=args.frames_per_point, background_frames=args.background_frames)


def _prompt(text: str) -> str:
    print(text, end="", file=sys.stderr, flush=True)
    return sys.stdin.readline()


def _say(text: str) -> None:
    print(text, file=sys.stderr)


def run(args) -> int:
    """Record; exit code 0, 1 when a camera was lost or the disk filled, 130 when interrupted."""
    recorder = Recorder(settings_from_args(args), prompt=_prompt, say=_say)
    try:
        recorder.open()
    except SourceProblem as exc:
        raise UserError(exc.reason, source="--source", field=exc.camera_id) from None

    # SIGTERM (a service manager, kill) ends exactly like Ctrl-C: after the current frame
    with on_stop_signals(lambda _signum: recorder.interrupt("interrupted")):
        try:
            result = recorder.run()
        except SessionError as exc:  # the writer names a camera by its id: the user gave it as --camera
            if exc.field not in args.camera:
                raise
            raise UserError(exc.reason, source="--camera", field=exc.field) from None
    print(result.summary(), file=sys.stderr)
    if result.interrupted:
        return 130
    return 1 if result.failed else 0
