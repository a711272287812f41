"""A camera bumped since calibration (its node's NodeInfo says how far it turned) is not selected,
the head says so once, and takes it back when its node reports it at its reference again."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace

import pytest

from camnet.presets import paper_fig9_scene
from camnet.view_reference import turn_words
from clusterhead.core.health import CameraHealth

from tests.support.net import free_port

from .fakenode import Behaviour, FakeNode


def test_moved_and_back_with_hysteresis():
    h = CameraHealth()
    assert h.view("cam03", 0.2, 0.0) is None and h.usable({"cam03"}) == {"cam03"}
    t = h.view("cam03", 2.1, 0.0)
    assert t is not None and not t.available and t.reason == "moved" and t.detail == "turned 2.1° left"
    assert h.unavailable() == {"cam03": "moved"} and h.usable({"cam03", "cam04"}) == {"cam04"}
    assert h.view("cam03", 2.2, 0.1) is None  # still moved: said once
    assert h.view("cam03", None, None) is None and h.unavailable() == {"cam03": "moved"}  # not said: it stands
    assert h.view("cam03", 0.4, 0.0) is None  # inside the hysteresis: still moved
    # Good answers do not end it (the camera sees, with the wrong pose), and a restarted node's state is kept.
    assert h.record({"cam03": "seen", "cam04": "seen"}, 0.0) == []
    h.forget({"cam04"})
    assert h.unavailable() == {"cam03": "moved"}
    back = h.view("cam03", 0.1, -0.05)
    assert back is not None and back.available and h.usable({"cam03"}) == {"cam03"}


def test_a_timeout_spell_ending_does_not_announce_a_moved_camera_available():
    h = CameraHealth()
    h.view("cam03", 0.0, -1.5)
    for i in range(5):
        h.record({"cam03": "timeout"}, float(i))
    assert h.unavailable() == {"cam03": "moved"}
    assert h.record({"cam03": "seen"}, 6.0) == []  # the timeouts are over, the turn is not
    assert h.unavailable() == {"cam03": "moved"}


@pytest.mark.parametrize("pan, tilt, words", [(2.1, 0.0, "turned 2.1° left"), (-1.04, 0.0, "turned 1.0° right"),
                                              (0.0, 1.2, "tilted 1.2° down"),
                                              (-0.8, -0.6, "turned 0.8° right and tilted 0.6° up")])
def test_turn_words(pan, tilt, words):
    assert turn_words(pan, tilt) == words


def test_a_live_head_stops_asking_a_bumped_camera_and_says_so_once(caplog):
    """Fake nodes for four of the room's cameras, k = 3: with the bumped camera left out every tick
    asks the three others; its node then reports it back and it is asked again."""
    from camnet.network import zenoh_config
    from clusterhead.core.planning import HeadConfig
    from clusterhead.live import loop as live

    caplog.set_level(logging.INFO, logger="clusterhead")
    full = paper_fig9_scene()
    scene = replace(full, cameras=full.cameras[:4])
    ids = scene.camera_ids
    ep = f"tcp/127.0.0.1:{free_port()}"
    behaviours = {cid: Behaviour(view=(2.1, 0.0) if cid == "cam03" else (0.05, -0.02)) for cid in ids}
    nodes: list[FakeNode] = []
    records: list = []
    stop = threading.Event()
    times: dict[str, float] = {}

    def said(text: str) -> list[logging.LogRecord]:
        return [r for r in list(caplog.records) if text in r.getMessage()]

    def on_tick(record) -> None:
        records.append(record)
        moved = said("cam03 turned")
        if moved and record.published_ts > moved[0].created + 0.2 and set(record.asked) == {"cam01", "cam02", "cam04"}:
            times["others"] = times.get("others", 0) + 1
        if times.get("others", 0) >= 8 and "repose" not in times:  # eight ticks without it (however slow they are)
            times["repose"] = time.time()  # re-posed: its node reports it at its (new) reference
            behaviours["cam03"].view = (0.02, 0.01)
        back = said("cam03 is back")
        if back and record.published_ts > back[0].created + 1.0:
            stop.set()

    threading.Timer(0.3, lambda: nodes.extend(FakeNode(scene.room.name, cid, ep, behaviours[cid]) for cid in ids)).start()
    try:
        live.main(zenoh_config(listen=[ep]), scene, HeadConfig(k=3), rate=10.0, duration=60.0, stop=stop,
                  on_tick=on_tick, tick_mode="timer")
    finally:
        for n in nodes:
            n.close()
    moved = said("cam03 turned 2.1° left since calibration: not used")
    assert len(moved) == 1, [r.getMessage() for r in caplog.records]
    assert "`calibrate repose cam03 SESSION`" in moved[0].getMessage()
    assert len(said("cam03 is back at its calibrated view")) == 1
    assert "repose" in times and stop.is_set(), "the camera never came back"
    while_moved = [r for r in records if moved[0].created + 0.2 < r.published_ts < times["repose"]]
    assert while_moved and all("cam03" not in r.asked for r in while_moved)
    assert sum(set(r.asked) == {"cam01", "cam02", "cam04"} for r in while_moved) >= 8  # k = 3 of the others
