"""The one camera geometry through every localizer: tilted, rolled cameras with a real lens and the
target above the floor. A point projected to its (column, row) and back comes out where it was;
the metric's a_i are what the localizers measure along; adding a camera still never hurts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.camera import BeyondHorizonError
from camnet.presets import paper_fig9_scene
from camnet.scene import Camera, GaussianPrior, Intrinsics, MovingOccluders, Room, Scene
from clusterhead.core import localization
from clusterhead.core.fusion import Answer, camera_models, localize
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import prepare_metric

TRUTH = np.array([512.0, 488.0])
TARGET_HEIGHT = 100.0  # cm: the target's centre, below every tilted lens
LENS = Intrinsics(640, 480, 500.0, 505.0, 321.0, 238.5, (-0.21, 0.06, 0.0012, -0.0007, -0.01))


def _camera(cid, xy, height, tilt_deg, roll_deg, sigma_o=1e-5):
    xy = np.asarray(xy, float)
    to = TRUTH - xy
    return Camera(cid, xy, math.atan2(to[1], to[0]) + math.radians(7.0), math.radians(100.0), sigma_o, 0.0,
                  height, math.radians(tilt_deg), LENS, None, math.radians(roll_deg))


def tilted_scene(sigma_o=1e-5, prior_offset=(18.0, -11.0), level=True) -> Scene:
    """Three cameras tilted down (the first 35° and rolled 3°, as a real lab's), one level camera at
    the target's height (the paper's), all with one distorting lens; units cm."""
    cams = [_camera("tilted35", (60.0, 90.0), 300.0, 35.0, 3.0, sigma_o),
            _camera("tilted20", (980.0, 120.0), 260.0, 20.0, -1.5, sigma_o),
            _camera("tilted25", (470.0, 990.0), 340.0, 25.0, 0.7, sigma_o)]
    if level:
        cams.append(_camera("level", (0.0, 560.0), TARGET_HEIGHT, 0.0, 0.0, sigma_o))
    room = Room(np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0], [0.0, 1000.0]]))
    prior = GaussianPrior(TRUTH + np.array(prior_offset), np.array([[400.0, 60.0], [60.0, 300.0]]))
    return Scene("cm", room, tuple(cams), (), prior, MovingOccluders(0.0), target_height=TARGET_HEIGHT)


def pixels(scene: Scene, point: np.ndarray) -> list[tuple[float, float]]:
    out = []
    for cam in scene.cameras:
        uv, depth = localization.pinhole(cam).project(np.r_[point, TARGET_HEIGHT][None])
        assert depth[0] > 0 and 0 <= uv[0, 0] < 640 and 0 <= uv[0, 1] < 480, (cam.id, uv)
        out.append((float(uv[0, 0]), float(uv[0, 1])))
    return out


def _setup(scene):
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, (), 0.0)
    return room, metric, camera_models(room)


@pytest.mark.parametrize("with_rows", [True, False], ids=["rows reported", "rows unknown"])
@pytest.mark.parametrize("localizer", ["linear", "visibility"])
def test_a_projected_point_comes_back_through_the_linear_localizers(localizer, with_rows):
    scene = tilted_scene()
    room, metric, models = _setup(scene)
    uv = pixels(scene, TRUTH)
    answers = [Answer(i, u, row=v if with_rows else None) for i, (u, v) in enumerate(uv)]
    fix = localize(localizer, room, metric, answers, models)
    np.testing.assert_allclose(fix.mean, TRUTH, rtol=0, atol=1e-9)
    assert fix.seen == (0, 1, 2, 3)
    # once, at the prior mean (the paper's), the frozen depth is off by the prior's error
    once = localize(localizer, room, metric, answers, models, relinearize=False)
    assert np.linalg.norm(once.mean - TRUTH) > 1e-3


def test_two_tilted_cameras_alone_give_the_point_back():
    scene = tilted_scene(level=False)
    room, metric, models = _setup(scene)
    (u0, v0), (u1, v1) = pixels(scene, TRUTH)[:2]
    fix = localize("linear", room, metric, [Answer(0, u0, row=v0), Answer(1, u1)], models)
    np.testing.assert_allclose(fix.mean, TRUTH, rtol=0, atol=1e-9)


def test_the_bayes_model_projects_with_the_same_geometry_and_finds_the_point():
    scene = tilted_scene(sigma_o=0.3)
    room, metric, models = _setup(scene)
    uv = pixels(scene, TRUTH)
    for i, (u, _) in enumerate(uv):
        col, depth = models[i].project(TRUTH[None], TARGET_HEIGHT)
        assert abs(float(col[0]) - u) < 1e-9 and depth[0] > 0
    fix = localize("bayes", room, metric, [Answer(i, u, row=v) for i, (u, v) in enumerate(uv)], models)
    assert np.linalg.norm(fix.mean - TRUTH) < 0.5  # cm: a grid posterior, 0.3 cm of noise per camera


def test_the_metrics_a_i_is_what_the_localizers_z_measure_along():
    """The frozen-depth line is exact where the optical depth is the prior mean's: there z_i is
    a_iᵀ(x − c_i) with the metric's a_i, to rounding."""
    scene = tilted_scene()
    room = RoomModel(scene)
    mu = np.asarray(scene.target.mean)
    for i, cam in enumerate(scene.cameras):
        pin = localization.pinhole(cam)
        a = room.cameras.a[i]  # what the metric's tables are built with
        np.testing.assert_allclose(a, pin.floor_normal(), rtol=0, atol=1e-15)
        np.testing.assert_allclose(a, cam.a, rtol=0, atol=1e-15)
        along = np.array([-pin.rotation[2, 1], pin.rotation[2, 0]])  # keeps the optical depth
        for t in (-80.0, -5.0, 0.0, 30.0):
            x = mu + t * along / np.linalg.norm(along)
            (u, v), = pixels(replace(scene, cameras=(cam,)), x)
            z, slope = localization.column_measurement(cam, u, mu, TARGET_HEIGHT, row=v)
            assert float(z[0]) == pytest.approx(float(a @ (x - cam.position)), abs=1e-9)
            np.testing.assert_allclose(slope[0] @ along, 0.0, atol=1e-12)
    assert abs(room.cameras.a[0] @ np.array([-math.sin(scene.cameras[0].theta), math.cos(scene.cameras[0].theta)])
               - 1.0) > 1e-6  # the rolled camera's a_i is not the level one's


def test_a_row_above_the_horizon_is_a_clear_error():
    scene = tilted_scene()
    room, metric, models = _setup(scene)
    u, _ = pixels(scene, TRUTH)[1]
    with pytest.raises(BeyondHorizonError, match=r"above the horizon of the target's plane 160 below the lens"):
        localize("linear", room, metric, [Answer(1, u, row=2.0)], models)  # 20° down: the top row looks up
    with pytest.raises(BeyondHorizonError):
        localization.column_measurement(scene.cameras[1], u, TRUTH, TARGET_HEIGHT, row=2.0)
    below = localization.column_measurement(scene.cameras[1], u, TRUTH, TARGET_HEIGHT, row=120.0)[0]
    assert np.isfinite(below).all()  # 5° lower, the ray meets the floor's plane


def test_level_cameras_at_the_target_height_read_columns_as_the_paper():
    """No tilt, no roll, the target at the lens, a radial lens: z_i = tan(bearing) · axis depth, bit
    for bit (the row at which it sees the target is then exactly the centre row)."""
    scene = tilted_scene(level=True)
    cam = replace(scene.cameras[3], intrinsics=replace(LENS, distortion=(-0.21, 0.06, 0.0, 0.0, -0.01)))
    for u in (3.0, 200.5, 321.0, 600.25):
        depth = max(localization.axis_depth(cam, scene.target.mean), 1e-6)
        paper = localization.measurement_from_column(cam, u, depth)
        z, _ = localization.column_measurement(cam, u, scene.target.mean, TARGET_HEIGHT)
        assert float(z[0]) == float(paper)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 8))
def test_adding_a_camera_never_raises_the_mse_with_tilt_and_roll(seed, k):
    rng = np.random.default_rng(seed)
    scene = paper_fig9_scene(rng)
    cams = tuple(replace(c, height=48.0, tilt=math.radians(rng.uniform(0, 30)), roll=math.radians(rng.uniform(-5, 5)))
                 for c in scene.cameras)
    scene = replace(scene, cameras=cams, target_height=40.0)
    room = RoomModel(scene)
    metric = prepare_metric(room, scene.target, scene.moving_occluders.priors, scene.moving_occluders.diameter)
    order = rng.permutation(room.n)
    subset = list(order[:k])
    assert metric.mse(subset + [int(order[k])]) <= metric.mse(subset) + 1e-9 * metric.prior_trace
    assert 0.0 <= metric.mse(subset) <= metric.prior_trace + 1e-9


@pytest.mark.parametrize("width", [640, 320], ids=["calibrated size", "half-resolution stream"])
def test_the_head_uses_the_rows_the_nodes_send(width):
    """Measurement.center_row reaches the localizers (scaled with the column when a node streams
    at another resolution): the head's tick gives the point back."""
    import time

    from camnet import protocol as P
    from clusterhead.core.planning import Head, HeadConfig

    scene = tilted_scene()
    head = Head(scene, HeadConfig(k=4, localizer="linear", track=False))
    plan = head.plan(0.0, scene.camera_ids)
    scale = width / 640

    def sent(cid, u, v):
        return P.Measurement(room=scene.room.name, camera_id=cid, frame_index=1, timestamp=time.time(), seen=True,
                             center_col=(u + 0.5) * scale - 0.5, width_px=6.0, image_width=width,
                             center_row=(v + 0.5) * scale - 0.5)

    answers = {c.id: sent(c.id, u, v) for c, (u, v) in zip(scene.cameras, pixels(scene, TRUTH))}
    np.testing.assert_allclose(head.finish(plan, answers).mean, TRUTH, rtol=0, atol=1e-9)


def test_a_node_row_past_the_horizon_is_read_at_the_head_row_and_said_once():
    """A node that sends a row above the horizon (a wrong tilt or [target] height) does not fail the
    tick: its columns are read at the rows the head derives, and the fix says why in a note that
    names the camera and what to check."""
    import time

    from camnet import protocol as P
    from clusterhead.core.planning import Head, HeadConfig

    scene = tilted_scene()
    head = Head(scene, HeadConfig(k=4, localizer="linear", track=False))
    plan = head.plan(0.0, scene.camera_ids)
    pix = dict(zip(scene.camera_ids, pixels(scene, TRUTH)))
    bad = "tilted20"  # 20° down, 160 above the target's plane: its top rows look up
    assert bad in plan.camera_ids

    def sent(cid):
        u, v = pix[cid]
        return P.Measurement(room=scene.room.name, camera_id=cid, frame_index=1, timestamp=time.time(), seen=True,
                             center_col=u, width_px=6.0, image_width=640, center_row=2.0 if cid == bad else v)

    fix = head.finish(plan, {cid: sent(cid) for cid in plan.camera_ids})
    assert len(fix.notes) == 1 and f"{bad} row 2" in fix.notes[0] and "[target] height" in fix.notes[0]
    assert len(fix.seen) == len(plan.camera_ids)
    np.testing.assert_allclose(fix.mean, TRUTH, atol=1.0)  # scene units: the rows derived from the estimate


def test_relinearized_solves_the_frozen_depth_fixed_point_and_keeps_the_last_good_point():
    """An estimator linear in z, measurements affine in the linearization point: one step lands on
    the point that is its own linearization; a step that `measure` refuses keeps the previous one."""
    gain = np.array([[0.8, 0.1, 0.0], [0.0, 0.5, 0.6]])
    slope = np.array([[0.2, 0.1], [-0.3, 0.05], [0.1, 0.4]])
    offset = np.array([3.0, -1.0, 2.0])

    def estimate(z):
        return localization.LinearEstimate(gain @ z, np.eye(2), (0, 1, 2), gain)

    def measure(x):
        return offset + slope @ x, slope

    est = localization.relinearized(estimate, measure, np.zeros(2))
    np.testing.assert_allclose(est.mean, gain @ (offset + slope @ est.mean), atol=1e-12)
    calls = []

    def refusing(x):
        calls.append(x)
        return measure(x) if len(calls) == 1 else None

    kept = localization.relinearized(estimate, refusing, np.zeros(2))
    np.testing.assert_allclose(kept.mean, gain @ offset)  # the start's estimate, not a refused point's


@pytest.mark.parametrize("camera", [0, 1, 2], ids=["35° down, rolled", "20° down", "25° down"])
def test_with_the_target_height_spread_one_tilted_camera_ranges_the_point_by_its_row(camera):
    """[target] height_sd given: the Bayes localizer weighs the row too, so one tilted camera's
    (column, row) places the point in 2-D (a range along its column's line); without it the row
    is unused and the fix stays spread along that line (the prior's extent)."""
    scene = replace(tilted_scene(sigma_o=0.5), target=GaussianPrior(TRUTH + np.array([30.0, -25.0]),
                                                                     np.diag([60.0**2, 60.0**2])))
    u, v = pixels(scene, TRUTH)[camera]
    fixes = {}
    for sd in (None, 2.0):
        s = replace(scene, target_height_sd=sd)
        room, metric, models = _setup(s)
        fixes[sd] = localize("bayes", room, metric, [Answer(camera, u, row=v)], models)
    ranged, line_only = fixes[2.0], fixes[None]
    assert np.linalg.norm(ranged.mean - TRUTH) < 8.0  # cm, from a 60 cm prior 39 cm off
    assert np.sqrt(np.linalg.eigvalsh(ranged.cov).max()) < 10.0
    assert np.sqrt(np.linalg.eigvalsh(line_only.cov).max()) > 30.0  # along the line: the prior's spread


def test_the_row_noise_grows_with_the_height_spread_and_is_the_column_noise_without_it():
    scene = tilted_scene(sigma_o=0.5)
    model = camera_models(RoomModel(scene))[1]
    pts = np.array([TRUTH, TRUTH + [100.0, -50.0]])
    v0, s0 = model.project_rows(pts, TARGET_HEIGHT, 1e-12)
    v1, s1 = model.project_rows(pts, TARGET_HEIGHT, 10.0)
    uv, depth = localization.pinhole(scene.cameras[1]).project(np.c_[pts, [TARGET_HEIGHT] * 2])
    np.testing.assert_allclose(v0, uv[:, 1], atol=1e-9)  # the camera model's row, lens included
    np.testing.assert_allclose(s0, LENS.fy * 0.5 / depth, rtol=1e-9)
    assert (s1 > 3 * s0).all()
