"""Restarts under a running lab: the head SIGKILLed and started again under running nodes, a node
SIGKILLed and started again under a running head. Real processes on 127.0.0.1 (`clusterhead run`,
`labnode run` playing the demo session's recorded videos); nobody restarts anything by hand but
the process that died, and estimates that see the target resume within RESUME_S seconds.

The nodes connect to the head's endpoint; zenoh's peers retry a lost connection on their own, so a
head started again on the same endpoint is found by the nodes still running, and a node started
again declares its liveliness token to a head that still runs."""

from __future__ import annotations

import time

from .conftest import CAMERAS, RATE

RESUME_S = 10.0  # s from the restarted process's start to estimates that see the target again
MIN_RATE = 0.6 * RATE  # estimates/s a loaded 2-core machine must still deliver


def _start(lab, cameras=CAMERAS) -> None:
    lab.head("--rate", RATE)
    for c in cameras:
        lab.node(c)
    lab.wait_estimates(10)


def _resumed(lab, since: float, camera: str | None = None, n: int = 5) -> float:
    """Seconds from `since` to the n-th estimate that saw the target (asking `camera`, if given)."""
    from tests.support.wait import wait_until

    def at() -> float | None:
        hits = [t for t, e in lab.estimates if t >= since and e.cameras_seen and (camera is None or camera in
                                                                                  e.cameras_asked)]
        return hits[n - 1] - since if len(hits) >= n else None

    return wait_until(at, 3 * RESUME_S, 0.05, lambda: f"estimates again:\n{lab.log()[-2000:]}\n"
                      + "\n".join(lab.log(f"node-{c}")[-800:] for c in lab.nodes))


def test_a_head_sigkilled_and_started_again_serves_the_running_nodes_within_seconds(lab):
    _start(lab)
    first = lab.heads[0]
    first.kill()
    first.wait(10)
    time.sleep(1.0)  # the nodes notice their head is gone (their connection closes)
    assert all(p.poll() is None for p in lab.nodes.values()), "a node died with its head"
    t = time.monotonic()
    second = lab.head("--rate", RATE, name="head2")
    took = _resumed(lab, t)
    assert took <= RESUME_S, f"estimates resumed {took:.1f} s after the head's restart"
    for c in CAMERAS:  # what the person sees in the new head's log: every running node found again
        lab.wait_log(rf"node {c} appeared", name="head2", timeout=5)
    assert lab.rate(2.0) >= MIN_RATE
    assert lab.stop_head(second) == 0
    assert all(p.poll() is None for p in lab.nodes.values()), "a node died when the head restarted"


def test_a_node_sigkilled_and_started_again_is_asked_again_within_seconds(lab):
    _start(lab)
    victim = lab.estimates[-1][1].cameras_asked[0]
    lab.nodes[victim].kill()
    lab.nodes[victim].wait(10)
    lab.wait_log(rf"node {victim} lost", timeout=10)
    t = time.monotonic()
    lab.node(victim, name=f"{victim}-again")
    lab.wait_log(rf"node {victim} appeared again", timeout=RESUME_S)
    took = _resumed(lab, t, camera=victim)
    assert took <= RESUME_S, f"{victim} asked again {took:.1f} s after its restart"
    assert lab.rate(2.0) >= MIN_RATE
    assert lab.stop_head() == 0
