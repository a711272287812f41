"""The per-camera gain bounds of docs/math.md section 8 hold for the metric as computed: at every
greedy step, for every camera, in both rooms and both occlusion models."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import MetricConfig, prepare_metric
from clusterhead.core.selection import greedy
from camnet.presets import paper_fig6_scene, paper_fig9_scene


def _steps(metric, k):
    """Greedy's states (posterior P(S), every camera's conditional variance s and gain) step by step."""
    n = metric.n
    b = metric.cross_covariance(np.arange(n))
    kd = metric.z_variance(np.arange(n))
    u, v = np.zeros((k, n)), np.zeros((k, 2))
    s, g = kd.copy(), b.copy()
    chosen = []
    for step in range(k):
        ok = s > 1e-12 * np.maximum(kd, 1.0)
        ok[chosen] = False
        gain = np.where(ok, (g * g).sum(1) / np.where(ok, s, 1.0), -np.inf)
        yield metric.posterior_covariance(chosen), s.copy(), gain, ok
        j = int(np.argmax(gain))
        chosen.append(j)
        col = metric.z_column(j)
        lj = math.sqrt(s[j])
        uj = u[:step, j]
        u[step] = (col - uj @ u[:step]) / lj
        v[step] = (b[j] - uj @ v[:step]) / lj
        s -= u[step] ** 2
        g -= np.outer(u[step], v[step])


@pytest.mark.parametrize("model", ["exact", "paper"])
@pytest.mark.parametrize("preset,seed", [(paper_fig6_scene, 1), (paper_fig6_scene, 8), (paper_fig9_scene, 2),
                                         (paper_fig9_scene, 5)])
def test_gain_never_exceeds_the_variance_bound(preset, seed, model):
    """gain_c(S) <= lambda_max(P(S)) (s_c - n_c) / s_c <= lambda_max(P(S)) V_c / (V_c + n_c)."""
    scene = preset(np.random.default_rng(seed))
    mo = scene.moving_occluders
    metric = prepare_metric(RoomModel(scene), scene.target, mo.priors, mo.diameter, MetricConfig(model))
    n = metric.n
    noise = metric.white_noise(np.arange(n))
    kd = metric.z_variance(np.arange(n))
    checked, tightest = 0, 0.0
    for post, s, gain, ok in _steps(metric, min(9, n - 1)):
        lam = float(np.linalg.eigvalsh(post)[-1])
        conditional = lam * (s - noise) / np.where(ok, s, 1.0)
        unconditional = lam * (kd - noise) / np.where(ok, kd, 1.0)
        assert np.all(conditional[ok] <= unconditional[ok] * (1 + 1e-9) + 1e-12)
        assert np.all(gain[ok] <= conditional[ok] * (1 + 1e-9) + 1e-12 * metric.prior_trace)
        checked += int(ok.sum())
        tightest = max(tightest, float((gain[ok] / conditional[ok]).max()))
    assert checked > 50
    assert tightest > 0.5  # a bound, not a vacuous one: some camera comes within 2x of it


@pytest.mark.parametrize("model", ["exact", "paper"])
@pytest.mark.parametrize("preset,seed", [(paper_fig6_scene, 3), (paper_fig9_scene, 4)])
def test_first_gain_never_exceeds_the_bound_without_occluder_tables(preset, seed, model):
    """At S = {}: gain_c <= lambda_max(Sigma_x) e / (1 + e), e = lambda_max(E[I_c u_c^2 xi xi^T]) / sigma_c^2,
    from the static visibility alone (no moving-occluder probability)."""
    scene = preset(np.random.default_rng(seed))
    mo = scene.moving_occluders
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, mo.priors, mo.diameter, MetricConfig(model))
    act = metric.active
    first = greedy(metric, 1)
    b = metric.cross_covariance(act)
    gain = (b * b).sum(1) / metric.z_variance(act)
    whitened = np.linalg.solve(np.linalg.cholesky(metric.sigma_x), metric.offsets.T).T
    u = metric.offsets @ room.cameras.a[act].T
    seen = room.static_visibility(metric.points, act) * metric.rule.weights
    moment = np.einsum("il,li,la,lb->iab", seen, u**2, whitened, whitened)
    e = np.linalg.eigvalsh(moment)[:, -1] / metric.noise_variance[act]
    lam = float(np.linalg.eigvalsh(metric.sigma_x)[-1])
    assert np.all(gain <= lam * e / (1 + e) * (1 + 1e-9))
    assert gain.max() == pytest.approx(metric.prior_trace - first.mse, rel=1e-9)
