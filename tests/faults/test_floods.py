"""Floods from a local process (issue 24): hundreds of junk liveliness tokens at a real head, and a
query storm at a real node, each from a second zenoh peer on 127.0.0.1. The head keeps its tick
rate and its memory, the node its frame rate, and each says it once, not once per token or query."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from camnet import protocol as P
from camnet.network import zenoh_config
from labnode.serving import MAX_QUERIES_PER_S

from tests.support.net import free_port
from tests.support.processes import python_env, reap, start_logged
from tests.support.wait import wait_until

from .conftest import CAMERAS, DEMO, RATE, REPO

MIN_RATE = 0.6 * RATE  # estimates (or frames) /s a loaded 2-core machine must still deliver
JUNK_NODES, JUNK_ROOMS, JUNK_HEADS = 400, 50, 50  # tokens per round
ROUNDS = 3
RSS_GROWTH_MB = 8.0  # from the first round's end to the last's: the tables are capped, not per token


def rss_mb(pid: int) -> float:
    return int(re.search(r"VmRSS:\s+(\d+)", Path(f"/proc/{pid}/status").read_text()).group(1)) / 1024


def _declare_junk(liveliness, room: str, round_: int) -> list:
    tokens = [liveliness.declare_token(P.liveliness_key(room, f"junk{round_}x{i}")) for i in range(JUNK_NODES)]
    tokens += [liveliness.declare_token(P.liveliness_key(f"elsewhere{round_}x{i}", CAMERAS[0]))
               for i in range(JUNK_ROOMS)]
    tokens += [liveliness.declare_token(P.head_key(room, f"junkhead{round_}x{i}")) for i in range(JUNK_HEADS)]
    return tokens


def test_hundreds_of_junk_tokens_are_said_once_and_the_head_keeps_its_rate_and_memory(lab):
    lab.head("--rate", RATE)
    for c in CAMERAS[:2]:
        lab.node(c)
    lab.wait_estimates(10)
    head_pid = lab.heads[0].pid
    t0 = time.monotonic()
    rates, rss = [], []
    for round_ in range(ROUNDS):
        tokens = _declare_junk(lab.client.liveliness(), lab.room, round_)
        rates.append(lab.rate(2.0))  # while the junk is alive
        for token in tokens:
            token.undeclare()
        time.sleep(0.5)
        rss.append(rss_mb(head_pid))
    assert min(rates) >= MIN_RATE, rates
    assert rss[-1] - rss[0] <= RSS_GROWTH_MB, f"head RSS by round (MB): {rss}"
    asked = {c for e in lab.since(t0) for c in e.cameras_asked}
    assert asked <= set(CAMERAS[:2])
    assert lab.stop_head() == 0

    log = lab.log()
    not_in_scene = [line for line in log.splitlines() if "not in the scene" in line]
    assert len(not_in_scene) <= 3, not_in_scene  # the first id by name, then the rest in one line per 10 s
    assert "node junk0x0 is alive but not in the scene" in not_in_scene[0]
    assert any(re.search(r"\d+ more tokens of nodes alive .* not in the scene \(junk0x1, ", line)
               for line in not_in_scene)
    assert sum(f"{JUNK_NODES * ROUNDS - 1} more" in line or "more tokens of nodes" in line
               for line in not_in_scene) <= 2
    assert len([line for line in log.splitlines() if "is alive in room 'elsewhere" in line]) == 1
    assert len([line for line in log.splitlines() if "alive in other rooms (elsewhere" in line]) <= 2
    assert log.count("another cluster head serves room") == 1
    assert log.count("more tokens of other cluster heads") <= 2
    # 4 kinds (not in the scene, another room, another head, a head gone): each named once, then told
    # in one line per 10 s (the 3 rounds fit in two windows), whatever the number of tokens
    assert len([line for line in log.splitlines() if "junk" in line and "health:" not in line]) <= 4 * 3
    summary = json.loads((lab.tmp / "head.json").read_text())
    assert summary["link"]["malformed_by_reason"]["node not in scene"] >= JUNK_NODES * ROUNDS  # counted, not told
    assert summary["failed_ticks"] == 0


def _node(tmp: Path, connect: str, listen: str) -> subprocess.Popen:
    return start_logged("labnode", "run", "--camera", CAMERAS[0], "--source", f"file:{DEMO / 'cam01.avi'}", "--loop",
                        "--room", "storm", "--connect", connect, "--listen", listen, "--stats",
                        log=tmp / "node.log")


def test_a_query_storm_at_a_node_leaves_its_frame_rate_and_is_said_once(tmp_path):
    import zenoh

    if not (DEMO / "cam01.avi").is_file():
        pytest.skip("recordings/demo is not in this checkout")
    head_ep, node_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    stamps: list[float] = []
    session = zenoh.open(zenoh_config(listen=[head_ep]))
    sub = session.declare_subscriber(P.measurement_key("storm", CAMERAS[0]), lambda s: stamps.append(time.monotonic()))
    node = _node(tmp_path, head_ep, node_ep)
    started = time.monotonic()

    def rate(seconds: float) -> float:
        n = len(stamps)
        time.sleep(seconds)
        return (len(stamps) - n) / seconds

    try:
        wait_until(lambda: len(stamps) >= 15, 60, 0.1, "the node's first second of measurements", [node])
        storm = subprocess.Popen([sys.executable, "-m", "tests.faults.storm_peer", node_ep, "storm", CAMERAS[0], "6"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=python_env(), cwd=REPO)
        time.sleep(1.0)
        rss_start = rss_mb(node.pid)
        during = rate(4.0)
        rss_end = rss_mb(node.pid)
        out, err = storm.communicate(timeout=60)
        assert storm.returncode == 0, err[-2000:]
        after = rate(2.0)
    finally:
        reap([node])
        ran_s = time.monotonic() - started
        sub.undeclare()
        session.close()
    counts = json.loads(out.strip().splitlines()[-1])
    log = (tmp_path / "node.log").read_text()
    stats = json.loads(log[log.index("{"):])[CAMERAS[0]]
    assert during >= MIN_RATE and after >= MIN_RATE, (during, after)
    assert rss_end - rss_start <= RSS_GROWTH_MB, (rss_start, rss_end)
    received = stats["queries"] + stats["info_queries"] + stats["clock_queries"]
    assert received >= 1000 and stats["malformed_queries"] >= 100, stats  # the storm did reach the node
    assert counts["answers"] > 0  # the node kept answering
    answered = received - stats["refused_queries"]
    assert answered <= MAX_QUERIES_PER_S * (ran_s + 1), (answered, ran_s)  # bounded, however fast the storm
    refused_lines = [line for line in log.splitlines() if "queries/s: the excess is not answered" in line]
    assert len(refused_lines) == (1 if stats["refused_queries"] else 0), refused_lines
    warnings = [line for line in log.splitlines() if "WARNING" in line]
    assert len(warnings) <= 2, warnings  # the malformed queries said once (and any excess once)
    assert "Traceback" not in log and node.returncode == 0
