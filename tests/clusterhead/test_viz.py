"""The Rerun recording: a valid .rrd with the room map, priors, estimate, errors and a blueprint."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from camnet.errors import UserError
from camnet.presets import paper_fig9_scene
from clusterhead.views.viz import RoomViz, ellipse, parse_sink, verify_rrd
from tests.support.net import free_port

RERUN = str(Path(sys.executable).with_name("rerun"))


def rrd_print(path):
    out = subprocess.run([RERUN, "rrd", "print", str(path)], capture_output=True, text=True,
                         env={**os.environ}, timeout=60)
    return out.stdout + out.stderr


def test_recording_holds_the_room_the_tick_and_a_blueprint(tmp_path):
    scene = paper_fig9_scene()
    path = tmp_path / "run.rrd"
    viz = RoomViz(scene, f"save:{path}")
    for tick in range(3):
        viz.set_time(tick, 1_700_000_000.0 + tick / 15)
        viz.log_priors(scene.target, scene.moving_occluders.priors)
        viz.log_selection(["cam03", "cam09"], {c.id: 0.4 for c in scene.cameras}, seen=["cam09"])
        viz.log_occluders(np.array([[60.0, 60.0]]), scene.moving_occluders.diameter)
        viz.log_estimate(scene.target.mean + tick, scene.target.cov / 10, "bayes")
        viz.log_truth(scene.target.mean)
        viz.log_errors(25.0, 3.0 + tick)
    viz.log_event("node cam03 lost", level="WARN")
    viz.log_document("summary", "| k | greedy |\n|---|---|\n| 2 | 5.0 |")
    assert not path.exists()  # a reader never sees half a recording: it appears when closed
    viz.close()
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]
    ok, msg = verify_rrd(path)
    assert ok, msg
    text = rrd_print(path)
    for entity in ("/map/room/walls", "/map/room/cameras", "/map/room/static_occluders",
                   "/map/room/selected", "/map/room/selected/cameras", "/map/room/selected/seen", "/map/room/target_prior", "/map/room/occluder_priors",
                   "/map/room/estimate", "/map/room/estimate/cov", "/map/room/truth", "/error/predicted_rmse",
                   "/error/actual", "/visibility", "/log", "/summary"):
        assert f"- {entity} -" in text, entity
    assert "Blueprint" in text and "/viewport" in text


def test_sink_specs():
    assert parse_sink("save:out/a.rrd").target == "out/a.rrd"
    assert parse_sink("serve").kind == "serve" and parse_sink("serve:9877").target == "9877"
    assert parse_sink("connect:rerun+http://127.0.0.1:9876/proxy").target.startswith("rerun+http")
    for bad in ("save:", "spawn", "serve:abc"):
        with pytest.raises(UserError):
            parse_sink(bad)


def test_ellipse_is_the_two_sigma_contour():
    from camnet.scene import GaussianPrior

    prior = GaussianPrior(np.array([1.0, 2.0]), np.array([[4.0, 1.0], [1.0, 2.0]]))
    pts = ellipse(prior)
    d = pts - prior.mean
    maha = np.einsum("ni,ij,nj->n", d, np.linalg.inv(prior.cov), d)
    assert np.allclose(maha, 4.0)


def test_serve_sink_serves_on_the_given_port():
    import socket

    port = free_port()
    viz = RoomViz(paper_fig9_scene(), f"serve:{port}")
    try:
        assert viz.url is not None and f":{port}" in viz.url
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass  # a viewer could connect
    finally:
        viz.close()


def listening_addresses(port: int) -> set[str]:
    """The local addresses a TCP socket of this machine listens on at `port` (from /proc/net/tcp*)."""
    import ipaddress

    found = set()
    for name, size in (("tcp", 4), ("tcp6", 16)):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, state = fields[1], fields[3]
            addr, _, p = local.partition(":")
            if state != "0A" or int(p, 16) != port:  # 0A: LISTEN
                continue
            raw = bytes.fromhex(addr)
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # each 32-bit word is little-endian
            found.add(str(ipaddress.ip_address(raw if size == 16 else raw[:4])))
    return found


def test_serve_listens_on_loopback_only():
    """Rerun's gRPC server has no authentication and no encryption: it must not listen beyond this
    machine (RecordingStream.serve_grpc binds every interface)."""
    port = free_port()
    viz = RoomViz(paper_fig9_scene(), f"serve:{port}")
    try:
        assert listening_addresses(port) == {"127.0.0.1"}
    finally:
        viz.close()


def test_a_viewer_on_another_machine_is_refused_without_insecure():
    from clusterhead.views.viz import sink_exposure

    remote = parse_sink("connect:rerun+http://192.0.2.7:9876/proxy")
    with pytest.raises(UserError, match="unencrypted and unauthenticated.*SSH tunnel.*--insecure"):
        sink_exposure(remote)
    assert "192.0.2.7" in sink_exposure(remote, insecure=True)
    for local in ("connect", "connect:rerun+http://127.0.0.1:9876/proxy", "connect:rerun+http://localhost:9877/proxy",
                  "serve:9876", "save:x.rrd"):
        assert sink_exposure(parse_sink(local)) is None
    # The command refuses it in one line before anything is opened (exit 2, nothing sent).
    r = subprocess.run([sys.executable, "-m", "clusterhead.cli", "run", "--scene",
                        str(Path(__file__).resolve().parents[2] / "recordings" / "demo" / "scene.toml"),
                        "--listen", "tcp/127.0.0.1:7", "--rerun", "connect:rerun+http://192.0.2.7:9876/proxy"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--rerun" in r.stderr and "SSH tunnel" in r.stderr


@pytest.mark.process  # rerun rrd verify
def test_replayed_recording_shows_fov_of_asked_cameras_events_at_their_tick_and_one_colour_per_series(tmp_path):
    """Read back from a real .rrd: only the asked cameras have a FOV cone at a tick (the others are
    faint markers whose labels read on the dark theme), the selections, the head's warnings and a
    node event from another thread are events at their tick, and every error series has its own
    fixed colour and name."""
    import logging
    import threading

    from clusterhead.views.palette import MIN_LABEL_CONTRAST, SERIES, label_contrast
    from tests.support.rrd import at, read_rows, rgba, static

    scene = paper_fig9_scene()
    position = {c.id: tuple(map(float, c.position)) for c in scene.cameras}
    asked = {0: ["cam03", "cam09"], 1: ["cam03", "cam09"], 2: ["cam01"]}
    path = tmp_path / "run.rrd"
    viz = RoomViz(scene, f"save:{path}")
    for tick, cams in asked.items():
        viz.set_time(tick, 1_700_000_000.0 + tick / 15)
        viz.log_selection(cams, {c.id: 0.5 for c in scene.cameras}, seen=cams[:1])
        viz.log_errors(25.0, 3.0)
        viz.log_series("error/estimate_rms", 4.0)
        for method in ("greedy", "optimal", "closest", "uniform"):
            viz.log_series(f"error/by_method/{method}", 5.0)
        if tick == 1:
            logging.getLogger("clusterhead.live.loop").warning("cam07: answers late (120 ms): not used")
            logging.getLogger("clusterhead").warning("node cam05 lost (its liveliness token is gone)")
            node_thread = threading.Thread(target=viz.log_event, args=("node cam05 lost", "WARN"))
            node_thread.start()
            node_thread.join()
        if tick == 2:
            node_thread = threading.Thread(target=viz.log_event, args=("node cam08 appeared",))
            node_thread.start()
            node_thread.join()
    viz.close()
    logging.getLogger("clusterhead.live.loop").warning("after close: not in the recording")
    ok, msg = verify_rrd(path)
    assert ok, msg
    rows = read_rows(path)

    for tick, cams in asked.items():
        (fov,) = at(rows, "/map/room/selected", "tick", tick)
        starts = [tuple(strip[0]) for strip in fov.components["LineStrips2D:strips"]]
        assert starts == [position[c] for c in cams], tick
        (markers,) = at(rows, "/map/room/selected/cameras", "tick", tick)
        assert [tuple(p) for p in markers.components["Points2D:positions"]] == [position[c] for c in cams]
    strips = [r for r in rows if "LineStrips2D:strips" in r.components]
    cone_entities = {r.entity for r in strips
                     if any(tuple(s[0]) in position.values() for s in r.components["LineStrips2D:strips"])}
    assert cone_entities == {"/map/room/selected"}  # no cone of a camera nobody asked
    cameras = static(rows, "/map/room/cameras")
    assert cameras["Points2D:labels"] == list(scene.camera_ids)
    assert all(label_contrast(rgba(c)[:3]) >= MIN_LABEL_CONTRAST for c in cameras["Points2D:colors"])

    def events(tick):
        return [(r.components["TextLog:level"][0], r.components["TextLog:text"][0])
                for r in at(rows, "/log", "tick", tick)]

    assert events(0) == [("INFO", "asked cam03, cam09")]
    assert ("WARN", "cam07: answers late (120 ms): not used") in events(1)
    # The head's warning, then its node event from another thread: one event, at the tick's time.
    assert [e for e in events(1) if "cam05" in e[1]] == [("WARN", "node cam05 lost (its liveliness token is gone)")]
    assert not any("asked" in text for _, text in events(1))  # an unchanged selection is no event
    assert events(2) == [("INFO", "asked cam01"), ("INFO", "node cam08 appeared")]  # from another thread
    assert not any("after close" in str(r.components) for r in rows)

    series = {r.entity: r.components for r in rows if r.static and r.entity.startswith("/error/")}
    assert set(series) == {f"/{p}" for p in SERIES}
    colours = [rgba((c.get("SeriesLines:colors") or c.get("SeriesPoints:colors"))[0]) for c in series.values()]
    names = [(c.get("SeriesLines:names") or c.get("SeriesPoints:names"))[0] for c in series.values()]
    assert len(set(colours)) == len(colours) and len(set(names)) == len(names)
    assert series["/error/by_method/greedy"]["SeriesLines:names"] == ["greedy"]
