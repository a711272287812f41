"""A property sweep over node.toml: every generated file is either accepted, with the value the
file says, or refused in one line naming the key (camnet.errors.UserError, exit code 2) — never a
traceback, a hang or a silent change of value. Most cases through the library loader; a handful
through a real `labnode run`. CAMNET_SWEEP_EXAMPLES=5000 sweeps longer (400 by default)."""

from __future__ import annotations

import json
import os
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camnet.errors import UserError
from labnode.config import load_node_config
from tests.labnode.helpers import REPO
from tests.support.net import endpoint, free_port

# (dotted key, where it lives) for every numeric or boolean field a user writes
TOP = ["ring_size", "backoff_s", "backoff_max_s", "multicast_scouting", "insecure"]
SCAN = ["row_step", "diff_threshold", "learn_frames", "update_rate", "update_every", "occluder_min_fraction",
        "target_min_rows", "target_min_pixels", "subpixel", "merge_gap_px", "min_run_px", "roi_rows",
        "target_hsv_low", "target_hsv_high"]
OPTIONS = ["fps", "loop", "pace"]

scalars = st.one_of(
    st.integers(min_value=-(2 ** 63), max_value=2 ** 63 - 1),
    st.sampled_from([0, 1, -1, 2, 3, 255, 256, 10_000, 10_001, 100_000, 100_001, 2 ** 40]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-9, 0.04, 0.5, 1.0, 1.5, 30.0, 1e300, math.nan, math.inf, -math.inf]),
    st.booleans(),
    st.sampled_from(["", "30", "fast", "true"]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4))


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def node_toml(where: str, name: str, value, video: str = "file:x.avi") -> str:
    top = f"{name} = {toml_value(value)}\n" if where == "top" else ""
    scan = f"[scanline]\n{name} = {toml_value(value)}\n" if where == "scanline" else ""
    opts = f"options = {{ {name} = {toml_value(value)} }}\n" if where == "options" else ""
    cam_scan = f"scanline = {{ {name} = {toml_value(value)} }}\n" if where == "camera.scanline" else ""
    return (f'room = "lab"\nlisten = ["tcp/127.0.0.1:7"]\n{top}{scan}'
            f'[[camera]]\nid = "c1"\nsource = "{video}"\n{opts}{cam_scan}')


def _same(accepted, value) -> bool:
    """The loaded value is the file's (numbers compared as numbers, lists as tuples)."""
    if isinstance(value, list):
        return tuple(accepted) == tuple(value) and all(type(a) is type(b) or isinstance(b, float)
                                                      for a, b in zip(accepted, value))
    if isinstance(value, bool) or isinstance(accepted, bool):
        return accepted is value
    return accepted == value


def loaded_value(cfg, where: str, name: str):
    cam = cfg.cameras[0]
    if where == "top":
        return getattr(cfg, name)
    if where == "options":  # the value the source will be opened with
        from labnode.sources import source_class
        from labnode.sources.base import coerce_options

        return coerce_options(cam.source_options, source_class("file").OPTIONS, "file:")[name]
    return getattr(cam.scanline, name)


def check(path: Path, where: str, name: str, value) -> str:
    """'accepted' or 'refused'; fails the test on anything else."""
    path.write_text(node_toml(where, name, value))
    try:
        cfg = load_node_config(path)
    except UserError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith(str(path)), text
        assert name in text, f"the refusal names {name!r}: {text}"
        return "refused"
    got = loaded_value(cfg, where, name)
    assert _same(got, value), f"{where}.{name} = {value!r} was accepted as {got!r}"
    return "accepted"


@settings(max_examples=int(os.environ.get("CAMNET_SWEEP_EXAMPLES", "400")), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from([("top", n) for n in TOP] + [("scanline", n) for n in SCAN]
                             + [("camera.scanline", n) for n in SCAN] + [("options", n) for n in OPTIONS]),
       value=values)
@pytest.mark.slow  # a sweep of every value
def test_every_node_toml_value_is_accepted_as_written_or_refused_in_one_line(tmp_path, field, value):
    where, name = field
    check(tmp_path / "node.toml", where, name, value)


@pytest.mark.parametrize("where,name,value,outcome", [
    ("top", "ring_size", 64, "accepted"), ("top", "ring_size", 0, "refused"), ("top", "ring_size", 5.0, "refused"),
    ("top", "backoff_max_s", 0.0, "refused"), ("top", "backoff_s", math.nan, "refused"),
    ("top", "backoff_s", 0.05, "accepted"), ("options", "fps", -30.0, "refused"),
    ("options", "fps", math.nan, "refused"), ("options", "fps", 15.0, "accepted"),
    ("scanline", "row_step", 2.5, "refused"), ("scanline", "roi_rows", [1.5, 3], "refused"),
    ("scanline", "target_hsv_low", [45, 100, 60], "accepted"), ("top", "multicast_scouting", "false", "refused"),
    ("options", "fps", True, "refused"), ("options", "fps", "30", "refused"), ("options", "loop", "yes", "refused"),
    ("options", "fps", 30, "accepted"),
])
def test_known_cases(tmp_path, where, name, value, outcome):
    assert check(tmp_path / "node.toml", where, name, value) == outcome


@pytest.mark.parametrize("where,name,value,ok", [
    ("top", "backoff_max_s", 0.0, False), ("options", "fps", math.nan, False), ("top", "ring_size", "64", False),
    ("scanline", "row_step", 2.5, False), ("top", "ring_size", 128, True),
])
def test_a_handful_through_a_real_labnode_run(tmp_path, where, name, value, ok):
    from labnode import synthetic as S

    video = tmp_path / "v.avi"
    S.write_video(video, n_frames=10, fps=30.0, empty_frames=2)
    cfg = tmp_path / "node.toml"
    cfg.write_text(node_toml(where, name, value, video=f"file:{video}").replace(
        "tcp/127.0.0.1:7", endpoint(free_port())))
    run = subprocess.run([sys.executable, "-m", "labnode", "run", "--config", str(cfg), "--duration", "3"],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert "Traceback" not in run.stderr
    if ok:
        assert run.returncode == 0, run.stderr
    else:
        lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
        assert run.returncode == 2 and len(lines) == 1 and name in lines[0] and str(cfg) in lines[0], run.stderr
