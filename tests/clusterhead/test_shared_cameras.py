"""Shared cameras in the head's link (real zenoh peers on 127.0.0.1): room B's scene lists room A's
cam02 (`room = "A"` in its cameras entry), so room B's link waits for its token, queries it, asks
its info and exchanges clocks with it under room A's keys, while room A's link asks the same node.
A token for it under the wrong room is named and ignored; an answer naming the wrong room is dropped."""

from __future__ import annotations

import logging
import time

import pytest

from camnet import protocol as P
from clusterhead.live.link import NodeLink
from clusterhead.live.monitor import Monitor

from tests.support.wait import wait_until

from .fakenode import Behaviour, FakeNode
from .test_link_faults import head  # noqa: F401 - the fixture

SHARED = {"cam02": "A"}  # room B's scene: cam02 lives in room A


def test_room_b_queries_room_a_s_shared_camera_under_a_s_keys_beside_room_a(head, caplog):  # noqa: F811
    session, ep = head
    link_b = NodeLink(session, "B", ("cam09", "cam02"), homes=SHARED, head_id="head-b")
    link_a = NodeLink(session, "A", ("cam01", "cam02"), head_id="head-a")
    shared = FakeNode("A", "cam02", ep, Behaviour(skew=0.2, hostname="pc-door"))
    own = FakeNode("B", "cam09", ep)
    other = FakeNode("A", "cam01", ep)  # room A's, not shared with B
    impostor = FakeNode("B", "cam02", ep)  # cam02 started with --room B by mistake
    try:
        with caplog.at_level(logging.WARNING, logger="clusterhead"):
            assert wait_until(lambda: link_b.alive() == {"cam09", "cam02"} and link_a.alive() == {"cam01", "cam02"})
            time.sleep(0.2)
        assert link_b.alive() == {"cam09", "cam02"}  # not cam01: another room's camera the scene does not share
        assert "node cam02 is alive in room 'B', but the scene shares it from room 'A'" in caplog.text
        assert "cam01" not in caplog.text  # another room's node the scene does not list is no mistake
        assert link_b.room_of("cam02") == "A" and link_b.room_of("cam09") == "B"

        Monitor(link_b, 1 / 15).exchange(["cam02", "cam09"], 6)
        Monitor(link_a, 1 / 15).exchange(["cam02"], 6)
        clocks = link_b.clock_table()
        assert clocks["cam02"].offset == pytest.approx(0.2, abs=0.01)  # clock exchanged on A's clock key
        assert clocks["cam09"].offset == pytest.approx(0.0, abs=0.01)
        out = link_b.query({"cam02": P.MeasurementRequest(), "cam09": P.MeasurementRequest()}, 0.5)
        assert out["cam02"] is not None and out["cam02"].room == "A"  # its home room's measurement, accepted
        assert out["cam09"] is not None and out["cam09"].room == "B"
        assert link_a.query({"cam02": P.MeasurementRequest()}, 0.5)["cam02"] is not None  # one node, two heads
        assert len(shared.requests) == 2 and impostor.requests == [] and other.requests == []
        assert link_b.stats.malformed == 0 and link_b.candidates() == {"cam09", "cam02"}

        link_b.fetch_info(["cam02"])
        assert wait_until(lambda: "cam02" in link_b.infos)
        assert link_b.infos["cam02"].room == "A" and link_b.duplicates() == {}  # the impostor is never asked

        t = time.time() - 0.1
        link_b.query({"cam02": P.MeasurementRequest(timestamp=t)}, 0.5)
        assert shared.requests[-1] == pytest.approx(t + clocks["cam02"].offset, abs=1e-6)
    finally:
        for node in (shared, own, other, impostor):
            node.close()
        link_a.close()
        link_b.close()


def test_a_shared_camera_s_answer_naming_another_room_is_dropped(head):  # noqa: F811
    import zenoh

    from camnet.network import zenoh_config

    session, ep = head
    link = NodeLink(session, "B", ("cam02",), homes=SHARED, head_id="head-b")
    wrong = P.Measurement(room="B", camera_id="cam02", frame_index=1, timestamp=time.time(), seen=True,
                          center_col=320.0, width_px=8.0, image_width=640)
    with zenoh.open(zenoh_config(connect=[ep])) as node:
        answers = node.declare_queryable(P.query_key("A", "cam02"), lambda q: q.reply(q.key_expr, wrong.to_bytes()))
        token = node.liveliness().declare_token(P.liveliness_key("A", "cam02"))  # after it: the head can ask at once
        try:
            assert wait_until(lambda: "cam02" in link.alive())
            assert link.query({"cam02": P.MeasurementRequest()}, 0.5) == {"cam02": None}  # on A's key, says B
            assert link.stats.by_reason["unexpected measurement"] == 1 and link.stats.timeouts == 0
        finally:
            answers.undeclare()
            token.undeclare()
            link.close()
