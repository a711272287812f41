"""Odd but valid input (issue 24), on real processes: a room of one camera, k larger than the
cameras, names with characters that mean something in zenoh key expressions, an empty session.

The rule for k, the same in every command: a k the user gave (a flag, or the scene's [selection]
k) larger than the scene's cameras is one line naming where it came from, exit 2; a default is
clamped to the cameras there are (run's 3, replay's and simulate's 2-7); at run time, fewer
candidates than k are all asked, and the candidates line says so. A name is what
`camnet.wirefields.validate_name` accepts, refused elsewhere in one line naming the flag or the
file and its key."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from camnet.scene import load_scene, save_scene
from recordings.session import SessionWriter

from tests.support.net import free_port
from tests.support.processes import python_env, start_logged

from .conftest import CAMERAS, DEMO, RATE, REPO, Lab

MIN_RATE = 0.6 * RATE
pytestmark = pytest.mark.skipif(not (DEMO / "session.toml").is_file(), reason="recordings/demo is not in this checkout")


def _scene(tmp: Path, cameras: tuple[str, ...], k: int | None = None, name: str = "room.toml") -> Path:
    base = load_scene(DEMO / "scene.toml")
    scene = dataclasses.replace(base, cameras=tuple(c for c in base.cameras if c.id in cameras),
                                selection=dataclasses.replace(base.selection, k=k))
    path = tmp / name
    save_scene(scene, path)
    return path


def _run(module: str, *args, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=python_env(), cwd=REPO)


def _head(lab, *args) -> None:
    """`clusterhead run` of `lab.scene` without the lab's own --k (its default is what is tried)."""
    p = start_logged("clusterhead.cli", "run", "--scene", lab.scene, "--listen", lab.endpoint, "--rate", RATE,
                     "--summary-json", lab.tmp / "head.json", *args, log=lab.tmp / "head.log")
    lab.heads.append(p)
    lab.procs.append(p)


def _one_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, (proc.returncode, proc.stderr[-2000:])
    assert lines[0].startswith("error: ") and "Traceback" not in proc.stderr
    return lines[0]


# ---------------------------------------------------------------------------- one camera, and k


def test_a_room_of_one_camera_runs_live_with_k_defaulting_to_it(lab, tmp_path):
    lab.scene = _scene(tmp_path, CAMERAS[:1])  # no [selection] k: run's default 3 becomes the one camera
    _head(lab)
    lab.node(CAMERAS[0])
    lab.wait_estimates(10)
    t = time.monotonic()
    assert lab.rate(2.0) >= MIN_RATE
    assert all(e.cameras_asked == (CAMERAS[0],) for e in lab.since(t))
    assert lab.stop_head() == 0
    assert re.search(rf"candidates: {CAMERAS[0]}$", lab.log(), re.M) and "fewer than k" not in lab.log()


def test_fewer_candidates_than_k_are_all_asked_and_the_head_says_so(lab, tmp_path):
    lab.scene = _scene(tmp_path, CAMERAS, k=3)
    _head(lab)  # k = 3, the scene's
    for c in CAMERAS[:2]:
        lab.node(c)
    lab.wait_estimates(10)
    line = lab.wait_log(r"candidates: cam01, cam05 \(fewer than k = 3: every one is asked\)")
    assert line
    t = time.monotonic()
    assert lab.rate(2.0) >= MIN_RATE
    assert all(set(e.cameras_asked) == set(CAMERAS[:2]) for e in lab.since(t))
    assert lab.stop_head() == 0


def test_a_k_given_larger_than_the_cameras_is_the_same_line_in_run_and_select(tmp_path):
    scene = _scene(tmp_path, CAMERAS)
    run = _one_line(_run("clusterhead.cli", "run", "--scene", scene, "--k", "5",
                         "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "1"))
    select = _one_line(_run("clusterhead.cli", "select", scene, "-k", "5"))
    assert run == f"error: --k: k = 5 is larger than the number of cameras (3) in {scene}"
    assert select == f"error: -k: k = 5 is larger than the number of cameras (3) in {scene}"
    in_file = _scene(tmp_path, CAMERAS[:2], name="two.toml")
    in_file.write_text(in_file.read_text().replace("[selection]", "[selection]\nk = 3", 1))
    for proc in (_run("clusterhead.cli", "select", in_file),
                 _run("clusterhead.cli", "run", "--scene", in_file, "--listen", f"tcp/127.0.0.1:{free_port()}")):
        assert _one_line(proc) == (f"error: {in_file}: selection.k: k = 3 is larger than the number of cameras (2)")


def test_defaults_are_clamped_to_a_small_scene(tmp_path):
    """run's default k (3) with two cameras: it runs, asking both; simulate's default 2-7: 2 only."""
    scene = _scene(tmp_path, CAMERAS[:2])
    run = _run("clusterhead.cli", "run", "--scene", scene, "--listen", f"tcp/127.0.0.1:{free_port()}",
               "--duration", "1")
    assert run.returncode == 0, run.stderr[-2000:]
    sim = _run("clusterhead.cli", "simulate", "--scene", scene, "--drops", "2", "--scenes", "1")
    assert sim.returncode == 0, sim.stderr[-2000:]
    assert re.search(r"^ 2 ", sim.stdout, re.M) and not re.search(r"^ 3 ", sim.stdout, re.M)


# ---------------------------------------------------------------------------- names

BAD_NAMES = ["cam*1", "cam$1", "cam/1", "cam#1", "cam?1", "cam 1", "cämera", "cam1\n", "**"]


def _toml_string(name: str) -> str:
    return name.replace("\n", "\\n")


def _entry_points(tmp: Path, name: str) -> list[tuple[list[str], str, str]]:
    """(module and argv, what the line starts with after `error: `, the field) for one bad name."""
    video = f"file:{DEMO / 'cam01.avi'}"
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    scene_text = (DEMO / "scene.toml").read_text()
    bad_room = tmp / "bad-room.toml"
    bad_room.write_text(scene_text.replace('name = "paper-fig9"', f'name = "{_toml_string(name)}"', 1))
    bad_camera = tmp / "bad-camera.toml"
    bad_camera.write_text(scene_text.replace('id = "cam01"', f'id = "{_toml_string(name)}"', 1))
    node_room = tmp / "node-room.toml"
    node_room.write_text(f'room = "{_toml_string(name)}"\n[[camera]]\nid = "cam01"\nsource = "{video}"\n')
    session = tmp / "session"  # its session.toml and scene only: the ids are read before the videos
    session.mkdir()
    (session / "scene.toml").write_text(scene_text)
    (session / "session.toml").write_text((DEMO / "session.toml").read_text().replace(
        'id = "cam01"', f'id = "{_toml_string(name)}"', 1))
    node_camera = tmp / "node-camera.toml"
    node_camera.write_text(f'room = "lab"\n[[camera]]\nid = "{_toml_string(name)}"\nsource = "{video}"\n')
    return [
        (["labnode", "run", "--camera", "c1", "--source", video, "--room", name, *listen], "--room: room "),
        (["labnode", "run", "--camera", name, "--source", video, *listen], "--camera: camera id "),
        (["labnode", "run", "--config", str(node_room), *listen], f"{node_room}: room: room "),
        (["labnode", "run", "--config", str(node_camera), *listen], f"{node_camera}: camera[0].id: camera id "),
        (["labnode", "query", "--camera", name, "--connect", f"tcp/127.0.0.1:{free_port()}"], "--camera: camera id "),
        (["clusterhead.cli", "run", "--scene", str(bad_room), *listen], f"{bad_room}: room.name: room name "),
        (["clusterhead.cli", "select", str(bad_camera), "-k", "2"], f"{bad_camera}: cameras[0].id: camera id "),
        (["clusterhead.cli", "replay", str(session)], f"{session / 'session.toml'}: cameras[0].id: camera id "),
        (["clusterhead.cli", "keys", "add", "--keys", str(tmp / "keys"), "--camera", name], "--camera: identity "),
    ]


@pytest.fixture(scope="module")
def keys_folder(tmp_path_factory) -> Path:
    from camnet.keys import Lab, init_lab

    folder = tmp_path_factory.mktemp("keys") / "keys"
    init_lab(folder, Lab("lab", ("cam01",)))
    return folder


@pytest.mark.parametrize("name", BAD_NAMES, ids=lambda n: repr(n))
def test_a_name_zenoh_cannot_hold_is_refused_alike_by_every_entry_point(name, tmp_path, keys_folder):
    """Every entry point in one line naming its flag, or its file and key, with the name as given
    (repr: a newline shows); run as real processes, all at once."""
    (tmp_path / "keys").symlink_to(keys_folder)
    cases = _entry_points(tmp_path, name)
    procs = [subprocess.Popen([sys.executable, "-m", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=python_env(), cwd=REPO) for argv, _ in cases]
    for (argv, start), proc in zip(cases, procs):
        _, err = proc.communicate(timeout=120)
        line = _one_line(subprocess.CompletedProcess(argv, proc.returncode, "", err))
        assert line.startswith(f"error: {start}"), (argv, line)
        assert repr(name) in line and "must be 1-64 characters of letters, digits" in line, line


def test_a_name_of_the_allowed_characters_works_end_to_end(tmp_path):
    """Dots, dashes and underscores are zenoh-safe: a room named with them runs live."""
    scene = load_scene(DEMO / "scene.toml")
    path = tmp_path / "odd.toml"
    save_scene(dataclasses.replace(scene, room=dataclasses.replace(scene.room, name="Lab_2.north-side")), path)
    odd = Lab(tmp_path, scene=path)
    try:
        odd.head("--rate", RATE)
        for c in CAMERAS[:2]:
            odd.node(c)
        odd.wait_estimates(10)
        assert odd.estimates[-1][1].room == "Lab_2.north-side"
        assert odd.stop_head() == 0
    finally:
        odd.close()


# ---------------------------------------------------------------------------- an empty session


@pytest.fixture(scope="module")
def empty_sessions(tmp_path_factory) -> dict[str, Path]:
    out = {}
    for kind in ("placements", "calibration"):
        folder = tmp_path_factory.mktemp("empty") / kind
        SessionWriter(folder, fps=RATE, kind=kind, scene=DEMO / "scene.toml",
                      cameras={c: (320, 240) for c in CAMERAS}).close()
        out[kind] = folder
    return out


def test_an_empty_session_is_one_line_for_replay_and_calibration(empty_sessions):
    placements, calibration = empty_sessions["placements"], empty_sessions["calibration"]
    runs = {"replay": _run("clusterhead.cli", "replay", placements, "--trials", "1"),
            "pose": _run("calibration.cli", "pose", "--scene", DEMO / "scene.toml", calibration, "--dry-run"),
            "noise": _run("calibration.cli", "noise", "--scene", DEMO / "scene.toml", calibration, "--dry-run")}
    for what, proc in runs.items():
        line = _one_line(proc)
        folder = placements if what == "replay" else calibration
        assert line.startswith(f"error: {folder}: cameras: holds no frame"), (what, line)


def test_a_node_given_an_empty_video_stops_in_one_line_exit_2(empty_sessions):
    video = empty_sessions["placements"] / "cam01.avi"
    started = time.monotonic()
    proc = _run("labnode", "run", "--camera", "cam01", "--source", f"file:{video}", "--room", "lab",
                "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "60")
    assert time.monotonic() - started < 30  # not retried for ever
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: --source: camera cam01: ") and f"{video}: no frame could be decoded" in last
    assert "Traceback" not in proc.stderr
