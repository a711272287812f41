"""Who is there: the nodes' liveliness tokens (every room's, so a node started in the wrong room is
named, not just missed), their `NodeInfo` (and two nodes claiming one camera id), the scene's
shared cameras (`Scene.shared_cameras`: another room's node, found and asked under its home
room's keys), and the other heads of this room (their tokens, and estimates this head did not
publish). Callbacks run on zenoh's threads; what they share takes `_lock`."""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, Iterable, Mapping

import zenoh

from camnet import protocol as P
from clusterhead.live.stats import LinkReporter

log = logging.getLogger("clusterhead")

MAX_OTHER_HEADS = 64  # other heads' ids kept (junk tokens cannot grow the set)
MAX_ANSWERERS = 8  # nodes kept per camera id claimed


class Discovery:
    """The alive cameras of the scene, their nodes' info, and the room's other heads."""

    def __init__(self, session, room: str, scene_ids: Iterable[str], homes: Mapping[str, str], reporter: LinkReporter,
                 *, announce: bool, head_id: str):
        """`homes`: camera id -> the room whose node serves it (shared cameras only); `announce`:
        hold this head's token and watch for other heads (a head serving the room, not a tool)."""
        self.session, self.room, self.head_id = session, room, head_id
        self.scene_ids = set(scene_ids)
        self.homes = dict(homes)
        self.reporter = reporter
        self.infos: dict[str, P.NodeInfo] = {}
        self.on_view: Callable[[str, P.NodeInfo], None] | None = None  # told every info (its view change)
        self.other_heads: set[str] = set()
        self._answerers: dict[str, dict[str, str]] = {}  # camera -> {zenoh id of an answerer: hostname}
        self._alive: set[str] = set()
        self._seen: set[str] = set()  # cameras (of the scene) that appeared at least once
        self._lock = threading.Lock()
        self._changed = threading.Event()
        ll = session.liveliness()
        self.handles = [ll.declare_subscriber(P.liveliness_wildcard("*"), self.on_liveliness, history=True)]
        if announce:
            self.handles.append(ll.declare_token(P.head_key(room, head_id)))
            self.handles.append(ll.declare_subscriber(P.head_wildcard(room), self.on_head, history=True))
            self.handles.append(session.declare_subscriber(P.estimate_key(room), self.on_foreign_estimate,
                                                           allowed_origin=zenoh.Locality.REMOTE))

    def room_of(self, cid: str) -> str:
        """The room whose keys camera `cid` answers under: its home room when shared, else this one."""
        return self.homes.get(cid, self.room)

    # --- nodes' tokens
    def on_liveliness(self, sample) -> None:
        try:
            room, cam = P.parse_key(sample.key_expr)
        except P.ProtocolError as exc:
            self.reporter.drop("bad liveliness key", exc)
            return
        home = self.room_of(cam)
        appeared = sample.kind == zenoh.SampleKind.PUT
        if room != home:
            self._elsewhere(room, cam, home, appeared)
            return
        if self.scene_ids and cam not in self.scene_ids:
            self.reporter.reason("node not in scene")
            if appeared:  # its token going is no news
                self.reporter.warn_unknown(
                    "phantom", cam, "node %s is alive but not in the scene: ignored (add it to the scene, or fix the "
                    "node's camera id)", cam, many=f"%d more tokens of nodes alive in room {self.room!r} but not in "
                    "the scene (%s): ignored (many ids at once: a local process declaring junk tokens?)")
            return
        self._token(cam, appeared)

    def _token(self, cam: str, appeared: bool) -> None:
        with self._lock:
            before = cam in self._alive
            if appeared:
                self._alive.add(cam)
            else:
                self._alive.discard(cam)
                self.infos.pop(cam, None)
                self._answerers.pop(cam, None)
        if before == appeared:
            return
        warn = self.reporter.warn
        if appeared and cam not in self._seen:
            self._seen.add(cam)
            log.info("node %s appeared", cam)
        elif appeared:
            warn(("appeared", cam), "node %s appeared again", cam)
        else:
            warn(("lost", cam), "node %s lost (its liveliness token is gone)", cam)
        self.reporter.event(cam, "appeared" if appeared else "lost")
        self._changed.set()

    def _elsewhere(self, room: str, cam: str, home: str, appeared: bool) -> None:
        """A token under a room the scene does not serve this camera in: named, ignored."""
        self.reporter.reason("node in another room")
        if not appeared:
            return
        many = ("%d more tokens of this head's cameras alive in other rooms (%s): ignored (many at once: a local "
                "process declaring junk tokens?)")
        if home != self.room:
            self.reporter.warn_unknown(
                "room", f"{room}/{cam}", "node %s is alive in room %r, but the scene shares it from room %r (its "
                "cameras entry's room): ignored; start the node with --room %s, or fix the scene", cam, room, home,
                home, many=many)
        elif cam in self.scene_ids or not self.scene_ids:
            self.reporter.warn_unknown(
                "room", f"{room}/{cam}", "node %s is alive in room %r, but this head serves room %r (the scene's "
                "[room] name): ignored; start the node with --room %s, or give its cameras entry room = %r (a "
                "shared camera)", cam, room, self.room, self.room, room, many=many)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def wait_for(self, ids: Iterable[str], timeout: float) -> set[str]:
        """Block until all `ids` are alive or `timeout` passes; returns the alive set."""
        want = set(ids)
        deadline = time.monotonic() + timeout
        while True:
            alive = self.alive()
            if want <= alive or time.monotonic() >= deadline:
                return alive
            self._changed.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self._changed.clear()

    # --- other heads
    def on_head(self, sample) -> None:
        other = str(sample.key_expr).rsplit("/", 1)[-1]
        if other == self.head_id:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            if len(self.other_heads) < MAX_OTHER_HEADS:
                self.other_heads.add(other)
            self.reporter.warn_unknown(
                "head", other, "another cluster head serves room %r: %s (this one is %s); two heads publish "
                "interleaved estimates: stop one of them", self.room, other, self.head_id,
                many=f"%d more tokens of other cluster heads in room {self.room!r} (%s): two heads publish "
                "interleaved estimates, and many at once is a local process declaring junk tokens")
        elif other in self.other_heads:
            self.other_heads.discard(other)
            self.reporter.warn_unknown("head gone", other, "the other cluster head %s of room %r is gone", other,
                                       self.room, many="%d more other cluster heads gone (%s)", level=logging.INFO)

    def on_foreign_estimate(self, sample) -> None:
        with self.reporter.lock:
            self.reporter.stats.foreign_estimates += 1
        try:
            est = P.Estimate.from_bytes(sample.payload)
            what = f"tick {est.tick}, asking {', '.join(est.cameras_asked) or 'nobody'}"
        except P.ProtocolError as exc:
            what = f"malformed: {exc}"
        self.reporter.warn("foreign estimate", "an estimate on %s that this head did not publish (%s): another head "
                           "or a forger publishes in room %r; observers see both", P.estimate_key(self.room), what,
                           self.room)

    # --- the nodes' info
    def fetch_info(self, ids: Iterable[str], timeout: float = 1.0, *, refresh: bool = False) -> None:
        """Ask nodes for their NodeInfo without waiting (answers land in `infos`); every answerer
        is heard, so two nodes claiming one camera id are named."""
        for cid in ids:
            if cid in self.infos and not refresh:
                continue
            self.session.get(P.info_key(self.room_of(cid), cid), lambda reply, cid=cid: self.on_info(cid, reply),
                             target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                             timeout=timeout)

    def on_info(self, cid: str, reply) -> None:
        if reply.ok is None:
            return
        try:
            info = P.NodeInfo.from_bytes(reply.ok.payload)
        except P.ProtocolError as exc:
            self.reporter.drop(f"info from {cid}", exc)
            return
        if info.camera_id != cid:
            self.reporter.drop(f"unexpected info from {cid}", f"it is for {info.camera_id}")
            return
        self.infos[cid] = info
        if self.on_view is not None:
            self.on_view(cid, info)
        with self._lock:
            answerers = self._answerers.setdefault(cid, {})
            if len(answerers) < MAX_ANSWERERS:
                answerers[str(reply.replier_id)] = info.hostname
            claims = dict(answerers)
        if len(claims) > 1:
            hosts = ", ".join(f"{h} (zenoh id {z[:8]})" for z, h in sorted(claims.items(), key=lambda kv: kv[1]))
            self.reporter.warn(("duplicate", cid), "%d nodes claim camera %s: %s; give each camera its own id in "
                               "its node.toml", len(claims), cid, hosts)

    def duplicates(self) -> dict[str, list[str]]:
        """Camera id -> the hostnames of its answerers, for the cameras more than one node claims."""
        with self._lock:
            return {c: sorted(a.values()) for c, a in self._answerers.items() if len(a) > 1}

    def image_sizes(self) -> dict[str, tuple[int, int]]:
        """Camera id -> (width, height) from the nodes' info replies."""
        return {cid: tuple(info.resolution) for cid, info in self.infos.items()}
