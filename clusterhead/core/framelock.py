"""The frame lock: when to tick so that the asked nodes' frames have just been captured (pure).

From the answers it learns each camera's frame clock: frames at t + n·period. A capture timestamp
can only be late (a node busy when its frame came), never early, so the schedule is the earliest
that the camera's recent answers (up to `HISTORY`, within `HORIZON` s of now) agree with; one
late frame then does not delay the following ticks. A capture time in the future cannot be (a
node clock ahead, one bad answer): it is refused and counted, never learnt, so one bad timestamp
cannot hold the schedule; a past one ages out of the horizon. The tick waits for the latest of
the asked cameras' next frames plus a margin for the node's scan-line, which adapts: an answer
that turns out to be the previous frame (we asked too early) widens it, answers on time narrow it
slowly. All times in seconds on the head's clock (`time.time()`, node clocks already corrected),
given by the caller: the frame lock reads no clock (`clusterhead.core.tick` drives it).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from typing import Mapping, Sequence

from camnet import protocol as P
from clusterhead.core.tolerances import SCHEDULE_FUTURE_TOLERANCE


class FrameLock:
    """Schedules ticks just after the asked nodes' frames are captured (and processed)."""

    HISTORY = 8
    HORIZON = 2.0  # s

    def __init__(self, period: float, margin: float = 0.004, max_margin: float = 0.025):
        self.period = period
        self.margin = margin
        self.max_margin = max_margin
        self.recent: dict[str, deque] = {}  # per camera, its recent capture timestamps
        self.refused: Counter = Counter()  # per camera, capture times refused for being in the future

    def stale(self, asked: Sequence[str], answers: Mapping[str, P.Measurement | None], asked_at: float) -> list[str]:
        """The asked cameras that answered with an older frame than the one due by `asked_at`
        (its new one was not ready yet; a camera whose clock is unknown is never stale)."""
        out = []
        for cid in asked:
            m = answers.get(cid)
            if m is None:
                continue
            expected = self.next_frame(cid, asked_at - self.period)  # the latest frame due by asked_at
            if expected is not None and m.timestamp < expected - self.period / 2:
                out.append(cid)
        return out

    def widen(self) -> None:
        self.margin = min(self.max_margin, self.margin * 1.5 + 0.001)

    def observe(self, asked: Sequence[str], answers: Mapping[str, P.Measurement | None], late: bool = False,
                *, now: float) -> list[str]:
        """Learn the cameras' clocks from the answers; `late`: some answer was an older frame
        than the one due when asked (see `stale`), so the margin widens. Returns the cameras
        whose capture time was refused (later than `now`, s)."""
        refused = []
        for cid in asked:
            m = answers.get(cid)
            stamps = self.recent.setdefault(cid, deque(maxlen=self.HISTORY))
            if m is None:
                continue
            if m.timestamp > now + SCHEDULE_FUTURE_TOLERANCE:  # a capture time after now: refused
                self.refused[cid] += 1
                refused.append(cid)
            elif all(abs(m.timestamp - t) > 1e-6 for t in stamps):
                stamps.append(m.timestamp)
        if late:
            self.widen()
        else:
            self.margin = max(0.002, self.margin * 0.97)
        return refused

    def next_frame(self, cid: str, now: float) -> float | None:
        """When camera `cid`'s first frame after `now - margin` is captured; None if unknown."""
        stamps = self.recent.get(cid)
        if not stamps:
            return None
        newest = max(stamps)
        best = None
        for t in stamps:
            if t < min(newest, now) - self.HORIZON:
                continue
            nxt = t + max(1, math.ceil((now - self.margin - t) / self.period)) * self.period
            best = nxt if best is None else min(best, nxt)
        return best

    def due(self, cams: Sequence[str], now: float, after: Mapping[str, float] | None = None,
            since: float | None = None) -> float | None:
        """When every camera in `cams` will have a new frame ready; None if one's clock is unknown
        (never answered).

        New means newer than `now`, or, given `after` (camera -> capture time of the last frame it
        gave) and `since` (when the last tick asked, s), the camera's first frame after the last one
        it gave, and captured after `since`. Consecutive ticks then follow the frames one for one
        instead of skipping the frames captured while the head published and selected ("newer
        than now" would), a frame is never used twice, and a camera new to the selection gives a
        frame at least as fresh as the last tick's."""
        due = []
        for cid in cams:
            if after is None and since is None:
                nxt = self.next_frame(cid, now)
            else:
                used = (after or {}).get(cid)
                # its first frame past the one used (half a period of slack for jitter) ...
                nxt = self.next_frame(cid, used + self.period / 2 + self.margin) if used is not None else None
                if since is not None:  # ... and captured after the last tick asked
                    fresh = self.next_frame(cid, since + self.margin)
                    nxt = fresh if nxt is None or fresh is None else max(nxt, fresh)
                if used is None and since is None and self.next_frame(cid, now) is not None:
                    nxt = now  # nothing to wait for: its latest frame is new to this tick
            if nxt is None:
                return None
            due.append(nxt)
        if not due:
            return None
        return min(max(due) + self.margin, now + 1.5 * self.period)


def used_frames(answers: Mapping[str, P.Measurement | None]) -> dict[str, float]:
    """Camera -> capture time of the frame it answered with (the `after` of `FrameLock.due`)."""
    return {cid: m.timestamp for cid, m in answers.items() if m is not None}
