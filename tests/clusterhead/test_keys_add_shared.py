"""`clusterhead keys add --camera ID --room HOME --shared-with ROOM`, in a real process: a camera shared
with another room, new or already the lab's, ends in lab.json exactly as `keys init` puts a scene's
`room = "A"` camera (its home's `cameras`, the other room's `shared`), so the rules let the other
room's head read that camera and nothing more of its home room, and the camera still speaks only
under its home room's keys. Mistakes are one line naming the flag."""

from __future__ import annotations

import json
from pathlib import Path

from camnet import protocol as P
from camnet.access import lab_access_control, read_lab_rooms

from .test_keys_command import keys
from .test_keys_shared import scene


def _two_rooms(tmp_path: Path, name: str = "lab-keys") -> Path:
    a = scene(tmp_path, "A", ("cam01", "cam02"))
    b = scene(tmp_path, "B", ("cam09",))
    out = tmp_path / name
    r = keys("init", "--scene", str(a), "--scene", str(b), "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _rules(folder: Path) -> dict[str, set[str]]:
    return {rule["id"]: set(rule["key_exprs"]) for rule in lab_access_control(read_lab_rooms(folder))["rules"]}


def test_sharing_a_camera_the_lab_has_writes_what_keys_init_writes(tmp_path):
    out = _two_rooms(tmp_path)
    cert = (out / "cam02.pem").read_bytes()
    r = keys("add", "--keys", str(out), "--camera", "cam02", "--room", "A", "--shared-with", "B")
    assert r.returncode == 0, r.stderr
    assert "shared with room B" in r.stdout and "identity unchanged" in r.stdout
    assert (out / "cam02.pem").read_bytes() == cert  # the camera PC's identity still holds
    # the same lab.json as keys init with room B's scene sharing cam02
    init = tmp_path / "init-keys"
    a = scene(tmp_path, "A", ("cam01", "cam02"))
    b = scene(tmp_path, "B", ("cam02", "cam09"), {"cam02": "A"})
    assert keys("init", "--scene", str(a), "--scene", str(b), "--out", str(init)).returncode == 0
    assert json.loads((out / "lab.json").read_text()) == json.loads((init / "lab.json").read_text())
    rules = _rules(out)
    assert rules["head-B-sends"] == {P.room_keys("B"), P.node_keys("A", "cam02"), P.liveliness_key("A", "cam02")}
    assert rules["head-A-sends"] == {P.room_keys("A")}
    assert rules["camera-cam02-sends"] == {P.node_keys("A", "cam02"), P.liveliness_key("A", "cam02")}
    assert rules["to-head-B"] == rules["head-B-sends"]  # answers reach B's head for cam02 only, not cam01


def test_a_new_camera_shared_with_another_room_gets_its_identity_and_exact_rules(tmp_path):
    out = _two_rooms(tmp_path)
    r = keys("add", "--keys", str(out), "--camera", "cam17", "--room", "B", "--shared-with", "A")
    assert r.returncode == 0, r.stderr
    assert (out / "cam17.pem").is_file() and (out / "cam17.key").is_file()
    rooms = {m["room"]: m for m in json.loads((out / "lab.json").read_text())["rooms"]}
    assert rooms["B"]["cameras"] == ["cam09", "cam17"] and rooms["A"]["shared"] == ["cam17"]
    assert "cam17" not in rooms["A"]["cameras"] and "shared" not in rooms["B"]
    rules = _rules(out)
    assert rules["camera-cam17-sends"] == {P.node_keys("B", "cam17"), P.liveliness_key("B", "cam17")}
    assert rules["head-A-sends"] == {P.room_keys("A"), P.node_keys("B", "cam17"), P.liveliness_key("B", "cam17")}
    assert rules["head-B-sends"] == {P.room_keys("B")}
    again = keys("add", "--keys", str(out), "--camera", "cam17", "--room", "B", "--shared-with", "A")
    assert again.returncode == 0 and json.loads((out / "lab.json").read_text())["rooms"][0]["shared"] == ["cam17"]


def test_mistakes_are_one_line_and_change_nothing(tmp_path):
    out = _two_rooms(tmp_path)
    before = (out / "lab.json").read_text()
    for args, needle in [
        (["--camera", "cam02", "--room", "B"],
         "--room: camera 'cam02' lives in room 'A': to let the head of room 'B' query it too, give --room A "
         "--shared-with B"),
        (["--camera", "cam02", "--room", "A", "--shared-with", "A"], "it is not shared with its own room"),
        (["--camera", "cam18", "--room", "A", "--shared-with", "C"], "the lab has no room 'C' (its rooms: A, B)"),
        (["--observer", "viewer", "--shared-with", "B"], "--shared-with: only a camera is shared"),
    ]:
        r = keys("add", "--keys", str(out), *args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, (args, r.stderr)
    assert (out / "lab.json").read_text() == before and not (out / "cam18.pem").exists()
    one = tmp_path / "one-room"
    assert keys("init", "--scene", str(scene(tmp_path, "A", ("cam01",))), "--out", str(one)).returncode == 0
    r = keys("add", "--keys", str(one), "--camera", "cam05", "--shared-with", "B")
    assert r.returncode == 2 and "--shared-with: a one-room lab has no other room" in r.stderr
