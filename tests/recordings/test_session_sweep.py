"""A property-based sweep over session.toml's fields: every generated file is either accepted and
reads back the value it says, or refused in one line (SessionError) naming the key: never a
traceback, a hang or a silent change of value. A few cases go through the real command."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
import tomlkit
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from recordings.session import SessionError, load_session

from .conftest import run_py
from .test_session import write_session

# (path in session.toml, how the loaded Session shows it, the key the refusal must name)
FIELDS = [
    (("fps",), lambda s: s.fps, "fps"),
    (("time_origin",), lambda s: s.time_origin, "time_origin"),
    (("format_version",), lambda s: s.format_version, "format_version"),
    (("kind",), lambda s: s.kind, "kind"),
    (("status",), lambda s: s.status, "status"),
    (("end_reason",), lambda s: s.end_reason, "end_reason"),
    (("meta", "seed"), lambda s: s.meta["seed"], "meta"),
    (("cameras", 0, "n_frames"), lambda s: s.cameras[0].n_frames, "cameras[0]"),
    (("cameras", 1, "width"), lambda s: s.cameras[1].width, "cameras[1]"),
    (("cameras", 0, "height"), lambda s: s.cameras[0].height, "cameras[0]"),
    (("ground_truth", "marker_height"), lambda s: s.ground_truth.marker_height, "ground_truth.marker_height"),
    (("ground_truth", "marker_diameter"), lambda s: s.ground_truth.marker_diameter, "ground_truth.marker_diameter"),
    (("ground_truth", "noise", "sigma_o"), lambda s: s.ground_truth.noise_sigma_o, "ground_truth.noise.sigma_o"),
    (("ground_truth", "noise", "zeta"), lambda s: s.ground_truth.noise_zeta, "ground_truth.noise.zeta"),
    (("ground_truth", "people", 0, "diameter"), lambda s: s.ground_truth.people[0].diameter,
     "ground_truth.people[0].diameter"),
    (("ground_truth", "people", 0, "height"), lambda s: s.ground_truth.people[0].height,
     "ground_truth.people[0].height"),
    (("ground_truth", "placements", 1, 0), lambda s: s.ground_truth.placements[1][0], "ground_truth.placements"),
    (("ground_truth", "frame_placement", 3), lambda s: int(s.ground_truth.placement[3]),
     "ground_truth.frame_placement"),
    (("ground_truth", "real_static_occluders", 0), lambda s: s.ground_truth.real_static_occluders[0],
     "ground_truth.real_static_occluders"),
]

NUMBERS = st.one_of(
    st.integers(-2**63, 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 12, 64, 48, 1000, 1001, 10**9, 1e-300, 1e300, 0.5, 15.0, 40.0, 120.25, 1e7, 4e9,
                     float("nan"), float("inf"), -0.0]),
)
VALUES = st.one_of(
    NUMBERS,
    st.text(max_size=6),
    st.sampled_from(["complete", "recording", "repaired", "tracking", "calibration", "12", "nan"]),
    st.booleans(),
    st.lists(st.integers(-5, 5), max_size=3),
    st.dictionaries(st.sampled_from(["a", "x"]), st.integers(0, 3), max_size=1),
)


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return write_session(tmp_path_factory.mktemp("sweep") / "good", meta={"seed": 3}, time_origin=1.7e9)


@pytest.fixture(scope="module")
def work(good, tmp_path_factory) -> Path:
    """A copy whose session.toml each example rewrites (the videos are only read)."""
    dst = tmp_path_factory.mktemp("sweep-work") / "s"
    shutil.copytree(good, dst)
    return dst


def mutate(text: str, path: tuple, value) -> str:
    doc = tomlkit.parse(text)
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return tomlkit.dumps(doc)


def same(read, value) -> bool:
    """The loaded value is the written one (numbers compared as the numbers they are)."""
    if isinstance(value, bool) or isinstance(read, bool):
        return read == value and type(read) is type(value)
    if isinstance(value, (int, float)) and isinstance(read, (int, float)):
        return read == value or (math.isnan(read) and math.isnan(value))
    return read == value


def check(folder: Path, path: tuple, read, key: str) -> str:
    """'accepted' or 'refused'; fails the test on anything else."""
    try:
        session = load_session(folder)
    except SessionError as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert key in message, f"{key!r} not named in: {message}"
        return "refused"
    value = path_value(folder, path)
    assert same(read(session), value), f"{path}: wrote {value!r}, read {read(session)!r}"
    return "accepted"


def path_value(folder: Path, path: tuple):
    node = tomlkit.parse((folder / "session.toml").read_text()).unwrap()
    for k in path:
        node = node[k]
    return node


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(FIELDS), value=VALUES)
@pytest.mark.slow  # a sweep of every value
def test_every_mutated_session_is_accepted_as_written_or_refused_in_one_line(good, work, field, value):
    path, read, key = field
    text = mutate((good / "session.toml").read_text(), path, value)
    (work / "session.toml").write_text(text)
    event(check(work, path, read, key))


@pytest.mark.parametrize("path,value", [
    (("fps",), 30), (("fps",), 1000.0), (("fps",), 0.25), (("time_origin",), 0.0), (("meta", "seed"), "x"),
    (("ground_truth", "marker_height"), 48), (("ground_truth", "noise", "zeta"), 0.0),
    (("ground_truth", "placements", 1, 0), 200.0), (("ground_truth", "frame_placement", 3), -1),
    (("status",), "recording"), (("kind",), "calibration"), (("end_reason",), "interrupted"),
])
def test_plausible_values_are_accepted_and_read_back(good, tmp_path, path, value):
    folder = tmp_path / "s"
    shutil.copytree(good, folder)
    (folder / "session.toml").write_text(mutate((good / "session.toml").read_text(), path, value))
    read = next(r for p, r, _ in FIELDS if p == path)
    assert check(folder, path, read, "") == "accepted"


@pytest.mark.parametrize("path,value,reason", [
    (("fps",), float("nan"), "fps: must be finite"),
    (("fps",), 5000.0, "fps: must be <= 1000"),
    (("cameras", 0, "n_frames"), 10**9, "cameras[0].n_frames: must be <= 10000000"),
    (("ground_truth", "placements", 1, 0), 1e6, "ground_truth.placements: [1] = [1000000.0, 120.25] is outside"),
    (("fps",), "fast", "fps: must be a number, got 'fast'"),
])
def test_the_command_refuses_in_one_line_with_exit_2(good, tmp_path, path, value, reason):
    bad = tmp_path / "bad"
    shutil.copytree(good, bad)
    (bad / "session.toml").write_text(mutate((good / "session.toml").read_text(), path, value))
    r = run_py("-m", "recordings.session", str(bad))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and reason in r.stderr and "Traceback" not in r.stderr
