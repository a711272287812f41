"""A query storm at one camera's endpoint (labnode.serving): past its budget the queries are counted
and left unanswered, and the storm is said once, on a real zenoh session on 127.0.0.1."""

from __future__ import annotations

import logging
import time

import zenoh

from camnet import protocol as P
from camnet.network import zenoh_config
from labnode.serving import CameraEndpoint, MeasurementRing, QueryBudget, WindowedLog

from tests.support.net import free_port


def test_the_budget_allows_a_second_s_worth_then_its_rate():
    budget = QueryBudget(100)
    assert sum(budget.take() for _ in range(300)) <= 101  # one second's burst, then empty
    time.sleep(0.1)
    assert 5 <= sum(budget.take() for _ in range(100)) <= 15  # ~10 more in 0.1 s


def test_a_storm_past_the_budget_is_left_unanswered_and_said_once(caplog):
    ep = f"tcp/127.0.0.1:{free_port()}"
    ring = MeasurementRing(8)
    ring.append(P.Measurement(room="lab", camera_id="cam01", frame_index=1, timestamp=time.time(), seen=False,
                              center_col=None, width_px=0.0, image_width=320))
    endpoint = CameraEndpoint("lab", "cam01", ring, lambda: None, max_queries_per_s=50)
    caplog.set_level(logging.WARNING, logger="labnode.serving")
    with zenoh.open(zenoh_config(listen=[ep])) as node, zenoh.open(zenoh_config(connect=[ep])) as storm:
        endpoint.declare(node)
        time.sleep(0.5)
        answers = []
        for _ in range(400):
            storm.get(P.query_key("lab", "cam01"), answers.append, timeout=1.0)
        deadline = time.monotonic() + 5
        while endpoint.stats.queries < 400 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        endpoint.undeclare()
    assert endpoint.stats.queries == 400
    ok = [a for a in answers if a.ok is not None]
    assert 50 <= len(ok) <= 50 + 50 * 2 and endpoint.stats.refused_queries == 400 - len(answers)
    lines = [r.getMessage() for r in caplog.records if "queries/s" in r.getMessage()]
    assert lines == ["camera cam01: more than 50 queries/s: the excess is not answered (a local process flooding "
                     "this node's queries?)"]


def test_the_windowed_log_says_the_first_at_once_then_one_line_per_window(caplog):
    caplog.set_level(logging.WARNING)
    say = WindowedLog(logging.getLogger("test"), every=0.2)
    for _ in range(100):
        say("bad query from %s", "x")
    time.sleep(0.25)
    say("bad query from %s", "x")
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ["bad query from x", "bad query from x (100 like this in the last 0 s, 101 in all)"]
