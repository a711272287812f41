"""`file:` sources locked to the wall clock (`wall_clock`): nodes that opened one session's videos at
different times play the same frame at the same time (how tests/e2e/test_walkers.py replays
several walkers through real nodes)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from labnode import synthetic as S
from labnode.sources import open_source


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "synthetic.avi"
    S.write_video(path, n_frames=30, fps=30.0, empty_frames=5)
    return path


def test_two_sources_opened_apart_play_the_same_frame_at_the_same_time(video):
    fps = 10.0
    with open_source(f"file:{video}", pace=False) as plain:
        frames = [plain.read().image for _ in range(30)]
    with open_source(f"file:{video}", wall_clock=True, fps=fps) as a:
        first = [a.read() for _ in range(3)]
        time.sleep(0.13)  # the second node starts later
        with open_source(f"file:{video}", wall_clock=True, fps=fps) as b:
            pairs = [(a.read(), b.read()) for _ in range(8)]
    # Read one after the other from one thread, b's read may fall in the next period on a loaded
    # machine; it never lags by more than that, and mostly shows a's very frame.
    assert all(0 <= round((fb.timestamp - fa.timestamp) * fps) <= 1 for fa, fb in pairs)
    assert sum(fa.index == fb.index for fa, fb in pairs) >= 6
    for f in first + [p[0] for p in pairs]:
        assert f.index == int(round(f.timestamp * fps)) % 30  # the frame of the clock's period
        assert np.abs(f.image.astype(int) - frames[f.index].astype(int)).max() <= 2  # and its pixels
    for f in [p[1] for p in pairs]:
        assert f.index == int(round(f.timestamp * fps)) % 30


def test_the_option_comes_from_the_uri_too(video):
    with open_source(f"file:{video}?wall_clock=true&fps=50") as src:
        f = src.read()
    assert src.wall_clock and f.index == int(round(f.timestamp * 50)) % 30
