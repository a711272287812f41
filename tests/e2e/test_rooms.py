"""Two rooms through one zenoh router (`clusterhead router`), with real `clusterhead run` heads and
real `labnode run` nodes on 127.0.0.1: each head serves only its room, a camera answers the other
room's queries through the router, both rooms recover when the router is SIGKILLed and restarted,
and with the lab's keys a camera of room A cannot speak for room B.

Heads and nodes run in zenoh client mode behind the router (`--client`; docs/deployment.md,
"Several rooms").
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import zenoh

from camnet import protocol as P
from camnet.access import init_lab_rooms, lab_rooms
from camnet.keys import Lab
from camnet.network import Security, zenoh_config
from camnet.scene import load_scene, save_scene

from .conftest import REPO, free_port

ROOMS = {"A": ("cam01", "cam02"), "B": ("cam09", "cam10")}
SHARED = "cam02"  # room A's camera that room B also queries


def spawn(module: str, *args, log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(log, "wb") as out:  # the child keeps its own copy of the handle
        return subprocess.Popen([sys.executable, "-m", module, *map(str, args), "--client"], cwd=REPO, env=env,
                                stdout=out, stderr=subprocess.STDOUT)


def start_router(endpoint: str, workdir: Path, *extra, name: str = "router") -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(workdir / f"{name}.log", "ab") as out:
        return subprocess.Popen([sys.executable, "-m", "clusterhead.cli", "router", "--listen", endpoint, *extra],
                                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)


def room_scene(session_path: Path, room: str, cameras, out: Path) -> Path:
    scene = load_scene(session_path / "scene.toml")
    keep = tuple(c for c in scene.cameras if c.id in cameras)
    path = out / f"{room}.toml"
    save_scene(replace(scene, room=replace(scene.room, name=room), cameras=keep,
                       selection=replace(scene.selection, k=min(scene.selection.k or 2, len(keep)))), path)
    return path


def start_node(room: str, camera: str, session_path: Path, endpoint: str, workdir: Path) -> subprocess.Popen:
    from clusterhead.nodes import node_toml

    cfg = workdir / f"node-{camera}.toml"
    cfg.write_text(node_toml(room, camera, session_path / f"{camera}.avi", session_path / f"{camera}.background.jpg",
                             endpoint, 15.0, 64))
    return spawn("labnode", "--log-level", "info", "run", "--config", cfg, log=workdir / f"node-{camera}.log")


def start_head(scene: Path, endpoint: str, workdir: Path, *extra) -> subprocess.Popen:
    room = scene.stem
    return spawn("clusterhead.cli", "run", "--scene", scene, "--k", 2, "--connect", endpoint, "--duration", 150,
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


def wait_for(predicate, timeout: float, procs=()) -> bool:
    """Poll `predicate` until `timeout` s, or until one of `procs` exits."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and all(p.poll() is None for p in procs):
        if predicate():
            return True
        time.sleep(0.1)
    return bool(predicate())


def stop_all(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()


def test_two_rooms_one_router_each_head_its_room_and_both_recover_from_a_killed_router(session_path, tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path)
    procs: list[subprocess.Popen] = []
    try:
        scenes = {room: room_scene(session_path, room, cams, tmp_path) for room, cams in ROOMS.items()}
        heads = {room: start_head(scene, endpoint, tmp_path) for room, scene in scenes.items()}
        procs += list(heads.values())
        procs += [start_node(room, cam, session_path, endpoint, tmp_path) for room, cams in ROOMS.items()
                  for cam in cams]
        with zenoh.open(zenoh_config(connect=[endpoint], mode="client")) as observer:
            seen = Estimates(observer)
            assert wait_for(lambda: all(len(seen.asking(r)) >= 10 for r in ROOMS), 90, procs), _logs(tmp_path)
            # Each head asks only its own room's cameras.
            for room, cams in ROOMS.items():
                assert {c for e in seen.asking(room) for c in e.cameras_asked} <= set(cams)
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
            assert wait_for(lambda: all(len(seen.asking(r, back)) >= 10 for r in ROOMS), 90, procs), _logs(tmp_path)
        stop_all(procs)
        for room, head in heads.items():
            assert head.returncode == 0, _logs(tmp_path)
            summary = json.loads((tmp_path / f"summary-{room}.json").read_text())
            cameras = {e["camera"] for e in summary["node_events"]}
            assert cameras == set(ROOMS[room])  # only its room's nodes ever became candidates
            kinds = [e["event"] for e in summary["node_events"]]
            assert "lost" in kinds and kinds[-1] == "appeared"  # the router's death, then the recovery
            log = (tmp_path / f"head-{room}.log").read_text()
            assert "lost" in log and log.rfind("appeared") > log.find("lost")
    finally:
        stop_all([*procs, router])


def test_with_keys_a_camera_of_room_a_cannot_speak_for_room_b(tmp_path):
    """Room B's head (`clusterhead run --keys`, room B's identity named `head` in lab.json) behind
    a keyed router; a client holding room A's camera certificate declares room B's cameras alive,
    answers their queries and publishes their measurements: none of it reaches room B's head, while
    room B's own camera, declared by its own identity, does."""
    keys = tmp_path / "lab-keys"
    lab = lab_rooms([Lab("A", ("cam01", "cam02")), Lab("B", ("cam09", "cam10"), ("viewer",))], routers=["router"])
    lab = replace(lab, rooms=(lab.rooms[0], replace(lab.rooms[1], head="head")))
    init_lab_rooms(keys, lab)
    scene = room_scene(REPO / "recordings" / "demo", "B", ROOMS["B"], tmp_path)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = start_router(endpoint, tmp_path, "--keys", keys)
    head = start_head(scene, endpoint, tmp_path, "--keys", keys, "--tick", "timer")
    fake = P.Measurement(room="B", camera_id="cam09", frame_index=1, timestamp=time.time(), seen=True,
                         center_col=160.0, width_px=20.0, image_width=320)

    def client(name):
        return zenoh.open(zenoh_config(connect=[endpoint], security=Security(keys, name), mode="client"))

    try:
        with client("cam01") as intruder, client("cam10") as own:
            forged = [intruder.liveliness().declare_token(P.liveliness_key("B", "cam09")),
                      intruder.declare_queryable(P.query_key("B", "cam09"), lambda q: q.reply(q.key_expr,
                                                                                               fake.to_bytes()))]
            token = own.liveliness().declare_token(P.liveliness_key("B", "cam10"))
            for _ in range(20):
                intruder.put(P.measurement_key("B", "cam09"), fake.to_bytes())
                time.sleep(0.1)
            assert wait_for(lambda: "node cam10 appeared" in (tmp_path / "head-B.log").read_text(), 60, [head]), \
                _logs(tmp_path)
            time.sleep(2.0)
            for handle in (*forged, token):
                handle.undeclare()
        stop_all([head])
        assert head.returncode == 0, _logs(tmp_path)
        summary = json.loads((tmp_path / "summary-B.json").read_text())
        assert {e["camera"] for e in summary["node_events"]} == {"cam10"}
        assert "cam09" not in (tmp_path / "head-B.log").read_text()
    finally:
        stop_all([head, router])


def _logs(workdir: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(workdir.glob("*.log")))

