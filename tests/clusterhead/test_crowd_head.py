"""The live head with everyone tracked (clusterhead.core.crowd_head), on the answers ideal nodes give
(clusterhead.core.crowd_views): one marked person changes nothing; several are tracked with stable
ids under one camera budget; the fast greedy is the summed objective's greedy."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from camnet import protocol as P
from camnet.scene import GaussianPrior, load_scene
from camnet.scene_people import PeopleModel
from clusterhead.core.crowd_greedy import greedy_sum_fast
from clusterhead.core.crowd_head import TARGET_TRACK_ID, CrowdHead, scaled_runs
from clusterhead.core.crowd_selection import crowd_metrics, greedy_sum, summed_mse
from clusterhead.core.crowd_views import ideal_answers
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.planning import Head, HeadConfig
from clusterhead.core.selection import select

DEMO = Path(__file__).resolve().parents[2] / "recordings" / "demo" / "scene.toml"
FPS = 15.0


@pytest.fixture(scope="module")
def scene():
    base = load_scene(DEMO)
    people = PeopleModel(radius=6.0, height=67.7, birth_hits=2, death_misses=15, gate=39.37, accel_sigma=11.8,
                         speed_sigma=39.37)
    return replace(base, people_given=people)


def walk(start, velocity, ticks: int) -> np.ndarray:
    """(ticks, M, 2): people walking straight at constant velocity (scene units, units/s)."""
    t = np.arange(1, ticks + 1)[:, None, None] / FPS
    return np.asarray(start, float)[None] + t * np.asarray(velocity, float)[None]


def run(head: Head, paths: np.ndarray, marked: int | None = 0):
    """Tick the head on ideal answers; per tick (plan, fix, reports)."""
    out = []
    for f, xy in enumerate(paths):
        t = 1000.0 + (f + 1) / FPS
        plan = head.plan(t, head.scene.camera_ids)
        answers = ideal_answers(head.scene, xy, marked, f, t, plan.camera_ids)
        fix = head.finish(plan, answers)
        out.append((plan, fix, getattr(head, "reports", ())))
    return out


def test_with_one_marked_person_the_crowd_head_ticks_as_the_paper_s_head(scene):
    paths = walk([[60.0, 50.0]], [[10.0, 5.0]], 40)
    plain = run(Head(scene, HeadConfig(k=3)), paths)
    crowd_head = CrowdHead(scene, HeadConfig(k=3))
    crowd = run(crowd_head, paths)
    for (p0, f0, _), (p1, f1, reports) in zip(plain, crowd):
        assert p1.camera_ids == p0.camera_ids
        assert np.array_equal(f1.mean, f0.mean) and np.array_equal(f1.cov, f0.cov)
        assert [r.id for r in reports] == [TARGET_TRACK_ID]  # the person's detection is the target's, not a new track
    assert crowd_head.crowd_selections == 0


def test_the_fast_greedy_picks_what_the_summed_greedy_picks(scene):
    room = RoomModel.from_scene(scene)
    rng = np.random.default_rng(4)
    for _ in range(4):
        priors = [GaussianPrior(rng.uniform([30, 30], [230, 200]), np.eye(2) * rng.uniform(20, 200)) for _ in range(5)]
        metrics = crowd_metrics(room, priors, 12.0, MetricConfig("exact", 64))
        slow = greedy_sum(metrics, room.n, 4)
        fast, mses = greedy_sum_fast(metrics, room.n, 4)
        assert fast == slow
        assert sum(mses) == pytest.approx(summed_mse(metrics, fast), rel=1e-9)
    # one person: the paper's greedy, camera for camera
    paper = prepare_metric(room, scene.target, [], 12.0, MetricConfig("exact", 64))
    fast, (mse,) = greedy_sum_fast([paper], room.n, 3)
    assert fast == select("greedy", paper, 3).cameras and mse == pytest.approx(select("greedy", paper, 3).mse)


@pytest.mark.slow
def test_three_walkers_keep_their_ids_and_the_cameras_are_chosen_for_all(scene):
    paths = walk([[50.0, 40.0], [200.0, 60.0], [120.0, 180.0]], [[12.0, 6.0], [-10.0, 8.0], [6.0, -10.0]], 45)
    head = CrowdHead(scene, HeadConfig(k=5))
    ticks = run(head, paths)
    assert head.crowd_selections > 0
    ids = {}
    for f, (plan, _, reports) in enumerate(ticks[3:], start=3):
        means = {r.id: r.mean for r in reports}
        # while the target's fix is far from it (it leaves the scene's wide prior), its detection is
        # not recognised as the target's and may be tracked as a person of its own for a while
        assert TARGET_TRACK_ID in means and (len(means) == 3 if f >= 30 else len(means) >= 3), (f, sorted(means))
        assert float(np.hypot(*(means[TARGET_TRACK_ID] - paths[f, 0]))) < (12.0 if f >= 28 else 120.0)
        for person in (1, 2):  # the others: placed from their runs from the tick they are confirmed
            nearest = min(means, key=lambda i: float(np.hypot(*(means[i] - paths[f, person]))))
            assert nearest != TARGET_TRACK_ID
            assert float(np.hypot(*(means[nearest] - paths[f, person]))) < 10.0  # inches: within a body
            assert ids.setdefault(person, nearest) == nearest, f"person {person} changed id at tick {f}"
    # The target's fix takes the paper's path from the scene's wide [target] prior: it converges later
    est = P.Estimate("r", 1, 1.0, (0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)), plan.camera_ids, (), "bayes",
                     tracks=tuple(r.to_wire() for r in reports))
    assert P.Estimate.from_bytes(est.to_bytes()) == est
    priors = head.occluder_priors_out("r", 1.0)
    assert len(priors.means) == 3  # everyone, the target too: it occludes the others


def test_runs_from_a_node_streaming_half_the_calibrated_size_are_scaled(scene):
    m = P.Measurement("r", "cam01", 0, 1.0, False, None, 0.0, 160,
                      runs=(P.ForegroundRun(10.0, 20.0, 100.0), P.ForegroundRun(150.0, 160.0, None)))
    assert scaled_runs(m, 320) == [(20.0, 40.0, 200.0), (300.0, 320.0, None)]


def test_clusterhead_run_tracks_everyone_when_the_scene_describes_its_people(scene):
    from clusterhead.commands.run import people_enabled

    bare = replace(scene, people_given=None)
    assert people_enabled(scene, "auto") and not people_enabled(bare, "auto")
    assert people_enabled(bare, "on") and not people_enabled(scene, "off")


def test_people_on_with_cameras_the_detector_cannot_use_is_one_line_and_exit_2():
    import subprocess
    import sys

    example = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"  # no intrinsics
    proc = subprocess.run([sys.executable, "-m", "clusterhead.cli", "run", "--scene", str(example), "--people", "on",
                           "--listen", "tcp/127.0.0.1:1", "--duration", "0.1"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "needs intrinsics and a height to see people" in proc.stderr
