"""Static visibility I_i(x) from the precomputed depth map against exact geometry."""

from __future__ import annotations

import numpy as np

from clusterhead.core.geometry import RoomModel, true_visibility
from camnet.presets import paper_fig6_scene, paper_fig9_scene
from camnet.scene import parse_scene


def test_depth_map_agrees_with_exact_segment_tests():
    for scene in (paper_fig6_scene(np.random.default_rng(1)), paper_fig9_scene(np.random.default_rng(2))):
        room = RoomModel(scene)
        rng = np.random.default_rng(0)
        lo, hi = scene.room.boundary.min(0), scene.room.boundary.max(0)
        pts = rng.uniform(lo, hi, (4000, 2))
        pts = pts[scene.room.contains(pts)]
        fast = room.static_visibility(pts)
        exact = true_visibility(room, pts, np.zeros((len(pts), 0, 2)), 0.0).T
        assert (fast != exact).mean() < 1e-3  # only points within a bearing bin of a shadow edge


def test_fov_and_shadow():
    scene = parse_scene("""
units = "m"
[room]
boundary = [[0,0],[10,0],[10,10],[0,10]]
[[cameras]]
id = "a"
position = [0.0, 5.0]
theta_deg = 0.0
fov_deg = 60.0
sigma_o = 0.1
zeta = 0.0
[[static_occluders]]
polygon = [[4,4.5],[5,4.5],[5,5.5],[4,5.5]]
[target]
mean = [5.0, 5.0]
cov = [[1.0, 0.0],[0.0, 1.0]]
""", "t.toml")
    room = RoomModel(scene)
    pts = np.array([[2.0, 5.0], [8.0, 5.0], [8.0, 8.0], [8.0, 9.9], [3.0, 9.0]])
    # in front of the box; behind it; in view; at the FOV edge (30 deg = 4.62 up at x=8); outside the FOV
    assert room.static_visibility(pts)[0].tolist() == [True, False, True, False, False]


def test_walls_of_a_nonconvex_room_block_sight():
    scene = parse_scene("""
units = "m"
[room]
boundary = [[0,0],[10,0],[10,4],[4,4],[4,10],[0,10]]
[[cameras]]
id = "a"
position = [1.0, 9.0]
theta_deg = -45.0
fov_deg = 120.0
sigma_o = 0.1
zeta = 0.0
[target]
mean = [2.0, 2.0]
cov = [[1.0, 0.0],[0.0, 1.0]]
""", "l.toml")
    room = RoomModel(scene)
    vis = room.static_visibility(np.array([[2.0, 2.0], [9.0, 2.0]]))[0]
    assert vis.tolist() == [True, False]  # around the L's inner corner the wall hides (9, 2)


def test_disc_occluder_on_the_line_of_sight_blocks():
    scene = paper_fig9_scene(np.random.default_rng(0))
    room = RoomModel(scene)
    cam = room.cameras.position[0]
    target = np.array([[150.0, 110.0]])
    mid = (cam + target[0]) / 2
    seen_clear = true_visibility(room, target, np.array([[[10.0, 220.0]]]), 12.0, np.array([0]))
    seen_blocked = true_visibility(room, target, mid[None, None, :], 12.0, np.array([0]))
    on_target = true_visibility(room, target, target[:, None, :] + 3.0, 12.0)
    assert seen_clear[0, 0] and not seen_blocked[0, 0]
    assert not on_target.any()  # an occluder covering the target hides it from every camera
