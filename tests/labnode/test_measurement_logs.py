"""Measurement logs: a real node logs what it publishes, `labnode replay-measurements` serves the
log again, and a real zenoh peer gets the same measurements, bit for bit; torn lines are skipped."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from camnet import protocol as P
from camnet.network import zenoh_config
from labnode import synthetic as S
from labnode.mlog import LogError, MeasurementLogWriter, read_log
from labnode.replay import splice_timestamp
from tests.labnode.helpers import REPO, alive_cameras, get_one
from tests.support.net import endpoint, free_port
from tests.support.wait import wait_until

ROOM = "logs"


@pytest.fixture(scope="module")
def logged(tmp_path_factory) -> tuple[Path, list[bytes]]:
    """A live node's log of two cameras (one file each) and what a peer received live meanwhile."""
    tmp = tmp_path_factory.mktemp("mlog")
    video = tmp / "v.avi"
    S.write_video(video, n_frames=40, fps=30.0, empty_frames=5)
    port = free_port()
    live: list[bytes] = []
    lock = threading.Lock()
    with zenoh.open(zenoh_config(listen=[endpoint(port)])) as peer:
        def on_sample(sample):
            with lock:
                live.append(sample.payload.to_bytes())

        sub = peer.declare_subscriber(P.measurement_wildcard(ROOM), on_sample)
        run = subprocess.run([sys.executable, "-m", "labnode", "run", "--room", ROOM, "--camera", "c1",
                              "--source", f"file:{video}", "--camera", "c2", "--source", f"file:{video}",
                              "--connect", endpoint(port), "--log-measurements", str(tmp / "logs")],
                             capture_output=True, text=True, cwd=REPO, timeout=120)
        assert run.returncode == 0, run.stderr
        time.sleep(0.3)
        sub.undeclare()
    return tmp / "logs", live


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines()


def test_the_log_holds_every_published_payload_verbatim(logged):
    folder, live = logged
    assert sorted(p.name for p in folder.iterdir()) == ["c1.jsonl", "c2.jsonl"]
    for cam in ("c1", "c2"):
        lines = _lines(folder / f"{cam}.jsonl")
        first = P.decode(lines[0])
        assert isinstance(first, P.NodeInfo) and first.resolution == (640, 480)  # written when the source opened
        measurements = lines[1:]
        assert len(measurements) == 40
        assert [P.Measurement.from_bytes(b).frame_index for b in measurements] == list(range(40))
        got_live = [b for b in live if P.Measurement.from_bytes(b).camera_id == cam]
        assert got_live and set(got_live) <= set(measurements)  # what went over the wire, byte for byte


def _replay(folder: Path, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "labnode", "replay-measurements", str(folder),
                             "--listen", endpoint(port), *extra], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _collect(port: int, proc: subprocess.Popen, rooms: str = ROOM) -> tuple[list[bytes], dict]:
    got: list[bytes] = []
    answers: dict = {}
    lock = threading.Lock()
    with zenoh.open(zenoh_config(connect=[endpoint(port)])) as s:
        def on_sample(sample):
            with lock:
                got.append(sample.payload.to_bytes())

        sub = s.declare_subscriber(P.measurement_wildcard(rooms), on_sample)
        wait_until(lambda: alive_cameras(s, rooms) == {"c1", "c2"}, timeout=30, what="both replayed tokens")
        wait_until(lambda: len(got) >= 10, timeout=30, what="replayed measurements")
        answers["latest"] = get_one(s, P.query_key(rooms, "c1"))[0]
        answers["info"] = get_one(s, P.info_key(rooms, "c1"))[0]
        answers["clock"] = get_one(s, P.clock_key(rooms, "c1"))[0]
        answers["bad"] = get_one(s, P.query_key(rooms, "c1"), payload=b"{nope")[1]
        answers["nearest"] = {}
        for b in list(got)[:5]:
            m = P.Measurement.from_bytes(b)
            req = P.MeasurementRequest(timestamp=m.timestamp, max_dt=0.001).to_bytes()
            answers["nearest"][b] = get_one(s, P.query_key(rooms, m.camera_id), payload=req)[0]
        answers["too_far"] = get_one(s, P.query_key(rooms, "c1"),
                                     payload=P.MeasurementRequest(timestamp=1.0, max_dt=0.01).to_bytes())[1]
        assert proc.wait(60) == 0
        wait_until(lambda: alive_cameras(s, rooms) == set(), timeout=15, what="tokens withdrawn at the end")
        sub.undeclare()
    return got, answers


def test_replay_with_kept_timestamps_gives_the_same_measurements_bit_for_bit(logged):
    folder, _ = logged
    port = free_port()
    proc = _replay(folder, port, "--keep-timestamps", "--stats")
    got, answers = _collect(port, proc)
    logged_lines = {cam: _lines(folder / f"{cam}.jsonl")[1:] for cam in ("c1", "c2")}
    for cam, lines in logged_lines.items():
        mine = [b for b in got if P.Measurement.from_bytes(b).camera_id == cam]
        assert mine == lines[-len(mine):], "the same payloads, in order (the first may precede the subscription)"
    assert answers["latest"] in logged_lines["c1"]  # asked mid-run: one of the logged payloads
    for b, answer in answers["nearest"].items():
        assert answer == b
    info = P.NodeInfo.from_bytes(answers["info"])
    assert info.camera_id == "c1" and info.resolution == (640, 480)
    assert P.ClockReply.from_bytes(answers["clock"]).receive_time == pytest.approx(time.time(), abs=30)
    assert P.ErrorReply.from_bytes(answers["bad"]).code == "bad_request"
    assert P.ErrorReply.from_bytes(answers["too_far"]).code == "too_far"
    stats = json.loads(proc.stdout.read())
    assert stats["published"] == 80 and stats["late"] == 0 and stats["shift_s"] == 0


def test_replay_by_default_shifts_every_timestamp_by_one_whole_second_constant(logged):
    folder, _ = logged
    port = free_port()
    started = time.time()
    proc = _replay(folder, port, "--speed", "2", "--room", "moved")
    got, _ = _collect(port, proc, rooms="moved")
    by_index = {(m.camera_id, m.frame_index): m for m in map(P.Measurement.from_bytes, got)}
    originals = {(m.camera_id, m.frame_index): m for cam in ("c1", "c2")
                 for m in read_log(folder / f"{cam}.jsonl").measurements}
    shifts = {by_index[k].timestamp - originals[k].timestamp for k in by_index}
    assert len(shifts) == 1 and float(next(iter(shifts))).is_integer(), shifts
    first = min(m.timestamp for m in by_index.values())
    assert started < first < started + 30  # the run happens now
    for k, m in by_index.items():
        assert m.room == "moved"
        assert {**m.to_dict(), "timestamp": 0, "room": ""} == {**originals[k].to_dict(), "timestamp": 0, "room": ""}


def test_a_torn_last_line_is_skipped_with_a_warning(tmp_path, caplog):
    writer = MeasurementLogWriter(tmp_path, "c1")
    ms = [P.Measurement(room="r", camera_id="c1", frame_index=i, timestamp=100.0 + i / 30, seen=False,
                        center_col=None, width_px=0.0, image_width=64) for i in range(3)]
    for m in ms:
        writer.write(m.to_bytes())
    writer.close()
    path = tmp_path / "c1.jsonl"
    with path.open("ab") as f:
        f.write(ms[0].to_bytes()[:37])  # a crash in the middle of a line
    got = read_log(path)
    assert got.measurements == tuple(ms) and got.skipped == 1
    assert any("skipped a torn last line" in r.getMessage() and "c1.jsonl:4" in r.getMessage()
               for r in caplog.records)
    run = subprocess.run([sys.executable, "-m", "labnode", "replay-measurements", str(path), "--speed", "50",
                          "--keep-timestamps", "--listen", endpoint(free_port())],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "skipped a torn last line" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.parametrize("content,needle", [(b"", "holds no measurement"), (b"garbage\n", "holds no measurement")])
def test_a_log_without_measurements_is_one_line_exit_2(tmp_path, content, needle):
    path = tmp_path / "c9.jsonl"
    path.write_bytes(content)
    with pytest.raises(LogError, match=needle):
        read_log(path)
    run = subprocess.run([sys.executable, "-m", "labnode", "replay-measurements", str(path),
                          "--listen", endpoint(free_port())], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in run.stderr


def test_splice_timestamp_is_what_to_bytes_writes():
    m = P.Measurement(room="r", camera_id="c", frame_index=1, timestamp=1797364141.7123148, seen=True,
                      center_col=3.25, width_px=2.0, image_width=10, occluder_runs=((5.0, 7.0),))
    for shift in (0, 1, 86400, 12345678):
        shifted = dataclasses.replace(m, timestamp=m.timestamp + shift)
        assert splice_timestamp(m.to_bytes(), m.timestamp + shift) == shifted.to_bytes()
