"""`labnode replay-measurements --loop`: a log of whole seconds plays again without a pause, each
camera's next pass one frame interval after its last frame (a soak's tick rate stays flat)."""

from __future__ import annotations

import numpy as np

from benchmarks.scale import scale_scene, write_logs
from labnode.mlog import read_log
from labnode.replay import Replay, ReplaySettings


def test_whole_second_logs_loop_with_one_frame_interval_between_passes(tmp_path):
    fps = 15.0
    paths = write_logs(scale_scene(4), tmp_path, fps, seconds=8.0)  # each camera with its own phase
    replay = Replay([read_log(p) for p in paths], ReplaySettings(loop=True), session=None)
    step = replay.loop_step()
    assert step == 8
    for cam in replay.cameras:
        ts = np.array([m.timestamp for m in cam.log.measurements])
        assert abs((ts[0] + step) - ts[-1] - 1 / fps) < 1e-6


def test_a_log_a_frame_longer_takes_the_next_whole_second(tmp_path):
    paths = write_logs(scale_scene(2), tmp_path, 15.0, seconds=8.0 + 1 / 15)
    replay = Replay([read_log(p) for p in paths], ReplaySettings(loop=True), session=None)
    assert replay.loop_step() == 9
