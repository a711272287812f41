"""The moving-occluder priors another tracker may publish on `occluders_key(room)` (optional):
the newest `camnet.protocol.OccluderPriors` as `GaussianPrior`s (scene units); a malformed
message is dropped and counted (`clusterhead.live.stats.LinkReporter.drop`)."""

from __future__ import annotations

import numpy as np

from camnet import protocol as P
from camnet.scene import GaussianPrior
from clusterhead.live.stats import LinkReporter


class OccluderPriorFeed:
    """The newest occluder priors received (`priors`, None until one arrives)."""

    def __init__(self, session, room: str, reporter: LinkReporter):
        """`reporter`: where a malformed message is counted (the link's, `NodeLink.reporter`)."""
        self.priors: tuple[GaussianPrior, ...] | None = None
        self.received = 0
        self.reporter = reporter
        self._sub = session.declare_subscriber(P.occluders_key(room), self.on_sample)

    def on_sample(self, sample) -> None:
        try:
            msg = P.OccluderPriors.from_bytes(sample.payload)
        except P.ProtocolError as exc:
            self.reporter.drop("malformed occluder priors", exc)
            return
        self.received += 1
        self.priors = tuple(GaussianPrior(np.array(m, float), np.array(c, float)) for m, c in zip(msg.means, msg.covs))

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - session already closed
            pass
