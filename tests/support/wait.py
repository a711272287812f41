"""Waiting for something a real process or peer does, with a deadline instead of a fixed sleep."""

from __future__ import annotations

import subprocess
import time
from typing import Callable, Iterable, TypeVar

import pytest

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout: float = 15.0, interval: float = 0.02,
               what: str | Callable[[], str] = "the condition", procs: Iterable[subprocess.Popen] = ()) -> T:
    """Poll `predicate` until it returns something truthy, and return that; fail the test after
    `timeout` s, or as soon as one of `procs` has exited (it will not make the condition true; the
    failure shows what it wrote to its pipes).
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
    if not gone:
        pytest.fail(f"timed out after {timeout} s waiting for {detail}")
    pytest.fail(f"{_exited(gone[0])} while waiting for {detail}")


def _exited(proc: subprocess.Popen) -> str:
    """What an exited process said on the pipes the test gave it (its last 3000 characters)."""
    said = ""
    if proc.stdout is not None or proc.stderr is not None:
        try:
            said = "\n".join(str(part)[-3000:] for part in proc.communicate(timeout=5) if part)
        except (subprocess.TimeoutExpired, ValueError):  # a pipe a child of it still holds; or already read
            pass
    return f"process {proc.args!r} exited with {proc.returncode}" + (f":\n{said}" if said else "")
