"""A node given a camera that is not there says so in one line and exits 2, having announced nothing.

`labnode run` opens every camera's source before it opens a zenoh session, declares a token or a
queryable, or logs "node serving" (a device that fails later is retried; one never there is the
user's to fix, and systemd's Restart=on-failure tries again). Every kind of source: a FireWire GUID,
a V4L2 device, a GenICam device id, a video file missing, unreadable or without a decodable frame."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from camnet import protocol as P
from labnode import synthetic as S
from tests.support.net import endpoint, free_port
from tests.support.processes import run_module

ROOM = "refuse"


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> dict[str, Path]:
    """A good recording, and files made from it that no decoder can use."""
    d = tmp_path_factory.mktemp("refuse-videos")
    good = d / "good.avi"
    S.write_video(good, n_frames=10, fps=30.0, empty_frames=2)
    data = good.read_bytes()
    (d / "random.avi").write_bytes(bytes(range(256)) * 80)
    (d / "cut-header.avi").write_bytes(data[:3000])
    movi, idx1 = data.find(b"movi"), data.rfind(b"idx1")  # the frames sit between the two
    zeroed = bytearray(data)
    zeroed[movi + 12:idx1] = bytes(idx1 - movi - 12)
    (d / "no-frame.avi").write_bytes(bytes(zeroed))
    return {"good": good, "random": d / "random.avi", "cut-header": d / "cut-header.avi",
            "no-frame": d / "no-frame.avi", "missing": d / "missing.avi"}


class Watch:
    """A zenoh peer the node is told to connect to: every liveliness token and every peer it saw."""

    def __init__(self, session):
        self.session, self.tokens, self.peers = session, [], set()
        self._sub = session.liveliness().declare_subscriber(P.liveliness_wildcard(ROOM),
                                                            lambda s: self.tokens.append(str(s.key_expr)))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(0.005):
            self.peers.update(str(z) for z in self.session.info.peers_zid())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._sub.undeclare()


def _refused(client_session, *args: str) -> tuple[str, Watch]:
    """Run `labnode run ... --connect <a watching peer>`; its one stderr line after exit 2."""
    port = free_port()
    watch = Watch(client_session([], listen=[endpoint(port)]))
    run = run_module("labnode", "run", *args, "--room", ROOM, "--connect", endpoint(port), timeout=60)
    watch.close()
    lines = run.stderr.splitlines()
    assert run.returncode == 2, run.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stderr
    assert run.stdout == ""
    return lines[0], watch


def _assert_nothing_announced(watch: Watch) -> None:
    assert watch.tokens == [] and watch.peers == set()  # no token, and no session ever reached the peer


@pytest.mark.parametrize("source, named", [
    ("dc1394:guid=0x1", "dc1394:guid=0x1"),
    ("v4l2:/dev/video-camnet-absent", "/dev/video-camnet-absent: no such device"),
])
def test_a_device_that_is_not_there_is_one_line_and_exit_2(client_session, source, named):
    line, watch = _refused(client_session, "--camera", "cam01", "--source", source)
    assert line.startswith("error: --source: camera cam01: ") and named in line, line
    _assert_nothing_announced(watch)


def test_a_genicam_device_that_is_not_there_is_one_line_and_exit_2(aravis, client_session):
    line, watch = _refused(client_session, "--camera", "gige1", "--source", "aravis:camnet-absent-camera")
    assert line.startswith("error: --source: camera gige1: aravis:camnet-absent-camera: "), line
    _assert_nothing_announced(watch)


@pytest.mark.parametrize("kind, reason", [
    ("missing", "no such video file"),
    ("random", "OpenCV cannot open this video"),
    ("cut-header", "OpenCV cannot open this video"),
    ("no-frame", "no frame could be decoded"),
])
def test_a_video_file_missing_or_undecodable_is_one_line_and_exit_2(videos, client_session, kind, reason):
    line, watch = _refused(client_session, "--camera", "cam01", "--source", f"file:{videos[kind]}")
    assert line == f"error: --source: camera cam01: {videos[kind]}: {reason}", line
    _assert_nothing_announced(watch)


def test_every_camera_that_cannot_open_is_named_in_the_one_line(videos, client_session):
    """A good camera beside two that are not there: the node still refuses, naming the two."""
    line, watch = _refused(client_session, "--camera", "ok", "--source", f"file:{videos['good']}",
                           "--camera", "c2", "--source", f"file:{videos['missing']}",
                           "--camera", "c3", "--source", "v4l2:/dev/video-camnet-absent")
    assert "camera c2: " in line and "camera c3: " in line and "camera ok" not in line, line
    _assert_nothing_announced(watch)


def test_from_node_toml_the_line_names_the_file(videos, tmp_path, client_session):
    cfg = tmp_path / "node.toml"
    cfg.write_text(f'[[camera]]\nid = "cam01"\nsource = "file:{videos["missing"]}"\n')
    line, watch = _refused(client_session, "--config", str(cfg))
    assert line == f"error: {cfg}: camera cam01: {videos['missing']}: no such video file", line
    _assert_nothing_announced(watch)


def test_a_source_that_opens_is_served_to_its_end(videos):
    """The source opened before the announcement is the one served: every frame of the file."""
    import json

    run = run_module("labnode", "run", "--camera", "cam01", "--source", f"file:{videos['good']}", "--no-pace",
                     "--room", ROOM, "--listen", endpoint(free_port()), "--stats", timeout=60)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["cam01"]["frames"] == 10
    assert run.stderr.index("opened file:") < run.stderr.index("node serving"), run.stderr
