"""camnet.fields: FieldReader, the one validating reader of users' files (a boolean is a TOML
boolean: node.toml's switches and scan-line flags read through it, tests/labnode/test_config_sweep.py),
and number_problem, the one check of a number from a file or a flag, in one wording."""

from __future__ import annotations

import pytest
from hypothesis import given, strategies as st

from camnet.cli import OneLineParser, check_range, number, positive_float
from camnet.errors import UserError
from camnet.fields import FieldReader, check_number, number_problem, shown
from labnode.config import CameraSpec, NodeConfig
from labnode.scanline import ScanlineConfig


@pytest.mark.parametrize("value", ["false", "true", 0, 1, 1.0, None, []])
def test_a_boolean_is_a_toml_boolean_never_a_truthy_value(value):
    with pytest.raises(UserError) as err:
        FieldReader("node.toml").boolean(value, "insecure")
    assert str(err.value) == f"node.toml: insecure: must be true or false, got {value!r}"


def test_a_toml_boolean_reads_as_itself():
    reader = FieldReader("node.toml")
    assert reader.boolean(True, "client") is True and reader.boolean(False, "client") is False


@pytest.mark.parametrize("value, bounds, reason", [
    (5000, {"maximum": 1000, "unit": "frames/s"}, "must be <= 1000 (frames/s)"),
    ("x", {"unit": "s"}, "must be a number (s)"),
    (float("nan"), {"minimum": 0}, "must be finite"),
    (float("inf"), {}, "must be finite"),
    (0, {"above": 0}, "must be > 0"),
    (2.5, {"integer": True}, "must be an integer"),
    (True, {}, "must be a number"),  # a TOML boolean is no number
    (None, {}, "must be a number"),
    (0.05, {"minimum": 0.1, "maximum": 1.0}, "must be >= 0.1"),
    (3, {"minimum": 0, "below": 3}, "must be < 3"),
])
def test_number_problem_says_which_rule_failed(value, bounds, reason):
    assert number_problem(value, **bounds) == reason


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300),
       st.floats(-1e6, 1e6), st.floats(0, 1e6))
def test_a_finite_number_within_its_bounds_is_never_refused(value, low, width):
    high = low + width
    assert (number_problem(value, minimum=low, maximum=high) is None) == (low <= value <= high)


@pytest.mark.parametrize("value, text", [(5000, "5000"), (0.5, "0.5"), (1e-6, "1e-06"), (-1.0, "-1"),
                                         ("5000", "'5000'"), (0.1 + 0.2, "0.30000000000000004"),
                                         (float("nan"), "nan"), (None, "None")])
def test_shown_gives_the_value_as_the_user_wrote_it(value, text):
    assert shown(value) == text


def test_a_file_and_a_flag_refuse_a_number_in_the_same_words():
    """The scene file's reader, a flag's type, a flag checked later, node.toml's and the scan-line's dataclasses."""
    with pytest.raises(UserError) as from_file:
        FieldReader("scene.toml").number(-1, "room.size", positive=True)
    parser = OneLineParser(prog="cmd")
    parser.add_argument("--size", type=number(above=0))
    with pytest.raises(UserError) as from_flag:
        parser.parse_args(["--size", "-1"])
    with pytest.raises(UserError) as later:
        positive_float(-1.0, "--size")
    assert str(from_file.value) == "scene.toml: room.size: must be > 0, got -1"
    assert str(from_flag.value) == "--size: must be > 0, got '-1'"
    assert str(later.value) == "--size: must be > 0, got -1"
    with pytest.raises(ValueError, match="^ring_size must be >= 1, got 0$"):
        NodeConfig(cameras=(CameraSpec("cam01", "file:/dev/null"),), ring_size=0)
    with pytest.raises(ValueError, match="^row_step must be >= 1, got 0$"):
        ScanlineConfig(row_step=0)
    with pytest.raises(UserError, match=r"^--room-size: must be <= 10 \(m\), got 12$"):
        check_range(12, "--room-size", maximum=10, unit="m")
    assert check_number(3, "--k", integer=True, minimum=1) == 3
