"""`clusterhead place`: the command on the paper's room (small samples), its files, its JSON, its
refusals."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from camnet.scene import load_scene, save_scene, scene_to_toml
from clusterhead import cli
from clusterhead.core import placement as pl
from clusterhead.offline import place as place_driver

FIG9 = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"
JSON_KEYS = {"units", "n", "k", "expected_mse", "expected_mse_se", "expected_rms", "baselines", "cameras",
             "target_samples", "elapsed_s"}


@pytest.fixture
def quick(monkeypatch):
    """A small target sample and short local searches: the command's behaviour, not its accuracy."""
    monkeypatch.setattr(place_driver, "TARGET_SAMPLES", 6)
    monkeypatch.setattr(pl, "EVALUATIONS_PER_PARAMETER", 2)
    monkeypatch.setattr(pl, "COARSE_SAMPLES", 3)


@pytest.fixture
def four_camera_lab(tmp_path):
    """The paper's room with 4 of its 16 cameras (one per wall): the scene baseline exists at n = 4."""
    scene = load_scene(FIG9)
    scene = replace(scene, cameras=scene.cameras[1::4], selection=replace(scene.selection, k=2))
    path = tmp_path / "lab4.toml"
    save_scene(scene, path)
    return path


def _place(capsys, *argv):
    """The command in this process, its samples in this process too (the pool's sameness is
    test_placement's)."""
    code = cli.main(["place", *map(str, argv), "--workers", "1"])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_plan_beats_both_baselines_and_its_file_round_trips(quick, four_camera_lab, tmp_path, capsys):
    out = tmp_path / "plan.toml"
    code, stdout, err = _place(capsys, four_camera_lab, "-n", 4, "-k", 2, "--restarts", 3, "-o", out, "--json")
    assert code == 0, err
    report = json.loads(stdout)
    assert set(report) == JSON_KEYS
    assert (report["n"], report["k"], report["units"], report["target_samples"]) == (4, 2, "inch", 6)
    assert report["baselines"]["scene"] is not None
    assert report["expected_mse"] <= report["baselines"]["even_boundary"] * (1 + 1e-12)
    assert report["expected_mse"] <= report["baselines"]["scene"] * (1 + 1e-12)
    assert report["expected_rms"] == pytest.approx(math.sqrt(report["expected_mse"]))
    assert report["expected_mse_se"] > 0
    assert [c["id"] for c in report["cameras"]] == ["cam01", "cam02", "cam03", "cam04"]

    planned = load_scene(out)
    np.testing.assert_allclose([c.position for c in planned.cameras], [c["position"] for c in report["cameras"]],
                               atol=1e-8)
    assert all(planned.room.contains(c.position)[0] for c in planned.cameras)
    assert planned.static_occluders and planned.moving_occluders.priors  # the room is the input's
    assert planned.selection.k == 2  # what it was planned for, so --evaluate and the head use it
    again = tmp_path / "again.toml"
    save_scene(planned, again)
    assert scene_to_toml(load_scene(again)) == scene_to_toml(planned)
    png = out.with_suffix(".png").read_bytes()
    assert png.startswith(b"\x89PNG")


@pytest.mark.slow
def test_candidate_mounts_file_places_cameras_only_there(quick, tmp_path, capsys):
    mounts = tmp_path / "mounts.txt"
    mounts.write_text("# x, y (inch)\n0, 114\n264, 114\n132, 0\n\n132 228\n")
    out = tmp_path / "plan.toml"
    code, stdout, err = _place(capsys, FIG9, "-n", 2, "--mount", mounts, "--restarts", 1, "-o", out, "--json")
    assert code == 0, err
    report = json.loads(stdout)
    assert report["k"] == 2 and report["baselines"]["scene"] is None
    allowed = {(0.0, 114.0), (264.0, 114.0), (132.0, 0.0), (132.0, 228.0)}
    assert {tuple(c["position"]) for c in report["cameras"]} <= allowed
    assert load_scene(out).selection.k == 2  # k = n: all cameras (the scene's k = 3 is not the plan's)


@pytest.mark.parametrize("argv, names", [
    (["-n", "0"], "-n"),
    (["-n", "3", "-k", "4"], "-k"),
    (["-n", "2", "--mount", "walls"], "--mount"),
    (["-n", "2", "--fov-deg", "200"], "--fov-deg"),
])
def test_bad_flags_are_one_line_exit_2(argv, names, tmp_path, capsys):
    code, stdout, err = _place(capsys, FIG9, *argv, "-o", tmp_path / "x.toml")
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and names in err
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.parametrize("rows, reason", [
    ("0, 114\n10 20 30\n", "line 2"),
    ("0, 114\nleft wall\n", "line 2"),
    ("0, 114\n500, 100\n", "outside the room"),
    ("# nothing\n", "no mounts"),
])
def test_bad_mount_file_is_one_line_exit_2(rows, reason, tmp_path, capsys):
    mounts = tmp_path / "mounts.txt"
    mounts.write_text(rows)
    code, _, err = _place(capsys, FIG9, "-n", 1, "--mount", mounts, "-o", tmp_path / "x.toml")
    assert code == 2
    assert err.count("\n") == 1 and str(mounts) in err and reason in err


def test_more_cameras_than_mounts_is_refused(tmp_path, capsys):
    mounts = tmp_path / "mounts.txt"
    mounts.write_text("0, 114\n")
    code, _, err = _place(capsys, FIG9, "-n", 2, "--mount", mounts, "-o", tmp_path / "x.toml")
    assert code == 2 and "--mount" in err and err.count("\n") == 1


@pytest.mark.slow
def test_evaluate_scores_a_plan_on_a_fresh_sample_with_the_same_json(quick, four_camera_lab, capsys):
    code, stdout, err = _place(capsys, "--evaluate", four_camera_lab, "--json")
    assert code == 0, err
    report = json.loads(stdout)
    assert set(report) == JSON_KEYS
    assert (report["n"], report["k"]) == (4, 2)  # the scene's [selection] k
    assert report["baselines"]["scene"] == report["expected_mse"]
    assert report["expected_mse"] < float(np.trace(load_scene(four_camera_lab).target.cov))


def test_evaluate_is_given_alone(four_camera_lab, tmp_path, capsys):
    code, _, err = _place(capsys, "--evaluate", four_camera_lab, "-n", 3)
    assert code == 2 and "-n" in err and err.count("\n") == 1
    code, _, err = _place(capsys, FIG9, "-o", tmp_path / "x.toml")
    assert code == 2 and "-n" in err and err.count("\n") == 1


@pytest.mark.process  # the Rerun SDK starts a process
def test_rerun_saves_a_recording_of_the_plan(quick, tmp_path, capsys):
    rrd = tmp_path / "plan.rrd"
    code, stdout, err = _place(capsys, FIG9, "-n", 2, "--restarts", 1, "-o", tmp_path / "plan.toml",
                               "--rerun", f"save:{rrd}")
    assert code == 0, err
    assert rrd.stat().st_size > 1000 and "wrote" in stdout
