"""Two rooms through one zenoh router (`clusterhead router`), with real `clusterhead run` heads and
real `labnode run` nodes on 127.0.0.1: each head serves only its room, and room B's scene shares
room A's cam02 (`room = "A"`), which B's head asks under room A's keys while A's head asks only
A's cameras; both rooms recover when the router is SIGKILLed and restarted; both heads log to the
lab-level view (`--lab-view`), whose files are one recording; and with the lab's keys room B's head
may query the shared camera, while a camera of room A cannot speak for room B.

Heads and nodes run in zenoh client mode behind the router (`--client`; docs/deployment.md,
"Several rooms").
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import zenoh

from camnet import protocol as P
from camnet.access import init_lab_rooms, lab_rooms
from camnet.keys import Lab
from camnet.network import Security, zenoh_config
from camnet.scene import load_scene, save_scene
from clusterhead.views.labview import lab_recording_id
from clusterhead.views.viz import rerun_cli

from tests.support.net import free_port
from tests.support.processes import reap, start_logged
from tests.support.wait import wait_until

from .conftest import REPO

ROOMS = {"A": ("cam01", "cam02"), "B": ("cam09", "cam10")}
SHARED = "cam02"  # room A's camera that room B also queries
ASKS = {"A": set(ROOMS["A"]), "B": {*ROOMS["B"], SHARED}}  # what each room's head may ask


def spawn(module: str, *args, log: Path) -> subprocess.Popen:
    return start_logged(module, *args, "--client", log=log)


def start_router(endpoint: str, workdir: Path, *extra, name: str = "router") -> subprocess.Popen:
    return start_logged("clusterhead.cli", "router", "--listen", endpoint, *extra, log=workdir / f"{name}.log",
                        append=True)


def room_scene(session_path: Path, room: str, cameras, out: Path, shared: dict[str, str] | None = None) -> Path:
    """A room's scene: the demo's `cameras`, and `shared` (camera -> its home room) from other rooms."""
    scene = load_scene(session_path / "scene.toml")
    shared = shared or {}
    keep = tuple(replace(c, home_room=shared.get(c.id)) for c in scene.cameras if c.id in cameras or c.id in shared)
    path = out / f"{room}.toml"
    save_scene(replace(scene, room=replace(scene.room, name=room), cameras=keep,
                       selection=replace(scene.selection, k=min(scene.selection.k or 2, len(keep)))), path)
    return path


def start_node(room: str, camera: str, session_path: Path, endpoint: str, workdir: Path) -> subprocess.Popen:
    from clusterhead.offline.nodes import node_toml

    cfg = workdir / f"node-{camera}.toml"
    cfg.write_text(node_toml(room, camera, session_path / f"{camera}.avi", session_path / f"{camera}.background.jpg",
                             endpoint, 15.0, 64))
    return spawn("labnode", "--log-level", "info", "run", "--config", cfg, log=workdir / f"node-{camera}.log")


def start_head(scene: Path, endpoint: str, workdir: Path, *extra, k: int = 2) -> subprocess.Popen:
    room = scene.stem
    return spawn("clusterhead.cli", "run", "--scene", scene, "--k", k, "--connect", endpoint, "--duration", 150,
                 "--summary-json", workdir / f"summary-{room}.json", *extra, log=workdir / f"head-{room}.log")


class Estimates:
    """Every room's estimates as an observer sees them through the router."""

    def __init__(self, session):
        self.got: list[tuple[float, str, P.Estimate]] = []
        self._sub = session.declare_subscriber("camnet/*/estimate", self._on)

    def _on(self, sample) -> None:
        self.got.append((time.monotonic(), P.room_from_key(str(sample.key_expr).replace("/estimate", "/alive/x")),
                         P.Estimate.from_bytes(sample.payload)))

    def asking(self, room: str, since: float = 0.0) -> list[P.Estimate]:
        return [e for t, r, e in list(self.got) if r == room and t >= since and e.cameras_asked]

    def asked(self, room: str) -> set[str]:
        return {c for e in self.asking(room) for c in e.cameras_asked}


def test_two_rooms_one_router_each_head_its_room_and_both_recover_from_a_killed_router(session_path, tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path)
    procs: list[subprocess.Popen] = []
    try:
        scenes = {"A": room_scene(session_path, "A", ROOMS["A"], tmp_path),
                  "B": room_scene(session_path, "B", ROOMS["B"], tmp_path, {SHARED: "A"})}
        lab = ("--lab", "floor1", "--lab-view")
        heads = {"A": start_head(scenes["A"], endpoint, tmp_path, *lab, f"save:{tmp_path / 'lab-A.rrd'}"),
                 "B": start_head(scenes["B"], endpoint, tmp_path, *lab, f"save:{tmp_path / 'lab-B.rrd'}",
                                 "--floor-offset", "300,0", "--rerun", f"save:{tmp_path / 'room-B.rrd'}", k=3)}
        procs += list(heads.values())
        procs += [start_node(room, cam, session_path, endpoint, tmp_path) for room, cams in ROOMS.items()
                  for cam in cams]
        with zenoh.open(zenoh_config(connect=[endpoint], mode="client")) as observer:
            seen = Estimates(observer)
            wait_until(lambda: all(len(seen.asking(r)) >= 10 and SHARED in seen.asked(r) for r in ROOMS), 90, 0.1,
                       lambda: _logs(tmp_path), procs)
            # Each head asks only its own room's cameras, and room B's head room A's shared one too.
            assert seen.asked("A") <= ASKS["A"] and seen.asked("B") <= ASKS["B"]
            # The shared camera answers room B's side too, through the router, under its home room's keys.
            replies = [r.ok for r in observer.get(P.query_key("A", SHARED), timeout=5.0) if r.ok is not None]
            assert [P.Measurement.from_bytes(r.payload).camera_id for r in replies] == [SHARED]

            router.kill()  # SIGKILL: no goodbye to anyone
            router.wait(10)
            time.sleep(3.0)
            quiet = time.monotonic()
            time.sleep(1.0)
            assert not [e for t, _, e in seen.got if t >= quiet], "estimates flowed without the router"
            router = start_router(endpoint, tmp_path)
            back = time.monotonic()
            wait_until(lambda: all(len(seen.asking(r, back)) >= 10 for r in ROOMS), 90, 0.1, lambda: _logs(tmp_path), procs)
        reap(procs, 20)
        for room, head in heads.items():
            assert head.returncode == 0, _logs(tmp_path)
            summary = json.loads((tmp_path / f"summary-{room}.json").read_text())
            cameras = {e["camera"] for e in summary["node_events"]}
            assert cameras == ASKS[room]  # only its room's nodes (and B the shared one) ever became candidates
            assert set(summary["clock_offsets_ms"]) == ASKS[room]  # the shared camera's clock: on A's keys
            kinds = [e["event"] for e in summary["node_events"]]
            assert "lost" in kinds and kinds[-1] == "appeared"  # the router's death, then the recovery
            log = (tmp_path / f"head-{room}.log").read_text()
            assert "lost" in log and log.rfind("appeared") > log.find("lost")
        check_lab_view(tmp_path)
    finally:
        reap([*procs, router], 20)


def rrd(*args) -> str:
    proc = subprocess.run([rerun_cli(), "rrd", *map(str, args)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def check_lab_view(workdir: Path) -> None:
    """Each head's lab-view file and B's room view verify; the two lab files are one recording
    (merged: one recording id, the lab's) holding both rooms' estimates on the floor plan."""
    files = [workdir / "lab-A.rrd", workdir / "lab-B.rrd", workdir / "room-B.rrd"]
    merged = workdir / "lab.rrd"
    rrd("merge", *files[:2], "-o", merged)
    assert "4 files verified" in rrd("verify", *files, merged)
    assert set(re.findall(r"StoreId\(Recording, \"camnet\", \"([^\"]+)\"\)", rrd("stats", merged))) == {
        lab_recording_id("floor1")}
    printed = rrd("print", "--verbose", merged)
    assert "/lab/A/estimate" in printed and "/lab/B/estimate" in printed and "/lab/B/selected" in printed
    assert "/map/room/estimate" in rrd("print", "--verbose", files[2])  # B's own view, fed beside the lab's


def shared_node(session, asked: list[float]) -> list:
    """Room A's shared camera on its own identity's session: its token, measurements and clock
    under room A's keys, and a token under room B's that it may not declare."""
    def measurement(query) -> None:
        asked.append(time.time())
        m = P.Measurement(room="A", camera_id=SHARED, frame_index=len(asked), timestamp=time.time(), seen=False,
                          center_col=None, width_px=0.0, image_width=320)
        query.reply(query.key_expr, m.to_bytes())

    def clock(query) -> None:
        t = time.time()
        query.reply(query.key_expr, P.ClockReply(t, time.time()).to_bytes())

    return [session.liveliness().declare_token(P.liveliness_key("A", SHARED)),
            session.declare_queryable(P.query_key("A", SHARED), measurement),
            session.declare_queryable(P.clock_key("A", SHARED), clock),
            session.liveliness().declare_token(P.liveliness_key("B", SHARED))]  # refused: not its room


def test_with_keys_room_b_queries_the_shared_camera_and_a_camera_of_room_a_cannot_speak_for_room_b(tmp_path):
    """Room B's head (`clusterhead run --keys`, room B's identity named `head` in lab.json, which
    shares room A's cam02) behind a keyed router. cam02, on its own identity, answers B's head's
    queries and clock exchange under room A's keys; its token under room B's keys never arrives. A
    client holding room A's cam01 certificate declares room B's cameras alive, answers their queries
    and publishes their measurements: none of it reaches room B's head, while room B's own camera,
    declared by its own identity, does."""
    keys = tmp_path / "lab-keys"
    lab = lab_rooms([Lab("A", ("cam01", "cam02")), Lab("B", ("cam09", "cam10"), ("viewer",))], routers=["router"],
                    shared={"B": [SHARED]})
    lab = replace(lab, rooms=(lab.rooms[0], replace(lab.rooms[1], head="head")))
    init_lab_rooms(keys, lab)
    scene = room_scene(REPO / "recordings" / "demo", "B", ROOMS["B"], tmp_path, {SHARED: "A"})
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path, "--keys", keys)
    head = start_head(scene, endpoint, tmp_path, "--keys", keys, "--tick", "timer")
    fake = P.Measurement(room="B", camera_id="cam09", frame_index=1, timestamp=time.time(), seen=True,
                         center_col=160.0, width_px=20.0, image_width=320)

    def client(name):
        return zenoh.open(zenoh_config(connect=[endpoint], security=Security(keys, name), mode="client"))

    asked: list[float] = []
    try:
        with client("cam01") as intruder, client("cam10") as own, client(SHARED) as shared:
            forged = [intruder.liveliness().declare_token(P.liveliness_key("B", "cam09")),
                      intruder.declare_queryable(P.query_key("B", "cam09"), lambda q: q.reply(q.key_expr,
                                                                                               fake.to_bytes()))]
            token = own.liveliness().declare_token(P.liveliness_key("B", "cam10"))
            door = shared_node(shared, asked)
            for _ in range(20):
                intruder.put(P.measurement_key("B", "cam09"), fake.to_bytes())
                time.sleep(0.1)
            wait_until(lambda: "node cam10 appeared" in (tmp_path / "head-B.log").read_text() and len(asked) >= 5,
                       60, 0.1, lambda: _logs(tmp_path), [head])
            time.sleep(2.0)
            for handle in (*forged, token, *door):
                handle.undeclare()
        reap([head], 20)
        assert head.returncode == 0, _logs(tmp_path)
        summary = json.loads((tmp_path / "summary-B.json").read_text())
        assert {e["camera"] for e in summary["node_events"]} <= {"cam10", SHARED}
        assert {"cam10", SHARED} <= {e["camera"] for e in summary["node_events"] if e["event"] == "appeared"}
        assert summary["link"]["answers"] >= 5 and SHARED in summary["clock_offsets_ms"]  # B's head read A's cam02
        log = (tmp_path / "head-B.log").read_text()
        assert "cam09" not in log and "alive in room 'B'" not in log  # no forged token arrived
    finally:
        reap([head, router], 20)


def _logs(workdir: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(workdir.glob("*.log")))

