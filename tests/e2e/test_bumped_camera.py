"""A camera bumped mid-run, end to end: a real `labnode run` plays two synthetic cameras of the demo
room, one turned 2 degrees 4 s in, the other 0.2 degrees, each with its view reference; a live head
asking both stops asking the turned one within 10 s of its turn, says so once with the turn and the
command to repair it, and keeps the other."""

from __future__ import annotations

import logging
import threading
from dataclasses import replace

from calibration.repose import png_bytes, reference_of
from camnet.network import zenoh_config
from camnet.scene import load_scene
from camnet.view_reference import write_view_reference
from clusterhead.core.planning import HeadConfig
from clusterhead.live import loop as live
from recordings.session import read_background

from tests.support.net import free_port
from tests.support.processes import start_logged, stop

from .conftest import DEMO

TURNS = {"cam03": (2.0, 0.0), "cam05": (-0.2, 0.0)}
BEFORE_S = 4.0


def test_a_live_head_drops_a_camera_bumped_mid_run(tmp_path, caplog):
    from recordings.synth import render_turning_camera

    caplog.set_level(logging.INFO, logger="clusterhead")
    demo = load_scene(DEMO / "scene.toml")
    toml, sessions = "room = \"%s\"\n" % demo.room.name, {}
    for cid, (turn, tilt) in TURNS.items():
        s = sessions[cid] = render_turning_camera(tmp_path / cid, demo, cid, turn_deg=turn, tilt_deg=tilt,
                                                  before_s=BEFORE_S, after_s=16.0, seed=3)
        cam = next(c for c in demo.cameras if c.id == cid)
        ref = tmp_path / "references" / f"{cid}.toml"
        write_view_reference(ref, reference_of(cam, cam.intrinsics, ref.with_suffix(".png")),
                             png_bytes(read_background(s, cid)))
        toml += f"[[camera]]\nid = \"{cid}\"\nsource = \"file:{s.camera(cid).video}\"\nreference = \"{ref}\"\n"
    ep = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "node.toml").write_text(toml)
    node_log = tmp_path / "node.log"
    node = start_logged("labnode", "run", "--config", tmp_path / "node.toml", "--connect", ep, log=node_log,
                        tied=True)
    n_before = round(BEFORE_S * sessions["cam03"].fps)
    records: list[live.TickRecord] = []
    turned_at: list[float] = []
    halt = threading.Event()

    def moved_lines() -> list[logging.LogRecord]:
        return [r for r in list(caplog.records) if "cam03 turned" in r.getMessage()]

    def on_tick(rec: live.TickRecord) -> None:
        records.append(rec)
        if not turned_at and any(c == "cam03" and i >= n_before for c, i in rec.frames):
            turned_at.append(rec.published_ts)  # the first tick that got a frame of the turned camera
        moved = moved_lines()
        if moved and rec.published_ts > moved[0].created + 2.0:
            halt.set()

    scene = replace(demo, cameras=tuple(c for c in demo.cameras if c.id in TURNS))
    try:
        live.main(zenoh_config(listen=[ep]), scene, HeadConfig(k=2), rate=15.0, duration=40.0, stop=halt,
                  on_tick=on_tick, tick_mode="timer")
    finally:
        stop(node)
    said = node_log.read_text(errors="replace")
    moved = moved_lines()
    assert turned_at, said
    assert len(moved) == 1, [r.getMessage() for r in caplog.records]
    text = moved[0].getMessage()
    assert text.startswith("camera cam03 turned 2.") and "left since calibration: not used" in text
    assert "`calibrate repose cam03 SESSION`" in text
    assert moved[0].created - turned_at[0] <= 10.0
    after = [r for r in records if r.published_ts > moved[0].created + 0.2]
    assert after and all(r.asked == ("cam05",) for r in after)
    assert not any("cam05 turned" in r.getMessage() for r in caplog.records) and "cam05: turned" not in said
    print(f"the head dropped cam03 {moved[0].created - turned_at[0]:.1f} s after its first turned frame")
