"""`PinholeCamera.lateral_offset` of one pixel at one point (the localizers' case) takes a path in
Python floats; it must give the numpy path's bits, or the scoring and replay tables would move."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.camera import BeyondHorizonError, PinholeCamera

LENSES = [(), (-0.3, 0.1, 0.001, -0.002, 0.02), (-0.25, 0.08, 0.0, 0.0, -0.01, 0.01, 0.0, 0.002)]


def _camera(tilt_deg: float, roll_deg: float, lens) -> PinholeCamera:
    intr = SimpleNamespace(fx=1700.0, fy=1690.0, cx=960.0, cy=540.0, distortion=lens)
    return PinholeCamera.from_floor((120.0, -340.0), 250.0, math.radians(70.0), math.radians(tilt_deg), intr,
                                    math.radians(roll_deg))


def _both(cam, column, row, at, height):
    one = cam.lateral_offset(column, row, at, height)
    general = cam.lateral_offset(column, row, np.vstack([at, at]), height)  # two points: the numpy path
    return one, (general[0][:1], general[1][:1])


@settings(max_examples=300, deadline=None)
@given(tilt=st.floats(0.0, 35.0), roll=st.floats(-3.0, 3.0), lens=st.sampled_from(LENSES),
       column=st.floats(0.0, 1919.0), row=st.floats(300.0, 1079.0), x=st.floats(-500.0, 900.0),
       y=st.floats(100.0, 1500.0), height=st.sampled_from([None, 90.0, 170.0]))
def test_one_pixel_gives_the_bits_of_the_numpy_path(tilt, roll, lens, column, row, x, y, height):
    cam = _camera(tilt, roll, lens)
    at = np.array([[x, y]])
    try:
        (z1, s1), (z2, s2) = _both(cam, column, row, at, height)
    except BeyondHorizonError:
        with pytest.raises(BeyondHorizonError):
            cam.lateral_offset(column, row, np.vstack([at, at]), height)
        return
    assert cam._lateral_offset_one(column, row, at, height, 1e-6) is not None  # the fast path answered
    assert z1.shape == (1,) and s1.shape == (1, 2)
    assert z1.tobytes() == z2.tobytes() and s1.tobytes() == s2.tobytes()


def test_a_row_above_the_horizon_is_still_the_clear_error():
    cam = _camera(10.0, 1.0, LENSES[1])
    with pytest.raises(BeyondHorizonError, match="horizon"):
        cam.lateral_offset(960.0, 0.0, np.array([[100.0, 800.0]]), 90.0)
