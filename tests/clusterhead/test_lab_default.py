"""`clusterhead run --lab-view SINK` without `--lab`: the lab's name comes from the lab file
(`lab.json`, what `clusterhead keys init` writes) of the --keys folder, else of the working
directory, said in one log line; `--lab` still wins, and without either the name is `lab`. A real
head in a folder holding a lab file writes its lab view under that lab's recording id."""

from __future__ import annotations

import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from camnet.errors import UserError
from clusterhead.cli import build_parser
from clusterhead.commands.flags import lab_view_settings
from clusterhead.views.labview import lab_recording_id
from clusterhead.views.viz import rerun_cli
from tests.e2e.conftest import DEMO
from tests.support.net import endpoint

REPO = Path(__file__).resolve().parents[2]


def _lab_file(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    body = {"lab": name, "rooms": [{"room": "A", "cameras": ["cam01"]}, {"room": "B", "cameras": ["cam09"]}],
            "observers": [], "routers": []}
    (folder / "lab.json").write_text(json.dumps(body))
    return folder / "lab.json"


def _lab(*flags: str) -> str | None:
    got = lab_view_settings(build_parser().parse_args(["run", "--scene", "s.toml", *flags]))
    return None if got is None else got.lab


def _said(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("lab view: lab")]


def test_the_lab_file_of_the_working_directory_names_the_lab(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    caplog.set_level(logging.INFO, logger="clusterhead")
    assert _lab("--lab-view", "save:x.rrd") == "lab" and _said(caplog) == []  # no file: the default, silently
    _lab_file(tmp_path, "floor1")
    assert _lab("--lab-view", "save:x.rrd") == "floor1"
    assert _said(caplog) == ["lab view: lab 'floor1', from ./lab.json (--lab NAME to give another)"]
    caplog.clear()
    assert _lab("--lab-view", "save:x.rrd", "--lab", "floor2") == "floor2" and _said(caplog) == []
    assert _lab() is None  # no lab view: no lab, and the file is not read


def test_the_keys_folder_s_lab_file_comes_before_the_working_directory_s(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    caplog.set_level(logging.INFO, logger="clusterhead")
    _lab_file(tmp_path, "here")
    keys = _lab_file(tmp_path / "lab-keys", "floor3")
    assert _lab("--lab-view", "save:x.rrd", "--keys", str(keys.parent), "--listen", "tls/127.0.0.1:1") == "floor3"
    assert _said(caplog) == [f"lab view: lab 'floor3', from {keys} (--lab NAME to give another)"]


def test_a_lab_file_that_is_not_one_is_one_line_naming_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "lab.json").write_text('{"something": "else"}')
    with pytest.raises(UserError) as info:
        _lab("--lab-view", "save:x.rrd")
    assert str(info.value).startswith("lab.json: is not a camnet lab file") and "\n" not in str(info.value)


def test_a_head_started_beside_a_lab_file_logs_the_lab_view_under_that_lab(tmp_path):
    _lab_file(tmp_path, "floor1")
    out = tmp_path / "lab-A.rrd"
    run = subprocess.run([sys.executable, "-m", "clusterhead.cli", "run", "--scene", str(DEMO / "scene.toml"),
                          "--listen", endpoint(), "--duration", "1", "--lab-view", f"save:{out}"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    said = [ln for ln in run.stderr.splitlines() if "lab view: lab" in ln]
    assert len(said) == 1 and said[0].endswith("lab view: lab 'floor1', from ./lab.json (--lab NAME to give another)")
    stats = subprocess.run([rerun_cli(), "rrd", "stats", str(out)], capture_output=True, text=True, timeout=120)
    ids = set(re.findall(r"StoreId\(Recording, \"camnet\", \"([^\"]+)\"\)", stats.stdout + stats.stderr))
    assert ids == {lab_recording_id("floor1")}, stats.stdout + stats.stderr
