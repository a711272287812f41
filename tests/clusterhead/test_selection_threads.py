"""The metric's fast paths: camera rows split over threads give the same tables bit for bit, the
compiled column kernel is the plain quadrature sum, and greedy on them picks exactly what greedy on
a reference metric (numpy sums from the definitions) picks. CAMNET_SELECTION_THREADS is read as
documented (clusterhead.blas)."""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.presets import paper_fig6_scene, paper_fig9_scene, random_occluder_priors, rotated_cov
from camnet.scene import Camera, GaussianPrior, MovingOccluders, Room, Scene, SelectionConfig
from camnet.polygons import circle_polygon
from clusterhead.core import parallel
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import Metric, MetricConfig, _coarse_mask, prepare_metric
from clusterhead.core.selection import greedy


def _dense(stencil, columns: int) -> np.ndarray:
    out = np.zeros((len(stencil.index), columns))
    np.add.at(out, (np.arange(len(stencil.index))[:, None], stencil.index), stencil.weight)
    return out


def _ring(n: int, rng: np.random.Generator) -> tuple[RoomModel, GaussianPrior, tuple, float]:
    """n cameras on the paper's circle (FOV 60 deg, facing the centre), its static boxes, and
    random target and moving-occluder priors as the paper draws them."""
    base = paper_fig6_scene(rng)
    ang = 2 * np.pi * np.arange(n) / n + rng.uniform(0, 2 * np.pi / n)
    cams = tuple(Camera(f"c{i:03d}", 100.0 * np.array([math.cos(t), math.sin(t)]), t + math.pi, math.radians(60.0),
                        5.0, 0.01) for i, t in enumerate(ang))
    scene = Scene("inch", Room(circle_polygon(np.zeros(2), 100.0), (np.zeros(2), 100.0), "ring"), cams,
                  base.static_occluders, base.target, MovingOccluders(2.0, ()), SelectionConfig(), "ring")
    r, a = 50.0 * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
    target = GaussianPrior(np.array([r * math.cos(a), r * math.sin(a)]),
                           rotated_cov((100.0, rng.uniform(5.0, 50.0)), rng.uniform(0, math.pi)))

    def in_disc(g):
        rr, aa = 80.0 * math.sqrt(g.uniform()), g.uniform(0, 2 * math.pi)
        return np.array([rr * math.cos(aa), rr * math.sin(aa)])

    return RoomModel(scene), target, random_occluder_priors(rng, int(rng.integers(1, 11)), in_disc), 2.0


@contextmanager
def _forced_threads(count: int):
    """parallel's count set to `count`, past the CPU cap (the split itself is what is tested)."""
    before = parallel._threads
    parallel._threads = count
    try:
        yield
    finally:
        parallel._threads = before


def _tables(metric: Metric) -> dict[str, np.ndarray]:
    names = ("_g", "_wg", "visibility_active", "_rho", "_b", "_kdiag", "_q", "_keep", "_relevant")
    return {name: getattr(metric, name) for name in names if hasattr(metric, name)}


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(180, 260), model=st.sampled_from(["exact", "paper"]))
@pytest.mark.slow  # whole tables, once per thread count
def test_threads_give_the_same_tables_and_selection_bit_for_bit(seed, n, model):
    """1, 2 and 3 threads (3: more parts than this machine may have CPUs, set past the cap) build the
    same tables and greedy picks the same cameras in the same order with the same MSE, exactly."""
    room, target, occluders, diameter = _ring(n, np.random.default_rng(seed))
    runs = []
    for count in (1, 2, 3):
        with _forced_threads(count):
            metric = prepare_metric(room, target, occluders, diameter, MetricConfig(model))
            runs.append((metric, greedy(metric, 6)))
    (ref, ref_sel), others = runs[0], runs[1:]
    assert len(ref.active) >= 2 * parallel.MIN_ROWS  # the rows really were split
    for metric, sel in others:
        assert sel.cameras == ref_sel.cameras and sel.mse == ref_sel.mse
        for name, table in _tables(ref).items():
            np.testing.assert_array_equal(getattr(metric, name), table, err_msg=name)
        for j, column in ref._columns.items():
            np.testing.assert_array_equal(metric._columns[j], column)


def _reference_column(metric: Metric, j: int) -> np.ndarray:
    """Sigma_z[active, j] (local j) from the definitions, in numpy: sum_x w p_ii p_jj f_ij (a_i^T x~)
    (a_j^T x~) - rho_i rho_j with f_ij = exp of the pair lattice's log factor interpolated to the
    fine points (1 where it is 1 to 1e-9 at every pair node), the white noise on the diagonal."""
    g, wg = metric._g, metric._wg
    column = wg @ g[j]
    if metric.m:
        log_f = metric._pair_log_factor(j)
        stencil = metric.rule.fine_from_pair
        interpolated = log_f @ _dense(stencil, log_f.shape[1]).T
        rows = np.flatnonzero(np.abs(log_f).max(axis=1) > 1e-9)
        rows = rows[rows != j]
        column[rows] = (wg[rows] * np.exp(interpolated[rows]) * g[j]).sum(axis=1)
    column = column - metric._rho * metric._rho[j]
    column[j] = metric._kdiag[j]
    return column


class _ReferenceMetric(Metric):
    """The metric with every column of Sigma_z from _reference_column (what greedy reads)."""

    def z_column(self, j: int) -> np.ndarray:
        out = np.zeros(self.n)
        if self._local[j] >= 0:
            out[self.active] = _reference_column(self, int(self._local[j]))
        return out


@pytest.mark.parametrize("preset", [paper_fig6_scene, paper_fig9_scene])
@pytest.mark.parametrize("model", ["exact", "paper"])
def test_columns_are_the_plain_quadrature_sums(preset, model):
    scene = preset(np.random.default_rng(4))
    mo = scene.moving_occluders
    metric = prepare_metric(RoomModel(scene), scene.target, mo.priors, mo.diameter, MetricConfig(model))
    for j in range(0, len(metric.active), 3):
        expected = _reference_column(metric, j)
        got = metric._column_active(j)
        scale = np.abs(expected).max()
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * scale)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(20, 160), k=st.integers(2, 9),
       model=st.sampled_from(["exact", "paper"]))
def test_greedy_picks_exactly_what_it_picks_on_the_reference_metric(seed, n, k, model):
    room, target, occluders, diameter = _ring(n, np.random.default_rng(seed))
    fast = prepare_metric(room, target, occluders, diameter, MetricConfig(model))
    reference = _ReferenceMetric(room, target, fast.occluders, MetricConfig(model))
    a, b = greedy(fast, k), greedy(reference, k)
    assert a.cameras == b.cameras
    assert a.mse == pytest.approx(b.mse, rel=1e-12, abs=1e-12 * fast.prior_trace)


@pytest.mark.parametrize("preset", [paper_fig6_scene, paper_fig9_scene])
def test_needed_coarse_nodes_are_those_the_seen_points_interpolate_from(preset):
    """The bit masks give the coarse nodes a fine point depends on directly or through a pair node."""
    rule = prepare_metric(RoomModel(preset(np.random.default_rng(2))), preset(np.random.default_rng(2)).target,
                          (), 0.0).rule
    n_coarse = len(rule.coarse_points)
    direct = _dense(rule.fine_from_coarse, n_coarse) != 0
    via_pairs = (_dense(rule.fine_from_pair, len(rule.pair_points)) != 0).astype(int) @ \
        (_dense(rule.pair_stencil, n_coarse) != 0).astype(int) > 0
    mask = _coarse_mask(rule)
    bits = np.array([[(int(mask[p, c // 64]) >> (c % 64)) & 1 for c in range(n_coarse)] for p in range(len(mask))])
    np.testing.assert_array_equal(bits.astype(bool), direct | via_pairs)


@pytest.mark.parametrize("n, parts", [(0, 2), (15, 2), (130, 2), (200, 3), (1000, 2)])
def test_row_chunks_cover_every_row_once_in_order(n, parts):
    chunks = parallel.row_chunks(n, parts)
    assert np.concatenate(chunks).tolist() == list(range(n))
    assert len(chunks) <= parallel.CHUNKS_PER_THREAD * parts


def test_a_busy_helper_thread_only_leaves_the_caller_more_chunks():
    """Chunks go to whichever thread is free: with the helper held up, the caller does the rest."""
    import threading

    seen: list[tuple[str, list[int]]] = []
    gate = threading.Event()

    def function(rows):
        if threading.current_thread() is not threading.main_thread():
            gate.wait(5.0)  # the helper is slow (another process has its core)
        else:
            seen.append(("caller", rows.tolist()))
        return rows.sum()

    with _forced_threads(2):
        timer = threading.Timer(1.0, gate.set)
        timer.start()
        parts = parallel.map_rows(function, 1000)
        timer.cancel()
    assert [rows.tolist() for rows, _ in parts] == [c.tolist() for c in parallel.row_chunks(1000, 2)]
    assert [value for _, value in parts] == [rows.sum() for rows, _ in parts]
    assert len(seen) >= len(parts) - 1  # the caller did every chunk but the one (or none) the helper took


@pytest.mark.process  # os.fork
def test_a_forked_child_splits_its_rows_too():
    """A child forked after the pool was made (it has none of the pool's threads) selects the same,
    instead of waiting for helpers that do not exist."""
    import os
    import signal
    import time

    room, target, occluders, diameter = _ring(200, np.random.default_rng(3))
    with _forced_threads(2):
        expected = greedy(prepare_metric(room, target, occluders, diameter), 5).cameras
        pid = os.fork()
        if pid == 0:  # the child: exit status 0 when it selects the same
            same = False
            try:
                same = greedy(prepare_metric(room, target, occluders, diameter), 5).cameras == expected
            finally:
                os._exit(0 if same else 3)
    deadline = time.monotonic() + 60.0
    while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    if done[0] == 0:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        pytest.fail("the forked child hung")
    assert os.waitstatus_to_exitcode(done[1]) == 0


def test_selection_threads_setting(monkeypatch, capsys):
    from clusterhead.blas import SELECTION_THREADS, limit_blas_threads, set_selection_threads

    cpus = parallel.available_cpus()
    try:
        assert set_selection_threads("1") == 1 == parallel.threads()
        assert set_selection_threads("64") == min(64, cpus)  # never more threads than CPUs
        assert set_selection_threads("auto") == cpus
        monkeypatch.setenv(SELECTION_THREADS, "2")
        limit_blas_threads()
        assert parallel.threads() == min(2, cpus)
        for bad in ("0", "-1", "two", ""):
            monkeypatch.setenv(SELECTION_THREADS, bad)
            with pytest.raises(SystemExit) as stop:
                limit_blas_threads()
            assert stop.value.code == 2
            line = capsys.readouterr().err.strip()
            assert "\n" not in line and SELECTION_THREADS in line and "positive integer" in line
    finally:
        parallel.set_threads(1)
