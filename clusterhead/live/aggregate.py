"""Warnings about ids the head does not know (a node not in the scene, a node of another room,
another head), said once however many there are: the first id of a kind is named at once (a
misconfigured node is named while the user looks), every further one within the window is only
counted, and all of them are told in one line a second later, then at most one line per `every`
seconds while they keep coming. Hundreds of junk liveliness tokens from a local process give two
lines, not one per token, and hold a few counters and example ids, not a table per token."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

EXAMPLES = 4  # ids named in a line about many
FIRST_DELAY = 1.0  # s from the first id past the named one to the line about them all


@dataclass
class _Kind:
    named_at: float | None = None  # monotonic s when an id of this kind was last named alone
    told_at: float | None = None  # when the line about many was last said
    count: int = 0  # ids (tokens) counted since the last line
    examples: list[str] = field(default_factory=list)
    latest: str = ""
    timer: threading.Timer | None = None


class AggregatedWarnings:
    """One kind of unknown id per key (`warn(kind, item, ...)`), each said once per window (module docstring)."""

    def __init__(self, logger: logging.Logger, every: float = 10.0, first_delay: float = FIRST_DELAY):
        self.log, self.every, self.first_delay = logger, every, first_delay
        self._kinds: dict[str, _Kind] = {}
        self._lock = threading.Lock()
        self._closed = False

    def warn(self, kind: str, item: str, message: str, *args, many: str, level: int = logging.WARNING) -> None:
        """`message % args` names `item` when it is the first of `kind` in `every` s; else `item`
        is counted, and said with the others in `many` ("%d ... (%s)": how many, which)."""
        now = time.monotonic()
        with self._lock:
            k = self._kinds.setdefault(kind, _Kind())
            alone = k.named_at is None or (now - k.named_at >= self.every and k.count == 0)
            if alone:
                k.named_at = now
            else:
                k.count += 1
                k.latest = item
                if item not in k.examples and len(k.examples) < EXAMPLES:
                    k.examples.append(item)
                if k.timer is None and not self._closed:
                    due = self.first_delay if k.told_at is None else max(self.first_delay,
                                                                         k.told_at + self.every - now)
                    k.timer = threading.Timer(due, self._tell, (kind, many, level))
                    k.timer.daemon = True
                    k.timer.start()
        if alone:
            self.log.log(level, message, *args)

    def _tell(self, kind: str, many: str, level: int) -> None:
        with self._lock:
            k = self._kinds[kind]
            count, examples, latest = k.count, list(k.examples), k.latest
            k.count, k.examples, k.timer, k.told_at = 0, [], None, time.monotonic()
            k.named_at = k.told_at
        if count:
            if latest not in examples:
                examples.append(f"..., {latest}")
            self.log.log(level, many, count, ", ".join(examples))

    def flush(self) -> None:
        """Say what is pending now (at the end of a run) and schedule nothing more."""
        with self._lock:
            self._closed = True
            pending = [(kind, k.timer) for kind, k in self._kinds.items() if k.timer is not None]
        for kind, timer in pending:
            timer.cancel()
            self._tell(kind, *timer.args[1:])
