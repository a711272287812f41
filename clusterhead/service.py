"""Transitional shim: the service was split (clusterhead.core.planning, clusterhead.link,
clusterhead.live, clusterhead.commands.run). Deleted once nothing imports it."""

from __future__ import annotations

from clusterhead.commands.run import add_parser as register  # noqa: F401
from clusterhead.core.planning import (  # noqa: F401
    Candidates, Head, HeadConfig, PreparedFusion, TickPlan, fuse, make_estimate, plan_tick, prepare_fusion,
    symmetric_kl,
)
from clusterhead.link import LinkStats, NodeEvent, NodeLink, OccluderPriorFeed  # noqa: F401
from clusterhead.live import DEFAULT_MAX_AGE, DEFAULT_QUERY_TIMEOUT, FrameLock, TickRecord, summarize  # noqa: F401

Plan = TickPlan  # the old name, until replay moves to clusterhead.core.planning
