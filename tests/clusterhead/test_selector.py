"""Selection in a thread of its own (`clusterhead.live.selector`): the same selection as the tick's own
for the same prior, never one made for other candidates or occluders, and a live head that uses it
keeps localizing the walking target over real measurement-log nodes."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from benchmarks.scale import T0, ellipse_path, make_lab
from camnet.network import zenoh_config
from camnet.scene import load_scene
from clusterhead.live import loop as live
from clusterhead.core.planning import Head, HeadConfig
from clusterhead.offline.nodes import free_port, start_log_nodes, stop_nodes
from clusterhead.live.selector import BackgroundSelector
from tests.support.wait import wait_until


def wait_made(selector: BackgroundSelector, made_before: int, timeout: float = 30.0) -> None:
    wait_until(lambda: selector.made > made_before, timeout, 0.01, "the selector thread to make a selection")


def test_the_thread_selects_what_the_tick_would_and_only_for_its_candidates(tmp_path):
    scene_path, _ = make_lab(tmp_path / "lab", 24, 30.0, 1.0)
    scene = load_scene(scene_path)
    config = HeadConfig(k=5, method="greedy", localizer="bayes", reuse_kl=0.0)
    head, reference = Head(scene, config), Head(scene, config)
    selector = BackgroundSelector(head, 1 / 30)
    try:
        alive = frozenset(scene.camera_ids)
        t = 100.0
        selector.ask(t, alive, head.occluder_priors)
        wait_made(selector, 0)
        made = selector.latest(t, alive, head.occluder_priors)
        assert made is not None
        assert made.plan.camera_ids == reference.plan(t, alive).camera_ids  # the same prior, the same choice
        # Not for other candidates (a node went), other occluder priors, or a tick long after.
        assert selector.latest(t, alive - {made.plan.camera_ids[0]}, head.occluder_priors) is None
        assert selector.latest(t, alive, ()) is None
        assert selector.latest(t + 1.0, alive, head.occluder_priors) is None
        assert selector.latest(t + 1 / 30, alive, head.occluder_priors) is made
    finally:
        selector.close()
    assert not selector._thread.is_alive()


@pytest.mark.process  # node processes (clusterhead.offline.nodes.start_log_nodes)
def test_a_live_head_selecting_in_its_thread_tracks_the_walk(tmp_path):
    fps = 30.0
    scene_path, logs = make_lab(tmp_path / "lab", 16, fps, 14.0)
    scene = load_scene(scene_path)
    ep = f"tcp/127.0.0.1:{free_port()}"
    shift = int(math.ceil(time.time() + 2.0 - T0))
    records: list[live.TickRecord] = []
    nodes = start_log_nodes(sorted(logs.glob("*.jsonl")), ep, tmp_path, processes=1, shift=shift)
    try:
        summary = live.main(zenoh_config(listen=[ep]), scene, HeadConfig(k=4, localizer="bayes"), rate=fps,
                            duration=6.0, stop=threading.Event(), on_tick=records.append, selection_thread=True)
    finally:
        stop_nodes(nodes)
    steady = [r for r in records[len(records) // 3:] if r.capture_ts is not None]
    assert len(steady) >= 40, summary.as_dict()
    assert all(len(r.asked) == 4 for r in steady)
    truth = ellipse_path(scene, np.array([r.capture_ts - shift - T0 for r in steady]))
    errors = np.linalg.norm(np.array([r.mean for r in steady]) - truth, axis=1)
    assert np.sqrt(np.mean(errors ** 2)) < 6.0, errors  # inches; about 2 with selection in the loop
    assert summary.failed_ticks == 0
    assert summary.selections_from_thread >= 0.8 * summary.ticks  # the thread selected nearly every tick
