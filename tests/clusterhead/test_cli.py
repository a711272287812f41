"""`clusterhead select` and `clusterhead evaluate` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.processes import run_module

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "paper-fig9.toml"


def _run(*args):
    return run_module("clusterhead.cli", *args, timeout=120)


@pytest.mark.parametrize("method", ["greedy", "optimal", "closest", "uniform"])
def test_select_json_is_one_object(method):
    r = _run("select", str(EXAMPLE), "-k", "3", "--method", method, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON document on stdout
    assert set(out) == {"method", "k", "cameras", "mse", "elapsed_ms"}
    assert out["method"] == method and out["k"] == 3 and len(set(out["cameras"])) == 3
    assert 0 < out["mse"] < 162.0 and out["elapsed_ms"] >= 0


def test_evaluate_agrees_with_select():
    sel = json.loads(_run("select", str(EXAMPLE), "-k", "4", "--json").stdout)
    ev = _run("evaluate", str(EXAMPLE), "--cameras", ",".join(sel["cameras"]), "--json")
    assert ev.returncode == 0, ev.stderr
    assert json.loads(ev.stdout)["mse"] == pytest.approx(sel["mse"], rel=1e-9)


@pytest.mark.parametrize("args,needle", [
    (("select", str(EXAMPLE), "-k", "17"), "larger than the number of cameras"),
    (("select", str(EXAMPLE), "-k", "0"), "must be >= 1"),
    (("evaluate", str(EXAMPLE), "--cameras", "cam01,cam99"), "unknown camera id 'cam99'"),
    (("select", "missing.toml", "-k", "2"), "missing.toml: no such file"),
])
def test_user_errors_are_one_line_exit_2(args, needle):
    r = _run(*args)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_command_loads_only_its_own_engine():
    """The dispatcher imports the command it runs, never the others: `clusterhead select` (a
    one-shot, timed by its user) loads neither the live head, zenoh, the keys' cryptography nor
    Rerun; `--help` still lists every command."""
    code = ("import sys\nfrom clusterhead.cli import build_parser\nbuild_parser(['select', 'scene.toml'])\n"
            "print(','.join(m for m in ('clusterhead.live', 'clusterhead.core.experiment', 'zenoh', 'cryptography',"
            " 'rerun', 'matplotlib') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert loaded.stdout.strip() == ""
    listing = subprocess.run([sys.executable, "-m", "clusterhead.cli", "--help"], capture_output=True, text=True,
                             timeout=120, check=True).stdout
    assert all(name in listing for name in ("select", "evaluate", "simulate", "run", "replay", "demo", "keys",
                                            "router"))
