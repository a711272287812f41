"""The lab-level Rerun view (`clusterhead.views.labview`): two rooms' heads write their parts of one
recording (the same recording id, entity paths under `lab/<room>`); each file and their merge
pass `rerun rrd verify`, and the merge holds both rooms' estimates on one floor plan."""

from __future__ import annotations

import re
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from camnet.scene import load_scene
from clusterhead.views.labview import LabView, RoomPlacement, lab_recording_id
from clusterhead.views.viz import rerun_cli, verify_rrd
from tests.e2e.conftest import DEMO


def room(name: str, ids: tuple[str, ...]):
    scene = load_scene(DEMO / "scene.toml")
    return replace(scene, room=replace(scene.room, name=name), cameras=tuple(c for c in scene.cameras if c.id in ids))


def test_two_rooms_write_one_lab_recording_that_merges_and_verifies(tmp_path):
    rooms = [RoomPlacement(room("A", ("cam01", "cam02")), (0.0, 0.0)),
             RoomPlacement(room("B", ("cam09", "cam10")), (300.0, 0.0))]
    files = []
    for i, placement in enumerate(rooms):
        path = tmp_path / f"{placement.name}.rrd"
        view = LabView(placement, f"save:{path}", lab="floor1", rooms=rooms)
        for tick in range(5):
            view.set_time(tick, 1.7e9 + tick / 15)
            view.log_selection(placement.scene.camera_ids[:1])
            view.log_estimate(np.array([100.0 + tick, 80.0 + 10 * i]), np.eye(2) * 4.0)
        view.log_event("node cam01 lost", level="WARN")
        view.close()
        assert path.is_file() and not list(tmp_path.glob(".*.partial"))
        files.append(path)
    merged = tmp_path / "lab.rrd"
    proc = subprocess.run([rerun_cli(), "rrd", "merge", *map(str, files), "-o", str(merged)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for path in (*files, merged):
        ok, out = verify_rrd(path)
        assert ok, out
    printed = subprocess.run([rerun_cli(), "rrd", "print", "--verbose", str(merged)], capture_output=True, text=True,
                             timeout=120)
    text = printed.stdout + printed.stderr
    assert "/lab/A/estimate" in text and "/lab/B/estimate" in text
    assert lab_recording_id("floor1") != lab_recording_id("floor2")
    stats = subprocess.run([rerun_cli(), "rrd", "stats", str(merged)], capture_output=True, text=True, timeout=120)
    recordings = set(re.findall(r"StoreId\(Recording, \"camnet\", \"([^\"]+)\"\)", stats.stdout + stats.stderr))
    assert recordings == {lab_recording_id("floor1")}  # the two heads' parts are one recording


def test_the_live_loop_s_calls_fan_out_to_the_room_view_and_the_lab_view(tmp_path):
    """What `clusterhead run --rerun SINK --lab-view SINK` hands `clusterhead.live.loop.main` as `viz`:
    every call of the live loop reaches both views, and closing completes both files even when
    one view fails to close."""
    from clusterhead.views.viz import FanOut, RoomViz

    scene = room("B", ("cam09", "cam10"))
    lab_file, room_file = tmp_path / "lab-B.rrd", tmp_path / "room-B.rrd"
    lab = LabView(RoomPlacement(scene, (300.0, 0.0)), f"save:{lab_file}", lab="floor1")
    views = FanOut(RoomViz(scene, f"save:{room_file}"), lab)
    for tick in range(3):  # the calls of clusterhead.live.loop.LiveLoop._log_viz and _health, in order
        views.set_time(tick, 1.7e9 + tick / 15)
        views.log_priors(scene.target, scene.moving_occluders.priors)
        views.log_selection(["cam09", "cam10"], {"cam09": 0.9, "cam10": 0.4}, seen=["cam09"])
        views.log_estimate(np.array([100.0, 80.0]), np.eye(2) * 4.0, "bayes")
        views.log_errors(16.0, None)
        views.log_series("clock/offset_ms/cam09", 0.4)
    views.log_event("node cam10 lost", level="WARN")

    class Broken:
        def close(self):
            raise OSError("disk full")

    try:
        FanOut(Broken(), views).close()
    except OSError:
        pass
    else:
        raise AssertionError("the failing view's error was swallowed")
    for path in (lab_file, room_file):
        ok, out = verify_rrd(path)
        assert ok, out
    printed = subprocess.run([rerun_cli(), "rrd", "print", "--verbose", str(lab_file), str(room_file)],
                             capture_output=True, text=True, timeout=120)
    text = printed.stdout + printed.stderr
    for entity in ("/lab/B/estimate", "/lab/B/selected/seen", "/lab/B/occluder_priors", "/map/room/estimate",
                   "/error/predicted_rmse"):
        assert entity in text, entity
    assert "/lab/B/clock" not in text and "/lab/B/error" not in text  # the series stay in the room's own view


def test_the_lab_view_flags_of_clusterhead_run_are_refused_in_one_line_naming_the_flag():
    """--lab-view SINK, --lab NAME, --floor-offset X,Y as `clusterhead run` parses them (nothing opened)."""
    import pytest

    from camnet.errors import UserError
    from clusterhead.cli import build_parser
    from clusterhead.commands.flags import lab_view_settings
    from clusterhead.commands.run import _views

    def settings(*flags):
        args = build_parser().parse_args(["run", "--scene", "s.toml", *flags])
        return lab_view_settings(args)

    assert settings() is None
    got = settings("--lab-view", "save:a.rrd", "--lab", "floor1", "--floor-offset=-300,12.5")
    assert (got.sink, got.lab, got.offset) == ("save:a.rrd", "floor1", (-300.0, 12.5))
    scene = room("B", ("cam09",))
    for flags, sink, says in [(("--lab-view", "bogus"), None, "--lab-view: unknown sink 'bogus'"),
                              (("--lab", "floor1"), None, "--lab: only means something with --lab-view"),
                              (("--lab-view", "serve", "--floor-offset", "1,2,3"), None, "--floor-offset: expected X,Y"),
                              (("--lab-view", "serve", "--floor-offset", "inf,0"), None, "--floor-offset: must be finite"),
                              (("--lab-view", "serve"), "serve:9876", "--lab-view: serves on the same port as --rerun"),
                              (("--lab-view", "save:x.rrd"), "save:x.rrd", "--lab-view: writes the same file")]:
        with pytest.raises(UserError) as info:
            _views(scene, sink, settings(*flags))
        assert str(info.value).startswith(says) and "\n" not in str(info.value), str(info.value)


@pytest.mark.process  # rerun rrd verify
def test_the_lab_floor_plan_draws_the_asked_cameras_cones_only_and_events_at_their_tick(tmp_path):
    """Read back: no cone of a camera nobody asked (each camera a labelled marker that reads on the
    dark theme), and a node event from another thread lands at the room's tick."""
    import threading

    from clusterhead.views.palette import MIN_LABEL_CONTRAST, label_contrast
    from tests.support.rrd import at, read_rows, rgba, static

    scene = room("A", ("cam01", "cam02", "cam03"))
    position = {c.id: tuple(map(float, c.position)) for c in scene.cameras}
    path = tmp_path / "A.rrd"
    view = LabView(RoomPlacement(scene), f"save:{path}", lab="floor1")
    for tick, asked in enumerate((["cam02"], ["cam01", "cam03"])):
        view.set_time(tick, 1.7e9 + tick / 15)
        view.log_selection(asked)
    lost = threading.Thread(target=view.log_event, args=("node cam02 lost", "WARN"))
    lost.start()
    lost.join()
    view.close()
    ok, out = verify_rrd(path)
    assert ok, out
    rows = read_rows(path)
    cones = {r.entity for r in rows if any(tuple(s[0]) in position.values()
                                           for s in r.components.get("LineStrips2D:strips", []))}
    assert cones == {"/lab/A/selected"}
    for tick, asked in enumerate((["cam02"], ["cam01", "cam03"])):
        (row,) = at(rows, "/lab/A/selected", "tick_A", tick)
        assert [tuple(s[0]) for s in row.components["LineStrips2D:strips"]] == [position[c] for c in asked]
    cameras = static(rows, "/lab/A/cameras")
    assert cameras["Points2D:labels"] == ["cam01", "cam02", "cam03"]
    assert all(label_contrast(rgba(c)[:3]) >= MIN_LABEL_CONTRAST for c in cameras["Points2D:colors"])
    (event,) = at(rows, "/lab_log/A", "tick_A", 1)
    assert event.components["TextLog:text"] == ["A: node cam02 lost"]
