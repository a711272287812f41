"""`clusterhead keys init` with a scene that shares another room's camera (`room = "A"` on its
cameras entry), in a real process: lab.json lists it in that room's `shared` (not as a second
camera), so the generated rules let room B's head read it and no other camera of room A; a shared
camera whose home room is not among the scenes, or does not have it, is one line naming the key."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from camnet import protocol as P
from camnet.access import lab_access_control, read_lab_rooms
from camnet.scene import load_scene, save_scene

from .test_keys_command import keys

DEMO = Path(__file__).resolve().parents[2] / "recordings" / "demo" / "scene.toml"


def scene(tmp_path: Path, room: str, ids: tuple[str, ...], shared: dict[str, str] | None = None) -> Path:
    base = load_scene(DEMO)
    cams = tuple(replace(c, home_room=(shared or {}).get(c.id)) for c in base.cameras if c.id in ids)
    path = tmp_path / f"{room}.toml"
    save_scene(replace(base, room=replace(base.room, name=room), cameras=cams,
                       selection=replace(base.selection, k=1)), path)
    return path


def test_a_scene_s_shared_camera_becomes_its_room_s_shared_in_lab_json_and_the_rules(tmp_path):
    a = scene(tmp_path, "A", ("cam01", "cam02"))
    b = scene(tmp_path, "B", ("cam02", "cam09"), {"cam02": "A"})
    out = tmp_path / "lab-keys"
    r = keys("init", "--scene", str(a), "--scene", str(b), "--out", str(out))
    assert r.returncode == 0, r.stderr
    body = json.loads((out / "lab.json").read_text())
    assert body["rooms"] == [{"room": "A", "cameras": ["cam01", "cam02"]},
                             {"room": "B", "cameras": ["cam09"], "shared": ["cam02"]}]
    acl = lab_access_control(read_lab_rooms(out))
    rules = {rule["id"]: set(rule["key_exprs"]) for rule in acl["rules"]}
    assert rules["head-B-sends"] == {P.room_keys("B"), P.node_keys("A", "cam02"), P.liveliness_key("A", "cam02")}
    assert rules["head-A-sends"] == {P.room_keys("A")}
    assert rules["camera-cam02-sends"] == {P.node_keys("A", "cam02"), P.liveliness_key("A", "cam02")}


def test_a_shared_camera_without_its_home_room_is_one_line(tmp_path):
    a = scene(tmp_path, "A", ("cam01",))
    b = scene(tmp_path, "B", ("cam02", "cam09"), {"cam02": "A"})
    r = keys("init", "--scene", str(b), "--out", str(tmp_path / "k1"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"{b}: cameras[0].room: camera 'cam02' lives in room 'A', which none of the --scene files is" in r.stderr
    r = keys("init", "--scene", str(a), "--scene", str(b), "--out", str(tmp_path / "k2"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "cameras[0].room: camera 'cam02' lives in room 'A', but that room's scene has no camera" in r.stderr
    assert not (tmp_path / "k1").exists() and not (tmp_path / "k2").exists()
