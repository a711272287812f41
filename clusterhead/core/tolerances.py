"""The head's named time tolerances, in one place (seconds, on the head's clock).

A capture time can never be later than the moment its answer arrives, but clocks are measured,
not exact: each tolerance says how far into the future a timestamp may lie before it is refused,
and what refusing it costs. They differ on purpose: an answer refused is a frame lost, so the link
allows for the measured offset's error; a timestamp learnt by the frame lock sets every following
tick's schedule, so it is held to the scheduling's own precision.
"""

from __future__ import annotations

ANSWER_FUTURE_TOLERANCE = 0.05
"""An answer captured later than this past the head's "now" is impossible (its node's clock is
ahead, uncorrected): dropped, counted as `future`, and a warning names the camera
(`clusterhead.live.queries`)."""

SCHEDULE_FUTURE_TOLERANCE = 0.005
"""A capture time later than now by more than this is not learnt as the camera's frame clock
(`clusterhead.core.framelock.FrameLock.observe`): one bad timestamp cannot hold the schedule."""
