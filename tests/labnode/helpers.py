"""Helpers for the lab-node tests: asking a node over zenoh (ports, waiting and node processes are
tests/support's)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"


def alive_cameras(session, room: str) -> set[str]:
    from camnet.protocol import camera_id_from_key, liveliness_wildcard

    out = set()
    for reply in session.liveliness().get(liveliness_wildcard(room), timeout=1.0):
        if reply.ok is not None:
            out.add(camera_id_from_key(reply.ok.key_expr))
    return out


def get_one(session, key: str, payload: bytes | None = None, timeout: float = 2.0):
    """(ok_bytes or None, err_bytes or None) of the first reply to a query."""
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes(), None
        return None, reply.err.payload.to_bytes()
    return None, None
