"""`clusterhead keys`: a lab's keys from a scene, in a real process."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "docs" / "examples" / "paper-fig9.toml"


def keys(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "clusterhead.cli", "keys", *args], capture_output=True, text=True,
                          timeout=120, cwd=REPO)


def test_init_show_and_add(tmp_path):
    out = tmp_path / "lab-keys"
    r = keys("init", "--scene", str(SCENE), "--out", str(out), "--observer", "viewer")
    assert r.returncode == 0, r.stderr
    assert "18 identities" in r.stdout  # the head, 16 cameras, one observer
    assert stat.S_IMODE((out / "cam07.key").stat().st_mode) == 0o600
    shown = json.loads(keys("show", "--keys", str(out), "--json").stdout)
    roles = {i["name"]: (i["role"], i["status"]) for i in shown["identities"]}
    assert roles["head"] == ("head", "ok") and roles["cam07"] == ("camera", "ok") and roles["viewer"] == ("observer", "ok")
    r = keys("add", "--keys", str(out), "--camera", "cam17")
    assert r.returncode == 0, r.stderr
    assert "cam17" in json.loads((out / "lab.json").read_text())["cameras"]
    r = keys("init", "--scene", str(SCENE), "--out", str(out))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "already holds a lab CA" in r.stderr


def test_bad_input_is_one_line(tmp_path):
    r = keys("init", "--scene", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "k"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "missing.toml" in r.stderr
    r = keys("show", "--keys", str(tmp_path))
    assert r.returncode == 2 and "clusterhead keys init" in r.stderr and "Traceback" not in r.stderr
    r = keys("add", "--keys", str(tmp_path), "--camera", "bad/name")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_a_lab_of_two_rooms_with_a_router(tmp_path):
    room_b = tmp_path / "b.toml"
    text = SCENE.read_text().replace('name = "paper-fig9"', 'name = "roomB"')
    room_b.write_text(text.replace('id = "cam', 'id = "b'))
    out = tmp_path / "lab-keys"
    r = keys("init", "--scene", str(SCENE), "--scene", str(room_b), "--router", "r1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    lab = json.loads((out / "lab.json").read_text())
    assert [room["room"] for room in lab["rooms"]] == ["paper-fig9", "roomB"] and lab["routers"] == ["r1"]
    shown = {i["name"]: i["role"] for i in json.loads(keys("show", "--keys", str(out), "--json").stdout)["identities"]}
    assert shown["r1"] == "router" and shown["head-roomB"] == "head" and shown["b01"] == "camera"
    r = keys("add", "--keys", str(out), "--camera", "b17")
    assert r.returncode == 2 and "--room" in r.stderr
    assert keys("add", "--keys", str(out), "--camera", "b17", "--room", "roomB").returncode == 0
    assert "b17" in json.loads((out / "lab.json").read_text())["rooms"][1]["cameras"]
