"""Opening the head's zenoh session, its failure said in one line (which endpoint, and why)."""

from __future__ import annotations

import re

import zenoh


class ZenohSessionError(RuntimeError):
    """The zenoh session could not be opened (a port in use, an address this machine does not
    have, unusable TLS files): `reason` is one line for the user."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def session_error(exc: Exception) -> ZenohSessionError:
    """zenoh's error (with its Rust source locations) as one line: which endpoint, and why."""
    text = str(exc)
    m = re.search(r"bound to (\S+?):? \[[^\]]*?: ([^\]]*?) \(os error \d+\)", text)
    if m:
        return ZenohSessionError(f"cannot listen on {m[1]}: {m[2]}")
    return ZenohSessionError("cannot open the zenoh session: " + re.sub(r" at /\S+", "", text).strip()[:300])


def open_session(conf):
    """`zenoh.open(conf)`, its failure a ZenohSessionError."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise session_error(exc) from None
