"""The head's tracks as occluder priors (clusterhead.live.people): published for others, never read
back by the head itself, and held back while another tracker publishes on the room's key."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import zenoh

from camnet import protocol as P
from camnet.network import zenoh_config
from camnet.scene import load_scene
from camnet.scene_people import PeopleModel
from clusterhead.core.crowd_head import CrowdHead
from clusterhead.core.crowd_views import ideal_answers
from clusterhead.core.planning import HeadConfig
from clusterhead.live.link import NodeLink, OccluderPriorFeed
from clusterhead.live.people import PeopleOutput
from tests.support.net import free_port

DEMO = Path(__file__).resolve().parents[2] / "recordings" / "demo" / "scene.toml"


def wait_until(condition, seconds: float = 5.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()


def test_the_head_publishes_its_tracks_and_defers_to_another_tracker(caplog):
    scene = replace(load_scene(DEMO), people_given=PeopleModel(6.0, 67.7, 1, 15, 39.37, 11.8, 39.37))
    head = CrowdHead(scene, HeadConfig(k=4))
    people = np.array([[60.0, 50.0], [180.0, 150.0]])
    plan = head.plan(1000.0, scene.camera_ids)
    head.finish(plan, ideal_answers(scene, people, 0, 0, 1000.0, plan.camera_ids))
    assert [r.id for r in head.reports] == [0, 1]  # the target, and the other one (born at once: birth_hits 1)
    room = scene.room.name
    ep = f"tcp/127.0.0.1:{free_port()}"
    got: list[P.OccluderPriors] = []
    with zenoh.open(zenoh_config(listen=[ep])) as head_s, zenoh.open(zenoh_config(connect=[ep])) as other:
        link = NodeLink(head_s, room, scene.camera_ids)
        feed = OccluderPriorFeed(head_s, room, link.reporter)
        out = PeopleOutput(head_s, room, head, feed)
        sub = other.declare_subscriber(P.occluders_key(room), lambda s: got.append(P.OccluderPriors.from_bytes(s.payload)))
        time.sleep(0.3)
        assert out.publish(time.time())
        assert wait_until(lambda: got)
        assert np.allclose(got[0].means[1], head.reports[1].mean)
        time.sleep(0.2)
        assert feed.received == 0  # the head never reads its own priors back as an outside tracker's
        with caplog.at_level(logging.INFO, logger="clusterhead"):
            other.put(P.occluders_key(room), P.OccluderPriors(room, time.time(), ((50.0, 60.0),),
                                                              (((90.0, 0.0), (0.0, 40.0)),)).to_bytes())
            assert wait_until(lambda: feed.received == 1)
            assert not out.publish(time.time()) and not out.publish(time.time())
        assert out.deferring and sum("defers" in r.message for r in caplog.records) == 1  # said once
        assert not out.publish(time.time() + 1.0)
        assert out.publish(time.time() + 3.0)  # the other tracker went quiet: the head publishes again
        sub.undeclare()
        out.close()
        feed.close()
        link.close()
