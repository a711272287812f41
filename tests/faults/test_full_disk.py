"""A disk that fills while a camera records, while a node logs its measurements, and while the head
saves its Rerun file: a real small tmpfs (mounted for the test; skipped where mounting is refused),
real processes. A recording stops, a side record stops and its process goes on (docs/recordings.md,
docs/labnode.md, docs/clusterhead.md):

- `labnode record` stops cleanly (a recording is what it is for): exit 1, one line naming the
  session folder and "disk full", and the session is complete and opens with every frame it lists;
- a node's measurement log stops (a side record): one error line naming the log and "disk full",
  the camera goes on serving, the log opens and ends at a whole line;
- the head's `--rerun save:FILE.rrd` stops (a side record): the head goes on estimating, one error
  line naming the file and "disk full"; the file is kept at FILE.rrd, opens in `rerun rrd print`,
  and passes `rerun rrd verify` once completed (in place when that fits, else where there is room,
  as the line says)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from clusterhead.offline.nodes import node_toml
from labnode.mlog import read_log
from recordings.session import iter_frames, load_session
from tests.support.wait import wait_until

from .conftest import CAMERAS, DEMO, RATE, REPO

MIN_RATE = 0.6 * RATE  # estimates/s a loaded 2-core machine must still deliver


@pytest.fixture
def small_disk(tmp_path):
    """A mount of tmpfs; `small_disk(size)` gives its folder (unmounted at the end)."""
    mounts: list[Path] = []

    def mount(size: str) -> Path:
        where = tmp_path / f"disk{len(mounts)}"
        where.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a {size} tmpfs to fill (root is needed): {proc.stderr.strip()}")
        mounts.append(where)
        return where

    yield mount
    for where in mounts:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def is_full(folder: Path) -> bool:
    return os.statvfs(folder).f_bavail == 0


def leave_free(folder: Path, free_bytes: int) -> None:
    """Fill `folder`'s disk until about `free_bytes` are left."""
    st = os.statvfs(folder)
    fill = st.f_bavail * st.f_frsize - free_bytes
    if fill > 0:
        (folder / "filler").write_bytes(b"\0" * fill)


def test_a_recording_that_fills_its_disk_stops_cleanly_and_the_session_opens(small_disk):
    disk = small_disk("1m")
    out = disk / "rec"
    cmd = [sys.executable, "-m", "labnode", "record", "--out", str(out)]
    for cid in CAMERAS[:2]:  # paced at 300 fps: quick, and both cameras get their share of the disk
        cmd += ["--camera", cid, "--source", f"file:{DEMO / f'{cid}.avi'}?fps=300"]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 1, r.stderr
    assert len(lines) == 1 and str(out) in lines[0] and "disk full" in lines[0], lines
    s = load_session(out)
    assert s.status == "complete" and s.end_reason.startswith("disk full")
    for cam in s.cameras:
        assert cam.n_frames >= 5
        frames = list(iter_frames(s, cam.camera_id, 0, cam.n_frames))
        assert len(frames) == cam.n_frames  # every frame the session lists decodes
    assert sorted(p.name for p in out.iterdir()) == sorted(  # the room held for closing is given back
        ["session.toml"] + [f"{c}.{x}" for c in CAMERAS[:2] for x in ("avi", "timestamps.txt")])


def test_a_measurement_log_that_fills_its_disk_stops_and_the_camera_goes_on(lab, small_disk):
    disk = small_disk("200k")
    leave_free(disk, 24 * 1024)  # about 80 measurements: 5 s at 15 fps
    cid = CAMERAS[0]
    cfg = lab.tmp / f"node-{cid}.toml"
    cfg.write_text(node_toml(lab.room, cid, DEMO / f"{cid}.avi", DEMO / f"{cid}.background.jpg", lab.endpoint,
                             RATE, 64, log_measurements=disk))
    lab.head("--rate", RATE, "--k", "1")
    lab.node(cid, config=cfg)
    line = lab.wait_log(r".*disk full.*", name=f"node-{cid}", timeout=60)
    assert str(disk / f"{cid}.jsonl") in line and "the camera goes on serving" in line
    t = time.monotonic()
    assert lab.rate(2.0) >= MIN_RATE
    assert sum(cid in e.cameras_seen for e in lab.since(t)) >= MIN_RATE  # the camera still sees, and answers
    assert lab.nodes[cid].poll() is None
    assert lab.stop_head() == 0
    lab.nodes[cid].terminate()
    lab.nodes[cid].wait(15)
    assert lab.log(f"node-{cid}").count("disk full") == 1
    logged = read_log(disk / f"{cid}.jsonl")
    assert logged.skipped == 0 and logged.info is not None and len(logged.measurements) >= 10
    assert (disk / f"{cid}.jsonl").read_bytes().endswith(b"\n")  # ends at a whole line
    indices = [m.frame_index for m in logged.measurements]
    assert indices == sorted(indices)


def test_the_heads_rerun_file_on_a_full_disk_stops_and_the_head_goes_on(lab, small_disk):
    from clusterhead.views.viz import rerun_cli, verify_rrd

    disk = small_disk("200k")
    target = disk / "run.rrd"
    lab.head("--rate", RATE, "--rerun", f"save:{target}")
    for c in CAMERAS[:2]:
        lab.node(c)
    lab.wait_estimates(5)
    wait_until(lambda: is_full(disk), 60, 0.2, "the head's Rerun file to fill its disk")
    time.sleep(1.0)
    assert lab.rate(2.0) >= MIN_RATE  # estimating without its file
    assert lab.heads[0].poll() is None
    assert lab.stop_head() == 0
    log = lab.log()
    ours = [ln for ln in log.splitlines() if "clusterhead ERROR" in ln]
    assert len(ours) == 1 and f"{target}: disk full" in ours[0] and "head went on" in ours[0], ours
    assert "Traceback" not in log
    assert sorted(p.name for p in disk.iterdir()) == ["run.rrd"]  # no .partial left
    printed = subprocess.run([rerun_cli(), "rrd", "print", str(target)], capture_output=True, text=True, timeout=60)
    assert printed.returncode == 0 and "/map/room/estimate" in printed.stdout + printed.stderr
    if "completed: rerun rrd verify passes" in ours[0]:
        whole = target
    else:  # completed where there is room, as the line says
        whole = lab.tmp / "whole.rrd"
        assert f"`rerun rrd merge {target} -o OTHER.rrd`" in ours[0]
        subprocess.run([rerun_cli(), "rrd", "merge", str(target), "-o", str(whole)], capture_output=True, timeout=60,
                       check=True)
    ok, out = verify_rrd(whole)
    assert ok, out
