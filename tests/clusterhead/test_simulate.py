"""`clusterhead simulate`: the paper's claims on small runs of both presets, the vectorised
estimators against the per-drop localizers, determinism across workers, and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clusterhead.cli import main as cli_main
from clusterhead.core.geometry import RoomModel, true_visibility
from clusterhead.core.localization import linear_estimate, visibility_aware_estimate
from clusterhead.core.metric import MetricConfig, information_form_mse, prepare_metric
from camnet.presets import paper_fig9_scene
from clusterhead.core.simulation import SimulationConfig, localization_errors, sample_gaussian
from clusterhead.core.simulation import subset_terms as _subset
from clusterhead.offline.simulate import run_simulation
from clusterhead.offline.simulate_report import format_report, plot_png, summary_json
from tests.clusterhead.helpers import ring_scene

REPO = Path(__file__).parents[2]
CLUSTERHEAD = Path(sys.executable).parent / "clusterhead"
METHODS = ("greedy", "optimal", "closest", "uniform")
SMALL = {"paper-fig6": (3, 5, 7), "paper-fig9": (2, 4, 6)}


def small_config(preset: str, seed: int = 0) -> SimulationConfig:
    return SimulationConfig(preset, None, scenes=3, drops=1500, ks=SMALL[preset], methods=METHODS, seed=seed)


@pytest.fixture(scope="module", params=sorted(SMALL))
def small_run(request):
    return summary_json(run_simulation(small_config(request.param), workers=1))


def test_small_run_has_every_method_and_k(small_run):
    ks = list(SMALL[small_run["preset"]])
    assert small_run["k"] == ks
    assert set(small_run["methods"]) == set(METHODS)
    for m in small_run["methods"].values():
        for key in ("rms", "predicted_rms", "rms_visibility_aware", "rms_std_over_scenes"):
            assert len(m[key]) == len(ks) and all(np.isfinite(m[key])), key
        assert len(m["per_scene"]["rms"]) == 3
        assert [len(c) for c in m["per_scene"]["cameras"][0]] == ks
    assert len(small_run["greedy_equals_optimal"]) == len(ks)
    assert all(0.0 <= f <= 1.0 for f in small_run["greedy_equals_optimal"])
    json.dumps(small_run)  # plain JSON types only


def test_rms_decreases_with_k_for_greedy_and_optimal(small_run):
    for name in ("greedy", "optimal"):
        rms = np.array(small_run["methods"][name]["rms"])
        assert (np.diff(rms) < 0).all(), (name, rms)


def test_greedy_is_close_to_optimal_and_beats_the_baselines(small_run):
    m = small_run["methods"]
    greedy, optimal = np.mean(m["greedy"]["rms"]), np.mean(m["optimal"]["rms"])
    assert abs(greedy / optimal - 1) <= 0.02
    # The metric never prefers greedy's subset to the optimum's.
    assert min(small_run["greedy_excess_over_optimal"]["predicted_rms"]) >= -1e-9
    for baseline in ("closest", "uniform"):
        assert np.mean(m[baseline]["rms"]) > greedy, baseline


def test_predicted_rms_matches_the_measured_rms(small_run):
    for name, m in small_run["methods"].items():
        ratio = np.array(m["predicted_rms"]) / np.array(m["rms"])
        assert np.abs(ratio - 1).max() <= 0.10, (name, ratio)


def test_seeing_only_the_visible_cameras_does_not_hurt(small_run):
    # The visibility-aware estimator uses what the paper's estimator throws away.
    for name, m in small_run["methods"].items():
        assert np.mean(m["rms_visibility_aware"]) <= np.mean(m["rms"]) * 1.01, name


@pytest.mark.process  # spawned worker processes
def test_same_seed_same_numbers_with_one_or_two_workers():
    config = small_config("paper-fig9", seed=7)
    one = summary_json(run_simulation(config, workers=1))
    two = summary_json(run_simulation(config, workers=2))
    assert two["run"]["workers"] == 2
    one.pop("run"), two.pop("run")
    assert json.dumps(one, sort_keys=True) == json.dumps(two, sort_keys=True)
    other = summary_json(run_simulation(small_config("paper-fig9", seed=8), workers=1))
    assert other["methods"]["greedy"]["rms"] != one["methods"]["greedy"]["rms"]


def test_without_occlusion_the_error_is_the_textbook_one():
    # No occluders, wide FOV: every camera always sees, both estimators are the Kalman update,
    # and the MSE is Tr((Sigma_x^-1 + sum a_i a_i^T / sigma_i^2)^-1).
    scene = ring_scene(n=8, fov_deg=179.0)
    config = SimulationConfig(None, scene, 1, 20000, (2, 4), ("greedy", "uniform"), seed=1)
    result = run_simulation(config, workers=1).scenes[0]
    room = RoomModel(scene)
    noise = room.cameras.noise_variance(scene.target.mean)
    for method in config.methods:
        for i, subset in enumerate(result.cameras[method]):
            s = list(subset)
            textbook = information_form_mse(scene.target.cov, room.cameras.a[s], noise[s])
            assert np.isclose(result.predicted_mse[method][i], textbook, rtol=1e-3)
            assert abs(result.mse[method][i] / textbook - 1) < 4 * result.mse_se[method][i] / textbook + 1e-3
            assert np.isclose(result.mse_visibility_aware[method][i], result.mse[method][i], rtol=1e-9)
            assert result.seen_fraction[method][i] == 1.0


def test_a_methods_numbers_do_not_depend_on_the_other_methods_or_k():
    full = summary_json(run_simulation(small_config("paper-fig9", seed=2), workers=1))
    alone = SimulationConfig("paper-fig9", None, 3, 1500, (2, 6), ("greedy",), seed=2)
    part = summary_json(run_simulation(alone, workers=1))["methods"]["greedy"]
    g = full["methods"]["greedy"]
    assert part["rms"] == [g["rms"][0], g["rms"][2]]
    assert part["rms_visibility_aware"] == [g["rms_visibility_aware"][0], g["rms_visibility_aware"][2]]


def test_vectorised_estimators_equal_the_per_drop_localizers():
    scene = paper_fig9_scene(np.random.default_rng(3))
    room = RoomModel(scene)
    mo = scene.moving_occluders
    metric = prepare_metric(room, scene.target, mo.priors, mo.diameter, MetricConfig())
    cams = (0, 3, 6, 9, 12)
    rng = np.random.default_rng(1)
    x = sample_gaussian(rng, scene.target, 60)
    occ = np.stack([sample_gaussian(rng, p, 60) for p in mo.priors], axis=1)
    seen = true_visibility(room, x, occ, mo.diameter, np.array(cams))
    assert 0 < seen.mean() < 1
    noise = rng.standard_normal(seen.shape)
    sub = _subset(metric, cams, np.arange(len(cams)))
    offsets = x - scene.target.mean
    linear, aware = localization_errors(sub, offsets, seen, noise, np.linalg.inv(scene.target.cov))

    a, pos = room.cameras.a[list(cams)], room.cameras.position[list(cams)]
    sigma = np.sqrt(metric.noise_variance[list(cams)])
    for t in range(len(x)):
        z = ((x[t] - pos) * a).sum(1) + noise[t] * sigma  # z_i = a_i^T (x - c_i) + v_i
        lin = linear_estimate(metric, cams, z, seen[t])
        va = visibility_aware_estimate(pos, a, sigma**2, scene.target, z, seen[t])
        assert np.isclose(linear[t], ((lin.mean - x[t]) ** 2).sum(), rtol=1e-9, atol=1e-9)
        assert np.isclose(aware[t], ((va.mean - x[t]) ** 2).sum(), rtol=1e-9, atol=1e-9)


def test_report_and_plot(small_run):
    text = format_report(small_run)
    assert "greedy vs optimal" in text and small_run["preset"] in text
    png = plot_png(small_run)
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 10_000


def test_cli_end_to_end_preset(tmp_path):
    out, plot = tmp_path / "fig9.json", tmp_path / "fig9.png"
    proc = subprocess.run(
        [str(CLUSTERHEAD), "simulate", "--preset", "paper-fig9", "--scenes", "2", "--drops", "400", "--k", "2-3",
         "--methods", "greedy,optimal,uniform", "--workers", "1", "--json", str(out), "--plot", str(plot)],
        capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "RMS localization error" in proc.stdout and "greedy vs optimal" in proc.stdout
    data = json.loads(out.read_text())
    assert data["preset"] == "paper-fig9" and data["k"] == [2, 3]
    assert list(data["methods"]) == ["greedy", "optimal", "uniform"]
    assert plot.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")


def test_cli_scene_file(tmp_path, capsys):
    out = tmp_path / "scene.json"
    scene = REPO / "docs" / "examples" / "paper-fig9.toml"
    code = cli_main(["simulate", "--scene", str(scene), "--drops", "500", "--k", "2,4", "--methods", "greedy,closest",
                     "--workers", "1", "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["preset"] is None and data["scene"] == str(scene) and data["config"]["scenes"] == 1
    assert data["greedy_equals_optimal"] is None  # optimal was not asked for
    assert all(len(ids) == 2 for ids in data["methods"]["greedy"]["per_scene"]["cameras"][0][:1])
    assert "closest" in capsys.readouterr().out


@pytest.mark.parametrize("flags, says", [
    (["--preset", "paper-fig6", "--k", "0"], "--k"),
    (["--preset", "paper-fig6", "--k", "3-40"], "number of cameras"),
    (["--preset", "paper-fig9", "--k", "7-3"], "--k"),
    (["--preset", "paper-fig9", "--k", "three"], "--k"),
    (["--preset", "paper-fig6", "--methods", "greedy,best"], "--methods"),
    (["--preset", "paper-fig6", "--scenes", "0"], "--scenes"),
    (["--preset", "paper-fig6", "--drops", "-5"], "--drops"),
    (["--preset", "paper-fig6", "--workers", "0"], "--workers"),
    (["--preset", "paper-fig6", "--scenes", "many"], "--scenes"),
    (["--preset", "paper-fig7"], "--preset"),
    ([], "--preset"),
    (["--preset", "paper-fig6", "--plot", "out.jpg"], "--plot"),
    (["--scene", "no-such-scene.toml"], "no-such-scene.toml"),
    (["--scene", "docs/examples/paper-fig9.toml", "--scenes", "5"], "--scenes"),
])
def test_bad_flags_give_one_line_and_exit_2(flags, says, capsys, monkeypatch):
    monkeypatch.chdir(REPO)
    assert cli_main(["simulate", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and says in err[0], err


def test_bad_flag_from_the_shell():
    proc = subprocess.run([str(CLUSTERHEAD), "simulate", "--preset", "paper-fig9", "--k", "2-99"],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
