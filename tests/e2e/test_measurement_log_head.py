"""A live run's measurement logs, replayed, give the head the same answers: real `labnode run` nodes
play the demo session's videos and log what they publish (`log_measurements`), a frame-locked head
at 1x localizes from them; then `labnode replay-measurements` serves those logs to a new head, which
must compute the very same fixes, bit for bit, from the same frames.

The heads select with the scene's prior at every tick (`track = False`), so a tick's fix is a
function of its answers alone; the two runs start at different frames, so ticks are matched by
the frame they used (camera, frame index). One camera per tick: with two, which of two nearly
simultaneous frames a tick catches depends on how long the live node took to process its frame,
which a log does not hold.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

from camnet.network import zenoh_config
from clusterhead.live import loop as live
from clusterhead.core.planning import HeadConfig
from clusterhead.offline.nodes import NodeProcess, node_toml, start_log_nodes, stop_nodes
from recordings.session import load_session

from tests.support.net import free_port
from tests.support.processes import start_logged

CAMERAS = ("cam01", "cam05", "cam09", "cam13")
SECONDS = 5.0


def start_logging_nodes(session, room: str, endpoint: str, workdir: Path, logs: Path) -> dict[str, NodeProcess]:
    nodes = {}
    for cid in CAMERAS:
        cam = session.camera(cid)
        cfg = workdir / f"node-{cid}.toml"
        cfg.write_text(node_toml(room, cid, cam.video, cam.background, endpoint, session.fps, 64,
                                 log_measurements=logs))
        log_path = workdir / f"node-{cid}.log"
        proc = start_logged("labnode", "--log-level", "warning", "run", "--config", cfg, log=log_path, tied=True)
        nodes[cid] = NodeProcess(cid, proc, log_path, cfg)
    return nodes


def run_head(scene, endpoint: str, fps: float) -> list[live.TickRecord]:
    """A frame-locked head (k = 1, Bayes, the scene's prior every tick) until SECONDS after its first fix."""
    records: list[live.TickRecord] = []
    stop = threading.Event()

    def on_tick(rec: live.TickRecord) -> None:
        records.append(rec)
        if rec.published_ts - records[0].published_ts > SECONDS:
            stop.set()

    config = HeadConfig(k=1, method="greedy", localizer="bayes", track=False)
    live.main(zenoh_config(listen=[endpoint]), scene, config, rate=fps, duration=60.0, stop=stop,
              tick_mode="frame", on_tick=on_tick)
    return records


def by_frames(records: list[live.TickRecord]) -> dict[tuple, live.TickRecord]:
    """The ticks whose selected cameras all answered, by the frames they used."""
    return {tuple(sorted(r.frames)): r for r in records if len(r.frames) == len(r.asked)}


def test_a_live_runs_logs_replayed_give_the_head_the_same_fixes_bit_for_bit(session_path, tmp_path):
    session = load_session(session_path, check_videos=False)
    scene = replace(session.scene, cameras=tuple(c for c in session.scene.cameras if c.id in CAMERAS))
    room = scene.room.name
    logs = tmp_path / "logs"

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    nodes = start_logging_nodes(session, room, endpoint, tmp_path, logs)
    try:
        live_run = run_head(scene, endpoint, session.fps)
    finally:
        stop_nodes(nodes)  # SIGTERM: every log closed at a line's end
    assert sorted(p.stem for p in logs.glob("*.jsonl")) == sorted(CAMERAS)

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    replayers = start_log_nodes(sorted(logs.glob("*.jsonl")), endpoint, tmp_path, processes=2)
    try:
        replayed = run_head(scene, endpoint, session.fps)
    finally:
        stop_nodes(replayers)

    before, after = by_frames(live_run), by_frames(replayed)
    assert len(before) >= 0.8 * SECONDS * session.fps and len(after) >= 0.8 * SECONDS * session.fps
    common = sorted(set(before) & set(after))
    # Both heads followed the frames one for one, so most ticks of the replay used a live tick's frame ...
    assert len(common) >= 0.5 * len(after), (len(common), len(after), len(before))
    # ... and from the same frames it computed the same fix, to the last bit.
    for frames in common:
        assert after[frames].mean == before[frames].mean, frames
        assert after[frames].asked == before[frames].asked and after[frames].seen == before[frames].seen
    # The fixes move with the frames (the test would notice a head that answered with a constant).
    assert len({before[f].mean for f in common}) > len(common) // 4
