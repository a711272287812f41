"""The replay's pure parts: virtual occluders, the frame clock, the experiment's bookkeeping."""

import math

import numpy as np
import pytest

from camnet.errors import UserError
from camnet.presets import paper_fig9_scene
from clusterhead.commands.flags import parse_ks, parse_methods
from clusterhead.commands.replay import parse_kill
from clusterhead.commands.replay import replay_options as ReplayOptions  # the options, bad values named by flag
from clusterhead.core.experiment import (ExperimentConfig, Selections, draw_virtual, evaluate, results_table,
                                         virtually_blocked, with_static)
from clusterhead.offline.replay import FrameClock
from camnet import protocol as P


def test_a_disc_on_the_sight_line_blocks_and_one_beside_it_does_not():
    cams = np.array([[0.0, 0.0], [0.0, 100.0]])
    target = np.array([[100.0, 0.0]])
    discs = np.array([[[50.0, 5.0]]])  # 5 from camera 0's line, far from camera 1's
    blocked = virtually_blocked(cams, target, discs, diameter=12.0, static=())
    assert blocked.tolist() == [[True, False]]
    assert not virtually_blocked(cams, target, discs, diameter=8.0, static=()).any()
    box = np.array([[40.0, 40.0], [60.0, 40.0], [60.0, 60.0], [40.0, 60.0]])  # on camera 1's diagonal
    assert virtually_blocked(cams, target, np.zeros((1, 0, 2)), 12.0, static=(box,)).tolist() == [[False, True]]


def test_virtual_occluders_follow_the_paper_and_the_seed():
    scene = paper_fig9_scene()
    a = draw_virtual(scene, real_static=(), n_static=None, n_moving=10, trials=4, placements=7, seed=3)
    b = draw_virtual(scene, real_static=(), n_static=None, n_moving=10, trials=2, placements=7, seed=3)
    assert len(a.static) == 2  # the scene's two (virtual) static occluders
    assert a.drawn.shape == (4, 7, 10, 2) and np.array_equal(a.drawn[:2], b.drawn)  # a prefix
    assert len(a.trial_priors) == 4 and all(len(p) == 10 for p in a.trial_priors)
    eig = np.linalg.eigvalsh(a.trial_priors[0][0].cov)
    assert math.isclose(eig.max(), 100.0, rel_tol=1e-9)  # the paper's larger eigenvalue, in inches
    more = draw_virtual(scene, (), 4, 10, 1, 1, seed=1)
    assert len(more.static) == 4
    for poly in more.static[2:]:
        assert scene.room.contains(poly).all()
    # Static occluders in the footage stay real; the others are virtual.
    assert len(with_static(scene, a.static[:1], real=(1,)).static_occluders) == 2


def test_frame_clock_finds_frames_across_loops():
    clock = FrameClock(fps=10.0, n_frames=20)  # a 2 s loop

    def m(i, t):
        return P.Measurement(room="r", camera_id="c", frame_index=i, timestamp=t, seen=False, center_col=None,
                             width_px=0.0, image_width=10)

    clock.observe(m(5, 100.5))
    assert clock.due("c", 8, now=100.5, margin=0.01) == pytest.approx(100.81)
    assert clock.request_time("c", 3, now=100.5, margin=0.01) == pytest.approx(100.3)
    clock.observe(m(2, 102.2 + 0.004))  # second loop, started 4 ms late (re-opening the file)
    assert clock.request_time("c", 1, now=102.35, margin=0.01) == pytest.approx(102.104)
    # Frame 15 of this loop is still to come: the previous loop's occurrence is asked for.
    assert clock.request_time("c", 15, now=102.35, margin=0.01) == pytest.approx(101.504)


def test_parsers():
    assert parse_ks("2-7") == (2, 3, 4, 5, 6, 7) and parse_ks("3,5") == (3, 5)
    assert parse_methods("greedy,uniform") == ("greedy", "uniform")
    assert parse_kill("cam03@40") == ("cam03", 40)
    for bad, fn in (("x", parse_ks), ("0-2", parse_ks), ("best", parse_methods), ("cam03", parse_kill)):
        with pytest.raises(UserError):
            fn(bad)
    # Options are checked where they are made, whoever makes them (the replay's flags or the demo's).
    for bad in ({"speed": 0.0}, {"trials": 0}, {"moving_occluders": -1}, {"static_occluders": -2}):
        with pytest.raises(UserError, match="--" + next(iter(bad)).replace("_", "-")):
            ReplayOptions(**bad)


def test_experiment_with_perfect_measurements_beats_the_prior_and_matches_prediction():
    """Simulated answers (no nodes): the bookkeeping gives RMS per method and k consistent with the metric."""
    scene = paper_fig9_scene(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    n = 600
    truth = rng.multivariate_normal(scene.target.mean, scene.target.cov, size=n)
    virtual = draw_virtual(scene, (), None, 10, 3, n, seed=2)
    sel_scene = with_static(scene, virtual.static, ())
    cfg = ExperimentConfig(ks=(2, 4), methods=("greedy", "closest"))
    selections = Selections(sel_scene, virtual, cfg)
    cams = sel_scene.cameras
    # z_i = a_i^T (x - c_i) + v_i for cameras whose FOV holds the target (the real camera's business).
    z = np.full((n, len(cams)), np.nan)
    for i, c in enumerate(cams):
        rel = truth - c.position
        ang = np.arctan2(rel[:, 1], rel[:, 0]) - c.theta
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        sv = np.sqrt(c.sigma_o**2 + c.zeta * ((scene.target.mean - c.position) ** 2).sum())
        vis = np.abs(ang) <= c.fov / 2
        z[vis, i] = rel[vis] @ c.a + rng.normal(0, sv, vis.sum())
    alive = frozenset(sel_scene.camera_ids)
    acc, _ = evaluate(selections, truth, z, [alive] * n)
    table = results_table(acc, cfg, ("linear", "visibility"))
    prior_rms = math.sqrt(np.trace(scene.target.cov))
    for m in ("greedy", "closest"):
        for j in range(2):
            rms, pred = table[m]["rms"][j], table[m]["predicted_rms"][j]
            assert rms < 0.7 * prior_rms
            assert 0.8 < (rms / pred) ** 2 < 1.25
    assert table["greedy"]["rms"][1] < table["greedy"]["rms"][0]  # more cameras, less error


def test_bad_replays_are_one_line_errors(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    demo = Path(__file__).resolve().parents[2] / "recordings" / "demo"
    cases = [([str(tmp_path / "nothing")], "no such session folder"),
             ([str(demo), "--k", "2-40"], "--k"),
             ([str(demo), "--methods", "best"], "--methods"),
             ([str(demo), "--kill-node", "cam99@3"], "--kill-node"),
             ([str(demo), "--listen", "nonsense"], "--listen")]
    for args, text in cases:
        proc = subprocess.run([sys.executable, "-m", "clusterhead.cli", "replay", *args], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.startswith("error:") and text in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, flag", [
    (["--speed", "inf"], "--speed"), (["--speed", "nan"], "--speed"), (["--speed", "0"], "--speed"),
    (["--trials", "10000000"], "--trials"), (["--moving-occluders", "-1"], "--moving-occluders"),
    (["--start-timeout", "inf"], "--start-timeout"), (["--bayes-trials", "-3"], "--bayes-trials"),
    (["--seed", "-1"], "--seed"), (["--keys", "/nonexistent/keys"], "--keys"),
])
def test_numeric_replay_flags_out_of_range_are_one_line_exit_2(capsys, args, flag):
    from pathlib import Path

    from clusterhead.cli import main

    demo = Path(__file__).resolve().parents[2] / "recordings" / "demo"
    code = main(["replay", str(demo), *args])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and f"{flag}: " in err, err
    assert "Traceback" not in err
