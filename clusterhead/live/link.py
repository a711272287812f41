"""The head's zenoh link to the nodes, made of the parts it owns, each its own module:

- `discovery`: the nodes' liveliness tokens, their `NodeInfo`, the scene's shared cameras, the
  other heads of the room;
- `queries`: one querier per camera, parallel queries with a deadline, the answers' checks, and
  each camera's health (`clusterhead.core.health`: the cameras the head may select are the alive
  ones that answer usefully, `NodeLink.candidates`);
- `clocks`: the clock book (each node's measured offset, by `clusterhead.live.monitor`: the head
  works on its own clock, converting its nearest-frame requests into the node's and the answers'
  capture times back);
- `occluders`: the moving-occluder priors another tracker may publish;
- `stats`: what they count (`LinkStats`), the node events, the rate-limited warnings.

`NodeLink` opens them on one session, publishes the estimates and holds the head's own token.
Every payload is `camnet.protocol`'s (docs/protocol.md). A shared camera
(`camnet.scene.Camera.home_room`) is another room's node: the link waits for its token, queries
it, asks its info and its clock under its home room's keys, and accepts measurements naming that
room. Times are `time.time()` seconds.
"""

from __future__ import annotations

import os
import re
import socket
from collections import deque
from typing import Callable, Iterable, Mapping

from camnet import protocol as P
from clusterhead.core.clock import ClockSample
from clusterhead.core.health import HealthConfig
from clusterhead.live.clocks import ClockBook
from clusterhead.live.discovery import Discovery
from clusterhead.live.occluders import OccluderPriorFeed
from clusterhead.live.queries import QueryPath
from clusterhead.live.stats import LinkStats, NodeEvent, LinkReporter

__all__ = ["LinkStats", "NodeEvent", "NodeLink", "OccluderPriorFeed", "default_head_id"]


def default_head_id() -> str:
    """This head's id on `head_key`: host and process, as a key chunk."""
    raw = f"{socket.gethostname()}-{os.getpid()}"
    return (re.sub(r"[^A-Za-z0-9_.\-]", "_", raw).lstrip("_.-") or "head")[:64]


class NodeLink:
    """Discovery, queries and their health, the clock book and the estimates' publication, on one session."""

    def __init__(self, session, room: str, scene_ids: Iterable[str] = (),
                 on_event: Callable[[NodeEvent], None] | None = None, *, health: HealthConfig | None = None,
                 announce: bool = True, head_id: str | None = None, homes: Mapping[str, str] | None = None):
        """`announce`: this is a head serving the room (its token, other heads watched), not a tool
        looking at it; `head_id`: its id on `head_key` (default: host and process); `homes`: the
        scene's shared cameras, camera id -> the room whose node serves it (`Scene.shared_cameras`)."""
        self.session = session
        self.room = room
        self.scene_ids = set(scene_ids)
        homes = {c: r for c, r in (homes or {}).items() if r != room}  # one dict lookup per query
        self.head_id = head_id or default_head_id()
        self.reporter = LinkReporter(on_event)
        self.stats: LinkStats = self.reporter.stats
        self.events: deque[NodeEvent] = self.reporter.events
        self.clocks = ClockBook(4 * max(len(self.scene_ids), 16))
        self.discovery = Discovery(session, room, self.scene_ids, homes, self.reporter, announce=announce,
                                   head_id=self.head_id)
        self.queries = QueryPath(session, room, homes, self.clocks, self.reporter, health)
        self.discovery.on_view = self.queries.view_report  # a camera bumped since calibration is not selected
        self.other_heads: set[str] = self.discovery.other_heads  # the same set, kept up to date by discovery
        self.infos: dict[str, P.NodeInfo] = self.discovery.infos
        self._estimates = session.declare_publisher(P.estimate_key(room))
        self._handles = [self._estimates, *self.discovery.handles]

    def room_of(self, cid: str) -> str:
        """The room whose keys camera `cid` answers under: its home room when shared, else this one."""
        return self.discovery.room_of(cid)

    def alive(self) -> set[str]:
        return self.discovery.alive()

    def candidates(self) -> set[str]:
        """The alive cameras the head may select: alive, and not unavailable for their answers."""
        return self.queries.candidates(self.discovery.alive())

    def unavailable(self) -> dict[str, str]:
        """The alive cameras that may not be selected now -> why."""
        return self.queries.unavailable(self.discovery.alive())

    def wait_for(self, ids: Iterable[str], timeout: float) -> set[str]:
        """Block until all `ids` are alive or `timeout` passes; returns the alive set."""
        return self.discovery.wait_for(ids, timeout)

    def fetch_info(self, ids: Iterable[str], timeout: float = 1.0, *, refresh: bool = False) -> None:
        """Ask nodes for their NodeInfo without waiting (`Discovery.fetch_info`)."""
        self.discovery.fetch_info(ids, timeout, refresh=refresh)

    def image_sizes(self) -> dict[str, tuple[int, int]]:
        """Camera id -> (width, height) from the nodes' info replies."""
        return self.discovery.image_sizes()

    def duplicates(self) -> dict[str, list[str]]:
        """Camera id -> the hostnames of its answerers, for the cameras more than one node claims."""
        return self.discovery.duplicates()

    def query(self, requests: Mapping[str, P.MeasurementRequest], timeout: float,
              max_age: float | None = None, *, record: bool | str = True) -> dict[str, P.Measurement | None]:
        """Ask each camera at once, at most `timeout` s in all (`QueryPath.query`); missing or bad answers are None."""
        return self.queries.query(requests, timeout, max_age, record=record)

    def add_clock_sample(self, cid: str, sample: ClockSample) -> ClockSample:
        """Another exchange with `cid`'s node; returns the filtered best."""
        return self.clocks.add(cid, sample)

    def offset(self, cid: str) -> float:
        """s the node's clock is ahead of the head's (0 until measured)."""
        return self.clocks.offset(cid)

    def clock_table(self) -> dict[str, ClockSample]:
        return self.clocks.table()

    def publish(self, estimate: P.Estimate) -> None:
        self._estimates.put(estimate.to_bytes())

    def close(self) -> None:
        self.reporter.unknown.flush()  # the unknown ids counted since the last line are said before the summary
        self.queries.close()
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - session already closed
                pass
