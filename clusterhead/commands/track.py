"""`clusterhead track DATASET`: every person of a dataset tracked from the runs its boxes give,
scored with py-motmetrics (clusterhead.offline.track)."""

from __future__ import annotations

import argparse
import json

from camnet.errors import UserError
from camnet.scene import load_scene
from clusterhead.commands.flags import add_rerun_arguments, checked_exposure, rerun_sink
from clusterhead.core.crowd_selection import CROWD_SELECTORS
from clusterhead.offline.track import OBJECTIVES, RUN_KINDS, run_tracking, write_tracks


def _cameras(text: str) -> int | None:
    if text == "all":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 'all' or a number of cameras, got {text!r}") from None


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("track", help="track every person of a dataset from runs, scored")
    p.add_argument("dataset", help="a dataset folder (docs/recordings.md, Datasets)")
    p.add_argument("--scene", help="the scene (default: the dataset's own)")
    p.add_argument("--cameras", type=_cameras, default=None, metavar="all|K",
                   help="every camera reports (all, the default) or only the K the selector chooses per frame")
    p.add_argument("--selector", choices=CROWD_SELECTORS, default="greedy",
                   help="how the K cameras are chosen from the tracks' predictions (default greedy)")
    p.add_argument("--objective", choices=OBJECTIVES, default="found",
                   help="what greedy and optimal choose by: the expected number of people found (default) "
                        "or the summed occlusion-aware MSE")
    p.add_argument("--runs", choices=RUN_KINDS, default="boxes",
                   help="the runs a perfect mask gives, with each run's feet row (boxes) or without")
    p.add_argument("--out", required=True, metavar="TRACKS.jsonl", help="one line per frame: its tracks")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object: the scores")
    add_rerun_arguments(p)  # the tracks, their trails and errors, frame by frame (clusterhead.views.trackview)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from recordings.dataset import load_dataset  # the dataset reader: only this command needs it

    dataset = load_dataset(args.dataset, with_scene=args.scene is None)
    scene = load_scene(args.scene) if args.scene else dataset.scene
    if scene is None:
        raise UserError("the dataset names no scene: give --scene", source=str(args.dataset))
    if args.cameras is not None and args.cameras < 1:
        raise UserError(f"must be 'all' or at least 1, got {args.cameras}", source="--cameras")
    sink = rerun_sink(args)
    if sink is not None:
        checked_exposure(sink, "--rrd" if args.rrd is not None else "--rerun")
    view = _TrackViewOnce(scene, sink) if sink else None
    try:
        result = run_tracking(dataset, scene, args.cameras, args.selector, args.runs, args.objective,
                              on_frame=view.log_frame if view else None)
    finally:
        if view is not None:
            view.close()
    write_tracks(args.out, result.frames)
    s = result.summary
    if args.json:
        print(json.dumps(s))
    else:
        print(f"{s['frames']} frames, cameras {s['cameras']} ({s['selector']}): MODA {s['MODA']:.3f}, "
              f"MODP {s['MODP_cm']:.1f} cm, precision {s['precision']:.3f}, recall {s['recall']:.3f}, "
              f"IDF1 {s['IDF1']:.3f}, MOTA {s['MOTA']:.3f}; {s['ms_per_frame']:.1f} ms per frame; wrote {args.out}"
              + (f"; Rerun: {sink}" if sink else ""))
    return 0


class _TrackViewOnce:
    """The Rerun view (clusterhead.views.trackview), opened at the first frame: a run refused
    before it (bad flags, an empty dataset) leaves no recording behind."""

    def __init__(self, scene, sink: str):
        self.scene, self.sink, self.view = scene, sink, None

    def log_frame(self, frame) -> None:
        if self.view is None:
            from camnet.scene import METRES_PER_UNIT
            from clusterhead.offline.track import MATCH_M
            from clusterhead.views.trackview import TrackView  # imports rerun: only for --rerun

            self.view = TrackView(self.scene, self.sink, gate=MATCH_M / METRES_PER_UNIT[self.scene.units])
        self.view.log_frame(frame)

    def close(self) -> None:
        if self.view is not None:
            self.view.close()
