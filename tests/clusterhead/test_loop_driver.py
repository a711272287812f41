"""The live loop as the policy's driver, on a fake clock: a real `Head` (selection, fusion,
tracker) and the real `LiveLoop`, its link replaced by cameras answering from their frame clocks,
its clock and sleeps by a clock moved by hand. What the driver must do with the policy's answers:
wait until the frames are there, ask again who gave its previous frame, publish every tick, follow
the frames one for one. (The same on real processes: tests/e2e/test_measurement_log_head.py.)"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from camnet import protocol as P
from camnet.presets import paper_fig9_scene
from clusterhead.core.planning import Head, HeadConfig
from clusterhead.live import loop as live

PERIOD = 1 / 15
W0 = 2_000_000.0  # wall clock at the start (s); the monotonic clock is this minus MONO_BACK
MONO_BACK = 1_999_000.0
OVERSLEEP = 0.0003  # s


class Clock:
    def __init__(self):
        self.t = W0

    def namespace(self) -> SimpleNamespace:
        """What `clusterhead.live.loop` reads of the `time` module."""
        return SimpleNamespace(time=lambda: self.t, monotonic=lambda: self.t - MONO_BACK,
                               perf_counter=lambda: self.t, thread_time=lambda: self.t)


class Stop:
    """`threading.Event` as the loop uses it: `wait` is a sleep on the fake clock, ending
    OVERSLEEP s late as a real one does."""

    def __init__(self, clock: Clock):
        self.clock = clock

    def is_set(self) -> bool:
        return False

    def wait(self, seconds: float) -> bool:
        if seconds > 0:
            self.clock.t += seconds + OVERSLEEP
        return False


class Cameras:
    """The link: every scene camera alive, answering with its newest frame processed `processing`
    s after capture, 1.5 ms after being asked."""

    def __init__(self, clock: Clock, scene, processing: float):
        self.clock, self.scene, self.processing = clock, scene, processing
        self.phase = {c: (i * 0.0071) % PERIOD for i, c in enumerate(scene.camera_ids)}
        self.other_heads: set[str] = set()
        self.asks: list[tuple[float, tuple[str, ...], dict[str, int]]] = []
        self.published: list[P.Estimate] = []

    def candidates(self) -> set[str]:
        return set(self.scene.camera_ids)

    def fetch_info(self, ids, *args, **kwargs) -> None:
        pass

    def image_sizes(self) -> dict:
        return {}

    def query(self, requests, timeout, max_age=None, **kwargs):
        self.clock.t += 0.0015
        now, out = self.clock.t, {}
        for cid in requests:
            n = int((now - self.processing - W0 - self.phase[cid]) // PERIOD)
            out[cid] = P.Measurement(room=self.scene.room.name, camera_id=cid, frame_index=n,
                                     timestamp=W0 + self.phase[cid] + n * PERIOD, seen=True, center_col=300.0,
                                     width_px=10.0, image_width=640)
        self.asks.append((now, tuple(requests), {c: m.frame_index for c, m in out.items()}))
        return out

    def publish(self, estimate: P.Estimate) -> None:
        self.published.append(estimate)


@pytest.fixture(scope="module")
def scene():
    return paper_fig9_scene()


def drive(monkeypatch, scene, processing: float, ticks: int = 90) -> tuple[Cameras, live.LiveLoop]:
    clock = Clock()
    clock.t += 1.0  # the cameras have been capturing for a second
    monkeypatch.setattr(live, "time", clock.namespace())
    cams = Cameras(clock, scene, processing)
    head = Head(scene, HeadConfig(k=3))
    loop = live.LiveLoop(head, cams, SimpleNamespace(priors=None), rate=1 / PERIOD, stop=Stop(clock))
    for _ in range(ticks):
        loop.step()
    return cams, loop


@pytest.mark.parametrize("processing", [0.001, 0.006])
def test_the_driver_asks_when_the_frames_are_there_and_follows_them_one_for_one(monkeypatch, scene, processing):
    cams, loop = drive(monkeypatch, scene, processing)
    assert len(cams.published) == 90 and [e.tick for e in cams.published] == list(range(90))
    assert loop.policy.failed_ticks == 0
    frames = [dict(r.frames) for r in loop.records][10:]  # per tick, camera -> the frame it used
    for before, after in zip(frames, frames[1:]):
        for cid in set(before) & set(after):
            assert after[cid] == before[cid] + 1, (cid, before, after)  # never skipped, never twice
    asked_again = len(cams.asks) - len(cams.published)
    if processing > 0.004:
        assert asked_again > 0  # asked before the frames were processed: asked again ...
        assert loop.policy.locker.margin > 0.004  # ... and the margin widened to the nodes' scan-line time
    last = cams.published[-1]
    assert len(last.cameras_asked) == 3 and last.method == "bayes"


def test_the_records_say_when_each_tick_asked_and_what_it_used(monkeypatch, scene):
    cams, loop = drive(monkeypatch, scene, 0.002, ticks=30)
    recs = list(loop.records)
    assert len(recs) == 30
    for rec, est in zip(recs, cams.published):
        assert rec.tick == est.tick and rec.asked == est.cameras_asked
        assert rec.query_ts <= rec.answers_ts <= rec.published_ts
        assert rec.capture_ts == pytest.approx(est.timestamp)
        assert len(rec.frames) == 3
    spacing = [b.query_ts - a.query_ts for a, b in zip(recs[10:], recs[11:])]
    assert min(spacing) >= 0.95 * PERIOD - 1e-9 and max(spacing) <= 2 * PERIOD  # about one tick per frame
