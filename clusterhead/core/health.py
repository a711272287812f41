"""Which alive cameras the head may select, from how their answers went (pure bookkeeping, no I/O).

A liveliness token says a node's process is there, not that its answers are any use: a frozen node
(SIGSTOP, a hung driver) keeps its token for the zenoh lease while every query times out; a node
whose clock is off answers with frames the head cannot place in time; a camera with a covered lens
answers "not seen" for ever; a camera bumped since calibration (its node says how far it turned,
`NodeInfo.pan_change_deg`) sees, but with a pose that is no longer the scene's. `CameraHealth`
turns each asked camera's outcome into "available" or "unavailable, and why", and back when the
camera answers usefully again (a moved camera: when its node reports it back at its reference). `RateLimiter` keeps the
log lines about all this to one per cause and interval, with a bounded memory.

Times are seconds on any one clock the caller keeps (the live loop uses `time.monotonic()`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping

from camnet.view_reference import is_moved, turn_words

OUTCOMES = ("seen", "unseen", "blind", "timeout", "unusable")
"""What one asked camera's answer was: saw the target; answered, not seen; the node says the camera
cannot see (`Measurement.blind`); no answer in time; an answer the head cannot use (stale, from the
future, an error reply)."""

REASONS = {
    "timeout": "its node does not answer (frozen or overloaded?)",
    "unusable": "its answers cannot be used (a clock off, stale frames or error replies)",
    "blind": "its node reports the camera cannot see",
    "never_sees": "it never sees the target while other cameras do (lens covered, region of interest off?)",
    "moved": "its node reports the camera turned since calibration (calibrate repose)",
}


@dataclass(frozen=True)
class HealthConfig:
    """How many consecutive bad answers make a camera unavailable, and how long a dropped one rests."""

    timeouts: int = 5  # consecutive query timeouts (a frozen node)
    unusable: int = 8  # consecutive unusable answers
    never_sees: int = 45  # consecutive "not seen" while another asked camera saw (3 s at 15 Hz)
    rest_s: float = 10.0  # a camera dropped for never seeing is tried again after this long

    def __post_init__(self) -> None:
        if min(self.timeouts, self.unusable, self.never_sees) < 1 or not self.rest_s > 0:
            raise ValueError("HealthConfig counts must be >= 1 and rest_s > 0")


@dataclass(frozen=True)
class Transition:
    """A camera became unavailable (with its reason, a key of `REASONS`) or available again."""

    camera_id: str
    available: bool
    reason: str
    detail: str = ""  # for "moved": how, in words ("turned 2.1° left")


@dataclass
class _State:
    timeouts: int = 0
    unusable: int = 0
    unseen: int = 0
    down: str | None = None  # the reason it is unavailable, None when available
    down_since: float = 0.0
    moved: bool = False  # its node reports its view turned since calibration (kept apart: answers do not end it)


@dataclass
class CameraHealth:
    """Per camera: consecutive bad outcomes, and whether it may be selected."""

    config: HealthConfig = field(default_factory=HealthConfig)
    _cams: dict[str, _State] = field(default_factory=dict)

    def record(self, outcomes: Mapping[str, str], now: float) -> list[Transition]:
        """One tick's outcomes (camera -> one of `OUTCOMES`); returns the cameras that changed."""
        others_saw = {c for c, o in outcomes.items() if o == "seen"}
        out = []
        for cid, outcome in outcomes.items():
            t = self._one(cid, outcome, bool(others_saw - {cid}), now)
            if t is not None:
                out.append(t)
        return out

    def probe(self, camera_id: str, outcome: str, now: float) -> Transition | None:
        """The outcome of asking an unavailable camera on the side (not for a fix)."""
        return self._one(camera_id, outcome, False, now)

    def _one(self, cid: str, outcome: str, others_saw: bool, now: float) -> Transition | None:
        if outcome not in OUTCOMES:
            raise ValueError(f"unknown outcome {outcome!r}")
        s = self._cams.setdefault(cid, _State())
        s.timeouts = s.timeouts + 1 if outcome == "timeout" else 0
        s.unusable = s.unusable + 1 if outcome == "unusable" else 0
        if outcome == "unseen" and others_saw:
            s.unseen += 1
        elif outcome in ("seen", "blind"):
            s.unseen = 0
        reason = self._reason(s, outcome)
        if s.down is None and reason is not None:
            s.down, s.down_since = reason, now
            return Transition(cid, False, reason)
        if s.down is not None and reason is None and self._recovered(s, outcome):
            was, s.down = s.down, None
            s.unseen = 0
            return None if s.moved else Transition(cid, True, was)
        return None

    def view(self, camera_id: str, pan_deg: float | None, tilt_deg: float | None) -> Transition | None:
        """A node's report of how far its camera turned (pan, as theta) and tilted since its view
        reference, degrees (`NodeInfo`); None: the node does not say, and what was known stands.
        Moved at `MOVED_AT_DEG`, back below `BACK_BELOW_DEG` (camnet.view_reference)."""
        if pan_deg is None or tilt_deg is None:
            return None
        s = self._cams.setdefault(camera_id, _State())
        moved = is_moved(pan_deg, tilt_deg, s.moved)
        if moved == s.moved:
            return None
        s.moved = moved
        if moved:
            return Transition(camera_id, False, "moved", turn_words(pan_deg, tilt_deg))
        return None if s.down is not None else Transition(camera_id, True, "moved")

    def _reason(self, s: _State, outcome: str) -> str | None:
        cfg = self.config
        if outcome == "blind":
            return "blind"
        if s.timeouts >= cfg.timeouts:
            return "timeout"
        if s.unusable >= cfg.unusable:
            return "unusable"
        if s.unseen >= cfg.never_sees:
            return "never_sees"
        return None

    @staticmethod
    def _recovered(s: _State, outcome: str) -> bool:
        """A useful answer ends a timeout, unusable or blind spell; never-seeing ends by resting."""
        return outcome in ("seen", "unseen") and s.down != "never_sees"

    def rest_over(self, now: float) -> list[Transition]:
        """Cameras dropped for never seeing that have rested long enough: selectable again."""
        out = []
        for cid, s in self._cams.items():
            if s.down == "never_sees" and now - s.down_since >= self.config.rest_s:
                s.down, s.unseen = None, 0
                out.append(Transition(cid, True, "never_sees"))
        return out

    def unavailable(self) -> dict[str, str]:
        """Camera id -> reason, for the cameras that may not be selected now."""
        return {cid: "moved" if s.moved else s.down for cid, s in self._cams.items()  # type: ignore[misc]
                if s.down is not None or s.moved}

    def usable(self, alive: Iterable[str]) -> set[str]:
        down = self.unavailable()
        return {c for c in alive if c not in down}

    def forget(self, keep: Iterable[str]) -> None:
        """Drop the state of cameras no longer alive (bounded memory under flapping tokens); a moved
        camera's is kept (a node restarted under the head is not a repaired pose)."""
        keep = set(keep)
        for cid in [c for c, s in self._cams.items() if c not in keep and not s.moved]:
            del self._cams[cid]


class RateLimiter:
    """At most one log line per key and `interval` s; tells how many were held back meanwhile.

    Holds at most `max_keys` keys (the oldest are forgotten first), so junk keys cannot grow it."""

    def __init__(self, interval: float = 10.0, max_keys: int = 256):
        self.interval = interval
        self.max_keys = max_keys
        self._last: dict[object, float] = {}
        self._held: dict[object, int] = {}

    def allow(self, key: object, now: float) -> int | None:
        """None: hold this line back; else the number of lines held back since the last one."""
        last = self._last.get(key)
        if last is not None and now - last < self.interval:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last.pop(key, None)
        self._last[key] = now
        while len(self._last) > self.max_keys:
            oldest = next(iter(self._last))
            del self._last[oldest]
            self._held.pop(oldest, None)
        return self._held.pop(key, 0)

    def __len__(self) -> int:
        return len(self._last)
