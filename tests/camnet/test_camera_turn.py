"""The turn of a camera about its optical centre in the one camera model: `turn_homography` moves a
pixel where the turned camera sees the same world point, whatever its depth; `turn_from_shift` is
its first-order inverse at the principal point."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.camera import PinholeCamera, turn_from_shift, turn_homography
from camnet.scene import Intrinsics

INTR = Intrinsics(width=640, height=480, fx=520.0, fy=515.0, cx=322.0, cy=236.0, distortion=(0.0,) * 5)
angles = st.floats(-0.06, 0.06)  # radians: up to ~3.4 degrees


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), tilt=st.floats(-0.4, 0.6), roll=st.floats(-0.1, 0.1),
       d_theta=angles, d_tilt=angles)
def test_the_homography_is_where_the_turned_camera_sees_each_point(theta, tilt, roll, d_theta, d_tilt):
    before = PinholeCamera.from_floor((1.0, 2.0), 1.5, theta, tilt, INTR, roll)
    after = PinholeCamera.from_floor((1.0, 2.0), 1.5, theta + d_theta, tilt + d_tilt, INTR, roll)
    rng = np.random.default_rng(0)
    rays = before.rays(np.column_stack([rng.uniform(50, 590, 20), rng.uniform(50, 430, 20)]))
    points = before.centre + rays * rng.uniform(0.5, 30.0, (20, 1))  # any depth: a rotation ignores it
    uv0, _ = before.project(points)
    uv1, depth = after.project(points)
    h = turn_homography(INTR.matrix, (theta, tilt, roll), d_theta, d_tilt)
    mapped = np.column_stack([uv0, np.ones(len(uv0))]) @ h.T
    assert np.all(depth > 0)
    np.testing.assert_allclose(mapped[:, :2] / mapped[:, 2:], uv1, atol=1e-6)


@given(tilt=st.floats(-0.5, 0.7), d_theta=st.floats(-0.03, 0.03), d_tilt=st.floats(-0.03, 0.03))
def test_the_shift_at_the_centre_gives_the_turn_to_first_order(tilt, d_theta, d_tilt):
    h = turn_homography(INTR.matrix, (0.3, tilt, 0.0), d_theta, d_tilt)
    p = h @ np.array([INTR.cx, INTR.cy, 1.0])
    dx, dy = p[0] / p[2] - INTR.cx, p[1] / p[2] - INTR.cy
    got_theta, got_tilt = turn_from_shift(dx, dy, INTR.fx, INTR.fy, tilt)
    # First order: what is left is second order in the turn (a pan of a tilted camera also
    # moves the centre's row by about d_theta² sin(2 tilt) / 4).
    second_order = 0.5 * (abs(d_theta) + abs(d_tilt)) ** 2
    assert abs(got_theta - d_theta) <= 0.05 * abs(d_theta) + 2e-4 + second_order  # turning left moves the scene right
    assert abs(got_tilt - d_tilt) <= 0.05 * abs(d_tilt) + 2e-4 + second_order
    if abs(d_theta) > 1e-3 and abs(d_tilt) < 1e-4:
        assert math.copysign(1, dx) == math.copysign(1, d_theta)
