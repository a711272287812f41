"""K cameras for several people: the summed objective, and with one track the paper's own."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from camnet.scene import GaussianPrior, load_scene
from clusterhead.core.crowd_selection import crowd_metrics, greedy_sum, optimal_sum, static_cameras, summed_mse
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.selection import select

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"
CONFIG = MetricConfig("exact", 64)


@pytest.fixture(scope="module")
def room():
    return RoomModel.from_scene(load_scene(EXAMPLE))


def test_with_one_track_the_sum_is_the_paper_s_single_target_mse(room):
    scene = room.scene
    prior = scene.target
    (only,) = crowd_metrics(room, [prior], 12.0, CONFIG)
    paper = prepare_metric(room, prior, [], 12.0, CONFIG)
    for subset in ([0], [1, 3], [0, 2, 5]):
        assert summed_mse([only], subset) == pytest.approx(paper.mse(subset), rel=1e-12)
    k = 3
    assert set(greedy_sum([only], room.cameras.n, k)) == set(select("greedy", paper, k).cameras)
    assert summed_mse([only], optimal_sum([only], room.cameras.n, k)) == pytest.approx(
        select("optimal", paper, k).mse, rel=1e-6)
    assert static_cameras(room, prior, k, CONFIG) == select("greedy", paper, k).cameras


def test_each_person_is_the_others_occluder_and_optimal_is_no_worse_than_greedy(room):
    centre = room.scene.target.mean
    priors = [GaussianPrior(centre + np.array(d, float), np.eye(2) * 30.0) for d in ((-40, 0), (40, 10), (0, -35))]
    metrics = crowd_metrics(room, priors, 12.0, CONFIG)
    alone = [prepare_metric(room, p, [], 12.0, CONFIG) for p in priors]
    subset = [0, 1, 2]
    assert summed_mse(metrics, subset) >= sum(m.mse(subset) for m in alone) - 1e-9  # occluders never help
    for k in (2, 3):
        g, o = greedy_sum(metrics, room.cameras.n, k), optimal_sum(metrics, room.cameras.n, k)
        assert len(set(g)) == k and summed_mse(metrics, o) <= summed_mse(metrics, g) + 1e-9
