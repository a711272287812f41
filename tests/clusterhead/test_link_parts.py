"""The link's parts one by one: the clock book's conversions and warnings, the reporter's bounded
counts and events, the per-camera queriers' keys, discovery and the occluder feed over a real
zenoh session on 127.0.0.1."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
import zenoh

from camnet import protocol as P
from camnet.network import zenoh_config
from clusterhead.core.clock import ClockSample
from clusterhead.core.health import HealthConfig
from clusterhead.core.tolerances import ANSWER_FUTURE_TOLERANCE, SCHEDULE_FUTURE_TOLERANCE
from clusterhead.live.clocks import ClockBook
from clusterhead.live.discovery import Discovery
from clusterhead.live.occluders import OccluderPriorFeed
from clusterhead.live.queries import CameraQuerier, QueryPath
from clusterhead.live.stats import MAX_EVENTS, LinkReporter

from tests.support.net import free_port
from tests.support.wait import wait_until


def _measurement(cid: str, ts: float, room: str = "lab") -> P.Measurement:
    return P.Measurement(room=room, camera_id=cid, frame_index=1, timestamp=ts, seen=True, center_col=320.0,
                         width_px=12.0, image_width=640)


def test_the_clock_book_converts_both_ways_and_warns_once_per_frame_of_drift():
    book = ClockBook()
    assert book.offset("cam01") == 0.0 and book.table() == {}
    book.add("cam01", ClockSample(0.5, 0.004, 10.0))
    book.add("cam01", ClockSample(0.7, 0.020, 11.0))  # a worse exchange: not kept
    assert book.offset("cam01") == pytest.approx(0.5)
    req = book.to_node("cam01", P.MeasurementRequest(timestamp=100.0, max_dt=0.1))
    assert req.timestamp == pytest.approx(100.5) and req.max_dt == 0.1
    assert book.to_node("cam01", P.MeasurementRequest()).timestamp is None  # "your latest" stays so
    assert book.to_head("cam01", _measurement("cam01", 100.5)).timestamp == pytest.approx(100.0)
    assert book.to_head("cam02", _measurement("cam02", 100.5)).timestamp == 100.5  # not measured: as is
    period = 1 / 15
    assert book.off_by("cam01", period).offset == pytest.approx(0.5)
    assert book.off_by("cam01", period) is None  # said once
    book.add("cam02", ClockSample(0.01, 0.001, 10.0))
    assert book.off_by("cam02", period) is None  # within half a frame


def test_the_clock_book_is_bounded():
    book = ClockBook(max_cameras=4)
    for i in range(10):
        book.add(f"junk{i}", ClockSample(0.1, 0.001, float(i)))
    assert len(book.table()) <= 4


def test_the_reporter_counts_drops_by_kind_and_keeps_events_bounded(caplog):
    seen = []
    rep = LinkReporter(seen.append)
    caplog.set_level(logging.WARNING)
    for _ in range(5):
        rep.drop("malformed measurement from cam01", "bad json")
    assert rep.stats.malformed == 5 and rep.stats.by_reason["malformed measurement"] == 5
    assert sum("dropped malformed measurement" in r.getMessage() for r in caplog.records) == 1  # rate-limited
    for i in range(MAX_EVENTS + 10):
        rep.event(f"cam{i % 3}", "lost")
    assert len(rep.events) == MAX_EVENTS and rep.stats.node_events_dropped == 10 and len(seen) == MAX_EVENTS + 10


def test_the_tolerances_are_named_once_and_the_link_allows_more_than_the_schedule():
    assert SCHEDULE_FUTURE_TOLERANCE < ANSWER_FUTURE_TOLERANCE


@pytest.fixture
def session():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(listen=[ep])) as s:
        yield s, ep


def test_a_querier_per_camera_asks_under_its_home_room(session):
    s, _ = session
    path = QueryPath(s, "B", {"cam02": "A"}, ClockBook(), LinkReporter(), HealthConfig())
    assert path.querier("cam02", 0.5).key == P.query_key("A", "cam02")  # shared from room A
    assert path.querier("cam09", 0.5).key == P.query_key("B", "cam09")
    assert path.querier("cam09", 0.5) is path.querier("cam09", 0.5)  # declared once, reused every tick
    assert path.querier("cam09", 0.2) is not path.querier("cam09", 0.5)  # zenoh fixes a querier's timeout
    assert isinstance(path.querier("cam09", 0.5), CameraQuerier)
    path.close()


def test_a_reused_querier_reaches_its_camera_and_no_other(session):
    """Each tick's query goes through the camera's one querier, answered by that camera's node only:
    a queryable of another camera, or of the same camera id in another room, never sees it."""
    s, _ = session
    heard: list[str] = []

    def node(room, cid):
        def answer(query):
            heard.append(f"{room}/{cid}")
            query.reply(query.key_expr, P.Measurement(room, cid, 1, time.time(), True, 10.0, 4.0, 320).to_bytes())
        return s.declare_queryable(P.query_key(room, cid), answer)

    nodes = [node("B", "cam09"), node("B", "cam08"), node("A", "cam09")]
    path = QueryPath(s, "B", {}, ClockBook(), LinkReporter(), HealthConfig())
    for _ in range(3):
        out = path.query({"cam09": P.MeasurementRequest()}, 1.0)
        assert out["cam09"] is not None and out["cam09"].room == "B" and out["cam09"].seen
    assert heard == ["B/cam09"] * 3
    assert len(path._queriers) == 1  # one querier served the three ticks
    path.close()
    for n in nodes:
        n.undeclare()


def test_an_unanswered_query_is_a_timeout_and_three_make_the_camera_unavailable(session):
    s, _ = session
    rep = LinkReporter()
    path = QueryPath(s, "lab", {}, ClockBook(), rep, HealthConfig(timeouts=3))
    for _ in range(3):
        assert path.query({"cam01": P.MeasurementRequest()}, 0.02) == {"cam01": None}
    assert rep.stats.timeouts == 3 and path.unavailable({"cam01"}) == {"cam01": "timeout"}
    assert path.candidates({"cam01", "cam02"}) == {"cam02"}
    assert [e.kind for e in rep.events] == ["unavailable"]


def test_discovery_sees_tokens_names_the_wrong_room_and_other_heads(session, caplog):
    s, ep = session
    caplog.set_level(logging.INFO)
    rep = LinkReporter()
    disc = Discovery(s, "lab", {"cam01", "cam02"}, {}, rep, announce=True, head_id="this-head")
    with zenoh.open(zenoh_config(connect=[ep])) as peer:
        tokens = [peer.liveliness().declare_token(P.liveliness_key("lab", "cam01")),
                  peer.liveliness().declare_token(P.liveliness_key("other", "cam02")),
                  peer.liveliness().declare_token(P.head_key("lab", "that-head"))]
        wait_until(lambda: disc.alive() == {"cam01"} and disc.other_heads == {"that-head"}, timeout=5.0, what="cam01's token and the other head")
        assert rep.stats.by_reason["node in another room"] >= 1
        tokens[0].undeclare()
        wait_until(lambda: disc.alive() == set(), timeout=5.0, what="cam01's token gone")
        for t in tokens[1:]:
            t.undeclare()
    lines = " ".join(r.getMessage() for r in caplog.records)
    assert "alive in room 'other'" in lines and "another cluster head serves room 'lab': that-head" in lines
    assert [(e.camera_id, e.kind) for e in rep.events] == [("cam01", "appeared"), ("cam01", "lost")]
    for h in disc.handles:
        h.undeclare()


def test_the_occluder_feed_keeps_the_newest_and_counts_a_malformed_one(session):
    s, ep = session
    rep = LinkReporter()
    feed = OccluderPriorFeed(s, "lab", rep)
    with zenoh.open(zenoh_config(connect=[ep])) as peer:
        pub = peer.declare_publisher(P.occluders_key("lab"))
        time.sleep(0.3)
        pub.put(b"{not json")
        pub.put(P.OccluderPriors(room="lab", timestamp=1.0, means=((1.0, 2.0),), covs=(((1.0, 0.0), (0.0, 1.0)),)).to_bytes())
        wait_until(lambda: feed.priors is not None, timeout=5.0, what="the occluder priors")
    assert feed.received == 1 and rep.stats.by_reason["malformed occluder priors"] == 1
    np.testing.assert_allclose(feed.priors[0].mean, [1.0, 2.0])
    feed.close()
