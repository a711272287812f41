"""Synthetic sessions with several people (`--walkers N`): N walkers on their own paths, the last
wearing the target colour round its waist; the session's ground truth holds them all."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from camnet.camera import PinholeCamera
from recordings.build import walkers_recipe
from recordings.session import iter_frames
from recordings.synth import RenderOptions, people_paths, person_diameter, render_session, walkers_plan


@pytest.mark.slow  # renders a camera
def test_the_marked_walker_wears_the_target_colour_and_the_truth_holds_every_walker(tmp_path):
    r = walkers_recipe(walkers=3, seconds=0.2)
    scene, opts = r.scene, r.opts
    plan = walkers_plan(scene, 3, 3, r.seed, opts)
    paths = people_paths(scene, 3, 3, opts.fps, opts.person_speed / 0.0254, person_diameter(scene, opts),
                         np.random.default_rng((r.seed, 3)))
    assert np.array_equal(plan.positions, paths[:, -1])  # the marked walker is the stream's last
    def view(cam):
        model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
        uv, depth = model.project(np.array([[*plan.positions[0], opts.marker_height / 0.0254]]))
        return float(uv[0, 0]), float(uv[0, 1]), float(depth[0])

    cam = next(c for c in scene.cameras if view(c)[2] > 0 and 40 < view(c)[0] < c.intrinsics.width - 40
               and 0 < view(c)[1] < c.intrinsics.height)
    session = render_session(tmp_path / "s", scene, plan, seed=r.seed, people=2, opts=opts, progress=False,
                             only_cameras=[cam.id])
    gt = session.ground_truth
    assert len(gt.people) == 2 and np.array_equal(gt.people[1].positions, paths[:, 1])
    _, _, img = next(iter_frames(session, cam.id, 0, 1))
    b, g, rr = (img[..., i].astype(int) for i in range(3))
    green = (g > rr + 40) & (g > b + 40)
    u = view(cam)[0]
    cols = np.flatnonzero(green.any(axis=0))
    assert cols.size and abs(float(np.median(cols)) - u) < 8  # the colour band is on the marked walker
    plain = render_session(tmp_path / "p", scene, plan, seed=r.seed, people=2, opts=replace(opts, marked_walker=False),
                           progress=False, only_cameras=[cam.id])
    _, _, img2 = next(iter_frames(plain, cam.id, 0, 1))
    assert isinstance(RenderOptions().marked_walker, bool) and not RenderOptions().marked_walker
    assert not np.array_equal(img, img2)  # without the option the target is the tripod, as before
