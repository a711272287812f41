"""`clusterhead run`: run the cluster head live (discover nodes, select, query, localize, publish).

The flags become plain values for `clusterhead.live.loop.main`; a library's error is reported as the
flag that caused it, in one line (exit code 2). Exit codes (docs/clusterhead.md): 0 the run ended
(--duration, SIGTERM or SIGINT: the tick finishes, the summary is printed); 2 a bad flag, file,
key or network setting (one line); 3 the ticks kept failing (one line naming the last error).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading

from camnet import protocol as P
from camnet.errors import UserError
from camnet.fields import check_number
from camnet.files import atomic_write_text
from camnet.flags import NetworkSettings, add_network_arguments, network_settings, nonnegative_float
from camnet.keys import HEAD
from camnet.network import check_exposure, session_config
from camnet.scene import SELECTION_METHODS, Scene, check_k, load_scene
from clusterhead.core.tick import DEFAULT_QUERY_TIMEOUT, TICK_MODES
from clusterhead.live import loop as live
from clusterhead.commands.flags import (LabViewSettings, add_lab_view_arguments, add_rerun_arguments, checked_exposure,
                                       lab_view_settings, rerun_sink)
from clusterhead.core.fusion import LOCALIZERS
from clusterhead.core.planning import HeadConfig, HeadConfigError

HELP = "run the cluster head live: discover nodes, select, query, localize, publish"
HEAD_FAILED_EXIT_CODE = 3  # the ticks kept failing: a service manager should restart it (and a person look)
RATE_RANGE = (0.1, 1000.0)  # ticks/s
DEFAULT_K = 3  # cameras asked per tick when neither --k nor the scene says (all of a smaller scene)
TIMEOUT_MS_RANGE = (1.0, 10_000.0)  # ms
MAX_DURATION = 366 * 86400.0  # s
RERUN_PORT = "9876"  # Rerun's gRPC port when serve: names none
CONFIG_FLAGS = {"k": "--k", "method": "--method", "localizer": "--localizer"}  # HeadConfig field -> its flag


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The `run` sub-command and its flags."""
    p = subparsers.add_parser("run", help=HELP, description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", required=True, help="scene file (TOML)")
    p.add_argument("--k", type=int, default=None,
                   help="cameras to ask per tick (default: the scene's [selection] k, else 3, or all of a "
                        "smaller scene)")
    p.add_argument("--method", choices=SELECTION_METHODS, default=None,
                   help="selection method (default: the scene's, else greedy)")
    p.add_argument("--localizer", choices=LOCALIZERS, default="bayes", help="localizer (default bayes)")
    add_network_arguments(p, listen_example="tcp/0.0.0.0:7447")
    p.add_argument("--rate", type=float, default=15.0,
                   help="ticks per second: the nodes' frame rate (default 15; 0.1 to 1000)")
    p.add_argument("--tick", choices=TICK_MODES, default="frame",
                   help="frame: tick just after the asked nodes' frames are captured (default); timer: fixed rate")
    p.add_argument("--timeout-ms", type=float, default=DEFAULT_QUERY_TIMEOUT * 1e3,
                   help="query timeout per tick (default 30 ms; 1 to 10000)")
    add_rerun_arguments(p)
    add_lab_view_arguments(p)
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many seconds (> 0; default: until Ctrl-C or SIGTERM)")
    p.add_argument("--no-track", action="store_true", help="use the scene's target prior every tick (no tracker)")
    p.add_argument("--reuse-kl", type=float, default=0.05, metavar="NATS",
                   help="keep the last selection while the target prior stays within this KL divergence of "
                        "the one it was made for, up to 1 s (default 0.05; 0 selects every tick)")
    p.add_argument("--selection-thread", action="store_true",
                   help="select in a thread of its own, off the tick's path: each tick takes the newest selection, "
                        "made for the prior of a tick or two before (for a hundred cameras and more, with a core "
                        "to spare; docs/clusterhead.md)")
    p.add_argument("--people", choices=PEOPLE_MODES, default="auto",
                   help="track everyone in the room and select cameras for all of them (docs/math.md, 'One camera "
                        "budget'): auto (default) when the scene has a [people] section, on, or off")
    p.add_argument("--summary-json", default=None, help="write a run summary (latency, counters, node events) here")
    p.set_defaults(func=run)
    return p


PEOPLE_MODES = ("auto", "on", "off")


def people_enabled(scene: Scene, mode: str) -> bool:
    """`--people`: auto tracks everyone when the scene describes its people (`[people]`)."""
    return mode == "on" or (mode == "auto" and scene.people_given is not None)


def head_config(scene: Scene, k: int | None, method: str | None, localizer: str, **extra) -> HeadConfig:
    """The head's settings: the flags, else the scene's `[selection]`; a bad value names its flag."""
    sel = scene.selection
    if k is not None:  # a k the user gave, larger than the scene's cameras: said, as `select` says it
        check_k(scene, k, "--k")
    else:  # the scene's [selection] k (checked when it loaded), else 3, or all the cameras of a smaller scene
        k = sel.k or min(DEFAULT_K, len(scene.cameras))
    try:
        return HeadConfig(k=k, method=method or sel.method, localizer=localizer,
                          occlusion_model=sel.occlusion_model, quadrature_points=sel.quadrature_points, **extra)
    except HeadConfigError as exc:
        raise UserError(str(exc), field=CONFIG_FLAGS.get(exc.setting, f"--{exc.setting}")) from None


def _network(args: argparse.Namespace) -> NetworkSettings:
    """The network flags; at least one endpoint (the nodes have to reach the head somehow)."""
    net = network_settings(args)
    if not net.has_endpoint:
        raise UserError("no zenoh endpoint: give --listen (e.g. tcp/0.0.0.0:7447) for the nodes to connect to, "
                        "and/or --connect tcp/<node>:PORT", field="--listen")
    return net


def _zenoh_config(net: NetworkSettings, room: str | None = None):
    """The zenoh configuration of the network flags, as the lab's `head` identity with --keys;
    a malformed endpoint names the flags; an open link beyond loopback is refused (or, with
    --insecure, warned about once) before anything is opened."""
    warning = check_exposure(net)
    if warning:
        logging.getLogger("clusterhead").warning(warning)
    try:
        return session_config(net, HEAD, room=room)  # a lab of several rooms names each room's head
    except P.ProtocolError as exc:
        raise UserError(str(exc), field="--connect/--listen") from None


def in_range(value: float | None, flag: str, low: float, high: float, unit: str = "") -> float:
    """A finite number within [low, high] from a flag, or one line naming the flag and the bound."""
    return float(check_number(value, field=flag, minimum=low, maximum=high, unit=unit))


def _timing(args: argparse.Namespace) -> tuple[float, float, float | None]:
    """--rate (ticks/s), --timeout-ms and --duration (s), each finite and within its range."""
    rate = in_range(args.rate, "--rate", *RATE_RANGE, unit="ticks/s")
    timeout_ms = in_range(args.timeout_ms, "--timeout-ms", *TIMEOUT_MS_RANGE, unit="ms")
    duration = None
    if args.duration is not None:
        duration = in_range(args.duration, "--duration", 1e-3, MAX_DURATION, unit="s")
    if timeout_ms / 1e3 > 1.0 / rate:
        raise UserError(f"a query timeout of {timeout_ms:g} ms is longer than a tick at --rate {rate:g} "
                        f"({1e3 / rate:g} ms)", field="--timeout-ms")
    return rate, timeout_ms, duration


def _check_sink(sink: str | None, insecure: bool = False) -> None:
    if sink:
        checked_exposure(sink, "--rerun", insecure)


def _views(scene: Scene, sink: str | None, lab: LabViewSettings | None):
    """The views `live.main` logs to when the lab view is asked for (the room's own view too, given
    --rerun), or None (then `live.main` opens --rerun's sink itself). Opened before the session."""
    from clusterhead.views.labview import LabView, RoomPlacement  # these two load rerun: only for a head with a view
    from clusterhead.views.viz import FanOut, RoomViz, parse_sink

    if lab is None:
        return None
    own, shared = parse_sink(sink) if sink else None, parse_sink(lab.sink)
    if own is not None and own.kind == shared.kind:
        if own.kind == "serve" and (own.target or RERUN_PORT) == (shared.target or RERUN_PORT):
            raise UserError(f"serves on the same port as --rerun ({own.target or RERUN_PORT}): give it another, "
                            "e.g. serve:9877", field="--lab-view")
        if own.kind == "save" and own.target == shared.target:
            raise UserError("writes the same file as --rerun: give it another", field="--lab-view")
    views = [("room view", RoomViz(scene, own))] if own is not None else []
    views.append(("lab view", LabView(RoomPlacement(scene, lab.offset), shared, lab=lab.lab)))
    for what, view in views:
        if view.url:
            logging.getLogger("clusterhead").info("Rerun: serving the %s at %s (view with: rerun --connect %s)",
                                                  what, view.url, view.url)
    return FanOut(*(view for _, view in views))


def run(args: argparse.Namespace) -> int:
    """`clusterhead run`: the live head until Ctrl-C/SIGTERM or --duration; prints a one-line summary."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    scene = load_scene(args.scene)
    net = _network(args)
    reuse_kl = nonnegative_float(args.reuse_kl, "--reuse-kl")
    config = head_config(scene, args.k, args.method, args.localizer, track=not args.no_track, reuse_kl=reuse_kl)
    rate, timeout_ms, duration = _timing(args)
    sink = rerun_sink(args)
    _check_sink(sink, args.insecure)
    lab = lab_view_settings(args)
    conf = _zenoh_config(net, scene.room.name)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):  # finish the tick, close zenoh and Rerun, print the summary
        signal.signal(sig, lambda *_: stop.set())
    viz = _views(scene, sink, lab)
    try:
        summary = live.main(conf, scene, config, rate=rate, query_timeout=timeout_ms / 1e3,
                            rerun=None if viz else sink, viz=viz, duration=duration, stop=stop, tick_mode=args.tick,
                            endpoints=net.listen, selection_thread=args.selection_thread,
                            people=people_enabled(scene, args.people))
    except live.ZenohSessionError as exc:
        if viz is not None:
            viz.close()  # main closes its views once the session is open; this one never opened
        raise UserError(exc.reason, field="--listen/--connect") from None
    except KeyboardInterrupt:
        return 130
    if args.summary_json:
        atomic_write_text(args.summary_json, json.dumps(summary.as_dict(), indent=2) + "\n")
    lat = summary.latency_ms
    link = summary.link
    print(f"{summary.ticks} ticks; capture->estimate latency p50 {_ms(lat.p50)}, p99 {_ms(lat.p99)}; "
          f"dropped {link.malformed} malformed, {link.oversized} oversized, {link.timeouts} timeouts; "
          f"{summary.failed_ticks} failed ticks")
    if summary.failure:
        print(f"error: the head gave up: {summary.failure}", file=sys.stderr)
        return HEAD_FAILED_EXIT_CODE
    return 0


def _ms(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.1f} ms"
