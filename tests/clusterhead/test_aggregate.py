"""Warnings about unknown ids, said once however many (clusterhead.live.aggregate)."""

from __future__ import annotations

import logging
import time

from clusterhead.live.aggregate import AggregatedWarnings

MANY = "%d more unknown ids (%s)"


def _lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records]


def test_the_first_id_is_named_at_once_and_the_rest_told_in_one_line(caplog):
    caplog.set_level(logging.INFO)
    warn = AggregatedWarnings(logging.getLogger("t"), every=0.5, first_delay=0.05)
    for i in range(500):
        warn.warn("phantom", f"junk{i}", "node %s is unknown", f"junk{i}", many=MANY)
    assert _lines(caplog) == ["node junk0 is unknown"]  # at once: a misconfigured node is named while one looks
    time.sleep(0.2)
    assert _lines(caplog) == ["node junk0 is unknown", "499 more unknown ids (junk1, junk2, junk3, junk4, ..., junk499)"]


def test_a_sustained_flood_is_one_line_per_window_and_a_quiet_window_names_again(caplog):
    caplog.set_level(logging.INFO)
    warn = AggregatedWarnings(logging.getLogger("t"), every=0.2, first_delay=0.05)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        warn.warn("phantom", "junk", "node %s is unknown", "junk", many=MANY)
        time.sleep(0.002)
    time.sleep(0.25)
    lines = _lines(caplog)
    assert lines[0] == "node junk is unknown" and 2 <= len(lines) <= 5, lines
    assert all(line.startswith(tuple("0123456789")) for line in lines[1:])
    time.sleep(0.25)  # a quiet window: the next one is news again
    warn.warn("phantom", "cam99", "node %s is unknown", "cam99", many=MANY)
    assert _lines(caplog)[-1] == "node cam99 is unknown"


def test_kinds_are_apart_and_flush_says_what_is_pending(caplog):
    caplog.set_level(logging.INFO)
    warn = AggregatedWarnings(logging.getLogger("t"), every=10.0, first_delay=5.0)
    warn.warn("phantom", "a", "node %s", "a", many=MANY)
    warn.warn("head", "h", "head %s", "h", many="%d more heads (%s)")
    warn.warn("phantom", "b", "node %s", "b", many=MANY)
    assert _lines(caplog) == ["node a", "head h"]
    warn.flush()
    assert _lines(caplog) == ["node a", "head h", "1 more unknown ids (b)"]
    warn.warn("phantom", "c", "node %s", "c", many=MANY)  # after the flush: counted, no timer left behind
    assert len(_lines(caplog)) == 3
