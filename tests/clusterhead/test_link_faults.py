"""The head's link against misbehaving peers (real zenoh sessions on 127.0.0.1): frozen, blind,
oversized, skewed clocks, duplicate camera ids, a second head, foreign estimates."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from camnet import protocol as P
from camnet.network import zenoh_config
from camnet.presets import paper_fig9_scene
from clusterhead.core.health import HealthConfig
from clusterhead.live.link import NodeLink
from clusterhead.live.monitor import Monitor

from tests.support.net import free_port
from tests.support.wait import wait_until

from .fakenode import Behaviour, FakeNode

ROOM = paper_fig9_scene().room.name
SCENE_IDS = paper_fig9_scene().camera_ids


@pytest.fixture
def head():
    """A head's session listening on a fresh loopback port, and its endpoint."""
    import zenoh

    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(listen=[ep])) as s:
        yield s, ep


def test_a_frozen_camera_leaves_the_candidates_and_comes_back_when_it_answers(head, caplog):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS, health=HealthConfig(timeouts=3))
    node = FakeNode(ROOM, "cam01", ep, Behaviour(silent=True))
    try:
        assert wait_until(lambda: "cam01" in link.alive())
        for _ in range(3):
            link.query({"cam01": P.MeasurementRequest()}, 0.05)
        assert "cam01" in link.alive() and "cam01" not in link.candidates()
        assert link.unavailable() == {"cam01": "timeout"}
        assert "camera cam01 is unavailable for selection: its node does not answer" in caplog.text
        node.b.silent = False  # SIGCONT
        monitor = Monitor(link, 1 / 15, probe_every=0.1)
        monitor.probe()
        assert "cam01" in link.candidates()
        assert "camera cam01 is available for selection again" in caplog.text
    finally:
        node.close()
        link.close()


def test_a_blind_camera_is_not_kept_and_a_camera_that_never_sees_rests(head):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS, health=HealthConfig(never_sees=4, rest_s=0.3))
    blind = FakeNode(ROOM, "cam01", ep, Behaviour(blind=True))
    capped = FakeNode(ROOM, "cam02", ep, Behaviour(seen=False))  # a lens cap the node cannot tell
    seeing = FakeNode(ROOM, "cam03", ep)
    try:
        assert wait_until(lambda: {"cam01", "cam02", "cam03"} <= link.alive())
        ask = {c: P.MeasurementRequest() for c in ("cam01", "cam02", "cam03")}
        link.query(ask, 0.5)
        assert "cam01" not in link.candidates()  # the node said so: at once
        for _ in range(2):
            link.query(ask, 0.5)
        assert "cam02" in link.candidates()  # 3 ticks unseen while cam03 sees: not yet
        link.query(ask, 0.5)
        assert link.unavailable() == {"cam01": "blind", "cam02": "never_sees"}
        time.sleep(0.35)
        assert "cam02" in link.candidates()  # rested: tried again
    finally:
        for n in (blind, capped, seeing):
            n.close()
        link.close()


def test_oversized_answers_are_dropped_before_parsing_and_counted(head):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS)
    node = FakeNode(ROOM, "cam01", ep, Behaviour(oversized=True))
    try:
        assert wait_until(lambda: "cam01" in link.alive())
        out = link.query({"cam01": P.MeasurementRequest()}, 0.5)
        assert out["cam01"] is None
        assert link.stats.oversized == 1 and link.stats.malformed == 0
    finally:
        node.close()
        link.close()


def test_a_skewed_node_clock_is_measured_and_requests_and_answers_converted(head, caplog):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS)
    node = FakeNode(ROOM, "cam01", ep, Behaviour(skew=0.5))
    plain = FakeNode(ROOM, "cam02", ep, Behaviour(clock=False))
    try:
        assert wait_until(lambda: {"cam01", "cam02"} <= link.alive())
        monitor = Monitor(link, 1 / 15)
        monitor.exchange(["cam01", "cam02"], 6)
        best = link.clock_table()["cam01"]
        assert best.offset == pytest.approx(0.5, abs=0.005)
        assert "node cam01's clock is +500" in caplog.text and "chrony" in caplog.text
        assert "node cam02 does not answer the clock exchange" in caplog.text
        t = time.time() - 0.1
        out = link.query({"cam01": P.MeasurementRequest(timestamp=t)}, 0.5)
        assert node.requests[-1] == pytest.approx(t + best.offset, abs=1e-6)  # asked on the node's clock
        assert abs(out["cam01"].timestamp - (time.time() - 0.005)) < 0.05  # answered on the head's
        assert link.offset("cam02") == 0.0
    finally:
        node.close()
        plain.close()
        link.close()


def test_an_uncorrected_clock_ahead_is_refused_and_the_camera_dropped(head, caplog):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS, health=HealthConfig(unusable=3))
    node = FakeNode(ROOM, "cam01", ep, Behaviour(skew=0.5, clock=False))
    try:
        assert wait_until(lambda: "cam01" in link.alive())
        for _ in range(3):
            assert link.query({"cam01": P.MeasurementRequest()}, 0.5)["cam01"] is None
        assert link.stats.future == 3
        assert link.unavailable() == {"cam01": "unusable"}
        assert "in this head's future" in caplog.text
    finally:
        node.close()
        link.close()


def test_two_nodes_claiming_one_camera_are_named_by_host(head, caplog):
    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS)
    a = FakeNode(ROOM, "cam01", ep, Behaviour(hostname="pc-a"))
    b = FakeNode(ROOM, "cam01", ep, Behaviour(hostname="pc-b"))
    try:
        assert wait_until(lambda: "cam01" in link.alive())
        link.fetch_info(["cam01"])
        assert wait_until(lambda: link.duplicates().get("cam01") == ["pc-a", "pc-b"])
        assert "2 nodes claim camera cam01: pc-a" in caplog.text and "pc-b" in caplog.text
    finally:
        a.close()
        b.close()
        link.close()


def test_two_heads_of_one_room_notice_each_other_and_foreign_estimates(head, caplog):
    import zenoh

    session, ep = head
    first = NodeLink(session, ROOM, SCENE_IDS, head_id="first-head")
    with zenoh.open(zenoh_config(connect=[ep])) as other:
        second = NodeLink(other, ROOM, SCENE_IDS, head_id="other-head")  # one process here: ids given
        try:
            assert wait_until(lambda: "other-head" in first.other_heads)
            est = P.Estimate(room=ROOM, tick=1, timestamp=time.time(), mean=(1.0, 1.0), cov=((1, 0), (0, 1)),
                             cameras_asked=(), cameras_seen=(), method="prior")
            assert wait_until(lambda: first.head_id in second.other_heads)
            for _ in range(100):  # until both subscriptions have reached the other session
                first.publish(est)  # its own subscriber does not count it: not foreign
                second.publish(est)
                if first.stats.foreign_estimates and second.stats.foreign_estimates:
                    break
                time.sleep(0.05)
            assert first.stats.foreign_estimates >= 1 and second.stats.foreign_estimates >= 1
            assert "another cluster head serves room" in caplog.text
            assert "that this head did not publish" in caplog.text
        finally:
            second.close()
            first.close()


def test_flapping_and_junk_tokens_warn_rate_limited_and_keep_memory_bounded(head, caplog):
    import zenoh

    session, ep = head
    link = NodeLink(session, ROOM, SCENE_IDS)
    caplog.set_level(logging.WARNING)
    with zenoh.open(zenoh_config(connect=[ep])) as raw:
        for i in range(60):
            t = raw.liveliness().declare_token(P.liveliness_key(ROOM, "cam01"))
            j = raw.liveliness().declare_token(P.liveliness_key(ROOM, f"ghost{i}"))
            time.sleep(0.01)
            t.undeclare()
            j.undeclare()
        assert wait_until(lambda: "cam01" not in link.alive())
        time.sleep(0.2)
    assert link.candidates() <= set(SCENE_IDS)
    lines = [r.getMessage() for r in caplog.records]
    assert sum("cam01 lost" in m for m in lines) <= 2
    assert sum("cam01 appeared again" in m for m in lines) <= 2
    assert len(link.reporter.limiter) <= link.reporter.limiter.max_keys
    assert len(link.events) <= link.events.maxlen
    assert link.stats.by_reason["node not in scene"] >= 60
    link.close()


def test_the_prior_feed_is_used_by_the_head_without_failing(head):
    """A valid OccluderPriors message: later ticks keep working (it used to break every one)."""
    from clusterhead.core.planning import Head, HeadConfig
    from camnet.scene import GaussianPrior

    scene = paper_fig9_scene()
    h = Head(scene, HeadConfig(k=3))
    alive = set(scene.camera_ids)
    assert h.plan(0.0, alive) is not None
    for t in (0.05, 0.1, 0.15):
        h.occluder_priors = (GaussianPrior(np.array([5.0, 5.0]), np.eye(2)),)  # a new message each time
        assert h.plan(t, alive) is not None
    assert h.reused >= 1
