"""``labnode record``: record one or several cameras into a session folder (docs/recordings.md).

    labnode record --camera cam01 --source v4l2:serial=XXXX [--camera ID --source URI ...] --out DIR
                   [--frames N | --seconds S] [--scene SCENE.toml] [--kind tracking|placements|calibration]
    labnode record ... --points POINTS.csv [--frames-per-point N] [--background-frames N]

With --points (x,y per line, scene units) it records step by step for calibration: it asks for an
empty room, then for the target at each point in turn (Enter when placed), records the same number
of frames from every camera at each step and writes the ground truth (which frames show which point).

One reader thread per camera pulls frames from its source and appends them, with their capture
timestamps, through `recordings.session.SessionWriter`, which checkpoints about every second. Ctrl-C
(SIGINT) or SIGTERM stops after the current frame and closes the session normally; a source that
ends or is lost stops that camera; a full disk stops the recording. In every case the folder is a
valid session holding what was captured; even after SIGKILL it holds the last checkpoint.
"""

from __future__ import annotations

import errno
import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from camnet.errors import UserError

log = logging.getLogger(__name__)

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


def register(subparsers) -> None:
    """Add the `record` subcommand to labnode's CLI (dispatched by `args.func(args)`)."""
    p = subparsers.add_parser(
        "record", help="record cameras into a session folder",
        description="Record cameras (--camera ID --source URI, repeatable) into a session folder: one MJPEG "
                    "AVI and one timestamp file per camera plus session.toml. Interrupting (Ctrl-C) keeps "
                    "what was captured.")
    p.add_argument("--camera", action="append", default=[], metavar="ID", help="camera id (pairs with --source)")
    p.add_argument("--source", action="append", default=[], metavar="URI",
                   help="file:PATH, v4l2:/dev/videoN, v4l2:serial=XXXX or aravis:DEVICE-ID")
    p.add_argument("--out", required=True, metavar="DIR", help="new session folder")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--frames", type=int, metavar="N", help="stop after N frames per camera")
    stop.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--scene", metavar="SCENE.toml", help="scene file to store in the session")
    p.add_argument("--kind", default=None, choices=("tracking", "placements", "calibration"),
                   help="default: calibration with --points, else tracking")
    p.add_argument("--points", metavar="CSV", help="step mode: floor points (x,y per line, scene units) to place "
                                                   "the target at, one prompt each")
    p.add_argument("--frames-per-point", type=int, default=15, metavar="N", help="step mode: frames per point")
    p.add_argument("--background-frames", type=int, default=15, metavar="N",
                   help="step mode: empty-room frames first (0: none)")
    p.add_argument("--quality", type=int, default=90, help="JPEG quality of the MJPG videos (1-100, default 90)")
    p.add_argument("--sync-every", type=float, default=1.0, metavar="S",
                   help="checkpoint interval: at most this many seconds of frames are lost on a hard kill")
    p.add_argument("--no-pace", action="store_true", help="file: sources run as fast as possible")
    p.set_defaults(func=cmd_record)


@dataclass
class _Camera:
    camera_id: str
    uri: str
    source: object = None
    frames: int = 0
    status: str = "recording"  # -> "done" | "ended" | "lost: ..." | "stopped"
    thread: threading.Thread | None = None
    last_t: float = field(default=float("-inf"))


def _parse_pairs(args) -> list[_Camera]:
    if not args.camera:
        raise UserError("give at least one --camera ID --source URI pair", source="--camera")
    if len(args.camera) != len(args.source):
        raise UserError(f"{len(args.camera)} --camera but {len(args.source)} --source: give them in pairs",
                        source="--source")
    seen = set()
    for cid in args.camera:
        if cid in seen:
            raise UserError(f"camera {cid!r} given twice", source="--camera")
        seen.add(cid)
    return [_Camera(c, u) for c, u in zip(args.camera, args.source)]


def _open(cam: _Camera, no_pace: bool):
    from labnode.sources import SourceError, open_source, split_uri

    try:
        opts = {"pace": False} if no_pace and split_uri(cam.uri)[0] == "file" else {}
        return open_source(cam.uri, **opts)
    except (ValueError, SourceError) as exc:
        raise UserError(str(exc), source="--source", field=cam.camera_id) from None


def cmd_record(args) -> int:
    from recordings.session import SessionError, SessionWriter

    cams = _parse_pairs(args)
    if args.frames is not None and args.frames < 1:
        raise UserError(f"must be >= 1, got {args.frames}", source="--frames")
    if args.seconds is not None and not args.seconds > 0:
        raise UserError(f"must be > 0, got {args.seconds}", source="--seconds")
    if not 1 <= args.quality <= 100:
        raise UserError(f"must be in 1..100, got {args.quality}", source="--quality")
    if not args.sync_every > 0:
        raise UserError(f"must be > 0, got {args.sync_every}", source="--sync-every")
    points = None
    if args.points:
        from recordings.synth import read_points

        if args.frames is not None or args.seconds is not None:
            raise UserError("step mode records --frames-per-point at each point; drop --frames/--seconds",
                            source="--points")
        if args.frames_per_point < 1 or args.background_frames < 0:
            raise UserError("needs --frames-per-point >= 1 and --background-frames >= 0", source="--points")
        points = read_points(args.points, 2)
    kind = args.kind or ("calibration" if points is not None else "tracking")
    out = Path(args.out)
    if (out / "session.toml").exists():
        raise SessionError("already holds a session; choose another --out or delete it", source=str(out))
    if args.scene:
        from camnet.scene import load_scene

        scene = load_scene(args.scene)
        missing = [c.camera_id for c in cams if c.camera_id not in scene.camera_ids]
        if missing:
            raise UserError(f"camera {missing[0]!r} is not in the scene (has {', '.join(scene.camera_ids)})",
                            source=args.scene, field="cameras")

    # Open every source and read its first frame before creating anything, so a bad source
    # leaves no half-made folder; the session lists cameras in command-line order.
    from labnode.sources import SourceError

    t_origin = time.time()  # timestamps in the session count from here
    first = {}
    try:
        for cam in cams:
            cam.source = _open(cam, args.no_pace)
            try:
                frame = cam.source.read()
            except SourceError as exc:
                raise UserError(f"cannot read a first frame: {exc}", source="--source", field=cam.camera_id) from None
            if frame is None:
                raise UserError("the source gave no frame", source="--source", field=cam.camera_id)
            first[cam.camera_id] = frame
    except BaseException:
        for cam in cams:
            if cam.source is not None:
                cam.source.close()
        raise
    fps = next((float(c.source.fps) for c in cams if getattr(c.source, "fps", 0) > 0), 30.0)

    stop = threading.Event()
    at_prompt = threading.Event()
    reason: list[str] = []
    previous = {}

    def on_signal(signum, _frame):
        if not stop.is_set():
            reason.append("interrupted" if signum == signal.SIGINT else f"stopped by signal {signum}")
            stop.set()
        if at_prompt.is_set():
            raise KeyboardInterrupt  # the step-mode prompt blocks in readline: leave it

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    deadline = time.monotonic() + args.seconds if args.seconds else None
    writer = None
    step = None
    try:
        writer = SessionWriter(out, fps=fps, kind=kind, scene=args.scene, quality=args.quality,
                               sync_every_frames=None, sync_every_seconds=args.sync_every, time_origin=t_origin,
                               meta={"recorded_by": "labnode record",
                                     "sources": " ".join(f"{c.camera_id}={c.uri}" for c in cams)})
        for cam in cams:
            h, w = first[cam.camera_id].image.shape[:2]
            writer.add_camera(cam.camera_id, w, h)

        step = _Steps(cams) if points is not None else None

        def run(cam: _Camera) -> None:
            pending = first.pop(cam.camera_id)
            try:
                while not stop.is_set():
                    if args.frames is not None and cam.frames >= args.frames:
                        cam.status = "done"
                        return
                    if deadline is not None and time.monotonic() >= deadline:
                        cam.status = "done"
                        return
                    try:
                        frame, pending = (pending, None) if pending is not None else (cam.source.read(), None)
                    except SourceError as exc:
                        cam.status = f"lost: {exc}"
                        log.warning("%s: source lost: %s", cam.camera_id, exc)
                        return
                    if frame is None:
                        cam.status = "ended"
                        return
                    if stop.is_set():
                        break
                    if step is not None and not step.take(cam.camera_id):
                        continue  # between steps: keep the stream fresh, store nothing
                    t = max(frame.timestamp - t_origin, cam.last_t + 1e-6)  # strictly increasing
                    writer.write(cam.camera_id, frame.image, t)
                    if step is not None:
                        step.written(cam.camera_id)
                    cam.last_t = t
                    cam.frames += 1
                cam.status = "stopped"
            except OSError as exc:
                if exc.errno in DISK_FULL_ERRNOS or exc.errno is None:
                    if not stop.is_set():
                        reason.append(f"disk full ({exc.strerror or exc})")
                        stop.set()
                    cam.status = "disk full"
                else:
                    cam.status = f"write failed: {exc}"
                    reason.append(f"write failed ({exc})")
                    stop.set()
            except Exception as exc:  # noqa: BLE001 - one camera's failure must not lose the others' frames
                cam.status = f"failed: {exc!r}"
                log.exception("%s: recording failed", cam.camera_id)

        for cam in cams:
            cam.thread = threading.Thread(target=run, args=(cam,), name=f"record-{cam.camera_id}", daemon=True)
            cam.thread.start()
        if step is not None:
            try:
                _run_steps(step, points, args, writer, stop, reason, cams, at_prompt)
            except KeyboardInterrupt:
                pass
            stop.set()
        while any(c.thread.is_alive() for c in cams):
            for c in cams:
                c.thread.join(timeout=0.1)
            writer.sync_if_due()
    finally:
        for cam in cams:
            if cam.thread is not None and cam.thread.is_alive():
                stop.set()
                cam.thread.join(timeout=5.0)
        for cam in cams:
            try:
                cam.source.close()
            except Exception:  # noqa: BLE001
                pass
        if writer is not None and points is not None and step is not None:
            _finish_steps(step, points, writer)
        if writer is not None:
            end = reason[0] if reason else _end_reason(cams, args)
            try:
                writer.close(end)
            except OSError as exc:
                print(f"warning: could not finish the session ({exc.strerror}); it keeps the last checkpoint",
                      file=sys.stderr)
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    counts = ", ".join(f"{c.camera_id} {c.frames}" for c in cams)
    end = reason[0] if reason else _end_reason(cams, args)
    print(f"recorded {out}: {counts} frames ({end})", file=sys.stderr)
    if reason and reason[0] == "interrupted":
        return 130
    return 1 if any(c.status.startswith(("lost", "failed", "write failed", "disk full")) for c in cams) else 0


class _Steps:
    """Step mode: every camera stores exactly `n` frames per step, then waits for the next."""

    def __init__(self, cams: list[_Camera]):
        self.remaining = {c.camera_id: 0 for c in cams}
        self.writing = {c.camera_id: 0 for c in cams}  # frames taken but not yet written
        self.cond = threading.Condition()
        self.frame_placement: list[int] = []  # per stored frame index, complete steps only
        self.current = -1  # placement index of the step being recorded

    def arm(self, placement: int, n: int) -> None:
        with self.cond:
            self.current = placement
            for k in self.remaining:
                self.remaining[k] = n

    def take(self, camera_id: str) -> bool:
        with self.cond:
            if self.remaining[camera_id] <= 0:
                return False
            self.remaining[camera_id] -= 1
            self.writing[camera_id] += 1
            return True

    def written(self, camera_id: str) -> None:
        with self.cond:
            self.writing[camera_id] -= 1
            self.cond.notify_all()

    def wait_done(self, stop: threading.Event, cams: list[_Camera]) -> bool:
        with self.cond:
            while any(self.remaining.values()) or any(self.writing.values()):
                if stop.is_set() or any(not c.thread.is_alive() for c in cams):
                    return False
                self.cond.wait(timeout=0.1)
            return True


def _run_steps(step: _Steps, points, args, writer, stop: threading.Event, reason: list[str],
               cams: list[_Camera], at_prompt: threading.Event) -> None:
    from recordings.session import GroundTruth

    plan = ([(-1, "clear the view of every camera (no target)")] if args.background_frames else [])
    plan += [(i, f"place the target at point {i + 1}/{len(points)} ({points[i][0]:g}, {points[i][1]:g})")
             for i in range(len(points))]
    for placement, what in plan:
        n = args.background_frames if placement < 0 else args.frames_per_point
        print(f"{what}, then press Enter (s: skip, q: stop) ", end="", file=sys.stderr, flush=True)
        at_prompt.set()
        try:
            if stop.is_set():
                return
            line = sys.stdin.readline()
        finally:
            at_prompt.clear()
        if stop.is_set():
            return
        if not line or line.strip().lower() == "q":
            reason.append("stopped at the prompt" if line else "input ended")
            return
        if line.strip().lower() == "s":
            continue
        step.arm(placement, n)
        if not step.wait_done(stop, cams):
            return
        step.frame_placement += [placement] * n
        writer.set_ground_truth(GroundTruth.from_placements(points, step.frame_placement))
        writer.sync()  # a step boundary: every camera has the same frames
        print(f"  recorded {n} frames", file=sys.stderr)
    reason.append(f"all {len(points)} points")


def _finish_steps(step: _Steps, points, writer) -> None:
    """Label the frames of an interrupted step (the target was at its point) and line cameras up."""
    from recordings.session import GroundTruth

    n = writer.trim_to_common()
    fp = step.frame_placement[:n] + [step.current] * max(0, n - len(step.frame_placement))
    writer.set_ground_truth(GroundTruth.from_placements(points, fp))


def _end_reason(cams: list[_Camera], args) -> str:
    bad = [f"{c.camera_id} {c.status}" for c in cams if c.status not in ("done", "stopped")]
    if bad:
        return "; ".join(bad)
    if args.frames is not None:
        return f"{args.frames} frames"
    if args.seconds is not None:
        return f"{args.seconds:g} s"
    return "done"
