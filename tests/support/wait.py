"""Waiting for something a real process or peer does, with a deadline instead of a fixed sleep."""

from __future__ import annotations

import subprocess
import time
from typing import Callable, Iterable, TypeVar

import pytest

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout: float = 15.0, interval: float = 0.05,
               what: str | Callable[[], str] = "the condition", procs: Iterable[subprocess.Popen] = ()) -> T:
    """Poll `predicate` until it returns something truthy, and return that; fail the test after
    `timeout` s, or as soon as one of `procs` has exited (it will not make the condition true).
    `what` names the condition in the failure (a callable: called then, e.g. to attach logs)."""
    procs = tuple(procs)
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        gone = [p for p in procs if p.poll() is not None]
        if gone or time.monotonic() >= deadline:
            break
        time.sleep(interval)
    detail = what() if callable(what) else what
    why = (f"process {gone[0].args!r} exited with {gone[0].returncode}" if gone
           else f"timed out after {timeout} s")
    pytest.fail(f"{why} waiting for {detail}")
