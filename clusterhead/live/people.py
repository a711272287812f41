"""The live head's outputs about everyone in the room (issue 20, item 5): the tracks in each
`Estimate`, and the tracks published as `OccluderPriors` on `occluders_key(room)` unless another
tracker publishes there (then the head defers to it, and says so once).

The head's own priors go out to remote subscribers only (`zenoh.Locality.REMOTE`), so its own
`OccluderPriorFeed` never mistakes them for an outside tracker's: any message the feed receives
is another publisher's."""

from __future__ import annotations

import logging
from dataclasses import replace

import zenoh

from camnet import protocol as P
from clusterhead.core.crowd_head import CrowdHead
from clusterhead.live.occluders import OccluderPriorFeed

log = logging.getLogger("clusterhead")

OUTSIDE_SILENT_S = 2.0
"""s without a message from the outside tracker before the head publishes its own priors again."""


class PeopleOutput:
    """Adds the head's tracks to its estimates and publishes them as occluder priors."""

    def __init__(self, session, room: str, head: CrowdHead, feed: OccluderPriorFeed):
        self.room, self.head, self.feed = room, head, feed
        self.published = 0
        self.deferring = False
        self._seen = feed.received
        self._outside_at: float | None = None
        self._pub = session.declare_publisher(P.occluders_key(room), allowed_destination=zenoh.Locality.REMOTE)

    def estimate(self, est: P.Estimate) -> P.Estimate:
        """The tick's estimate with every tracked person (the target first, id 0)."""
        return replace(est, tracks=tuple(r.to_wire() for r in self.head.reports))

    def publish(self, now: float) -> bool:
        """Publish the tracks as occluder priors (time.time() `now`), unless another tracker has
        published within OUTSIDE_SILENT_S s; True when published."""
        if self.feed.received != self._seen:
            self._seen = self.feed.received
            self._outside_at = now
        outside = self._outside_at is not None and now - self._outside_at < OUTSIDE_SILENT_S
        if outside != self.deferring:
            self.deferring = outside
            if outside:
                log.info("occluder priors: another tracker publishes on %s; the head defers to it and does not "
                         "publish its tracks there", P.occluders_key(self.room))
            else:
                log.info("occluder priors: the other tracker has been silent for %.0f s; the head publishes its "
                         "tracks on %s again", OUTSIDE_SILENT_S, P.occluders_key(self.room))
        if outside or not self.head.reports:
            return False
        self._pub.put(self.head.occluder_priors_out(self.room, now).to_bytes())
        self.published += 1
        return True

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:  # noqa: BLE001 - session already closed
            pass
