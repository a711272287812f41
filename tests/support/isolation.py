"""The fast tier's guarantee, enforced: a test that is not marked `process` may not open a socket,
start a process or open a zenoh session (nor serve Rerun, nor start a worker pool). The guard is on for every unmarked test in every run
(`make test` and `make test-fast` alike), so a new test that starts a node or a peer fails loudly the
first time it runs unmarked, in CI too, instead of slowing the fast tier down or hanging it."""

from __future__ import annotations

import os
import socket
import subprocess
import threading
from contextlib import contextmanager
from typing import Any, Iterator

MARK = "process"  # the tier that may start processes and open sockets (`make test` only)
HOW_TO_MARK = (f"mark the test `@pytest.mark.{MARK}` (or its module `pytestmark = pytest.mark.{MARK}`) "
               "so that it runs in `make test` only (tests/support/tiers.py)")


class UnmarkedProcessError(RuntimeError):
    """A test outside the `process` tier opened a socket or started a process."""


class Guard:
    """Patches the ways a test reaches another process or the network; `armed()` holds them on.

    Only the threads of the running test trip it (the calling thread and threads it started): a
    daemon left behind by an earlier `process` test (a zenoh callback, a reaper) is not the fast
    test's doing. What was tripped is kept, so a library that swallows the error (an
    `except Exception` around a subprocess) does not hide it: `tripped()` reports it after the test."""

    def __init__(self) -> None:
        self._tripped: list[str] = []
        self._threads_before: set[int] = set()
        self._originals: list[tuple[Any, str, Any, bool]] = []

    def _trip(self, what: str) -> None:
        me = threading.current_thread()
        if me is not threading.main_thread() and id(me) in self._threads_before:
            return
        message = f"{what} in a test not marked `{MARK}`: {HOW_TO_MARK}"
        self._tripped.append(message)
        raise UnmarkedProcessError(message)

    def _patch(self, owner: Any, name: str, what: str) -> None:
        original = getattr(owner, name, None)
        if original is None:
            return
        guard = self

        def refused(*args, **kwargs):
            guard._trip(what)
            return original(*args, **kwargs)

        self._originals.append((owner, name, original, name in vars(owner)))
        setattr(owner, name, refused)

    def _install(self) -> None:
        for name in ("bind", "connect", "connect_ex"):
            self._patch(socket.socket, name, f"socket.{name}")
        self._patch(subprocess.Popen, "__init__", "subprocess.Popen (or run, check_output)")
        for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system"):
            self._patch(os, name, f"os.{name}")
        import multiprocessing.util  # spawn-context pools start workers here, not through Popen

        self._patch(multiprocessing.util, "spawnv_passfds", "a multiprocessing worker")
        import zenoh  # native sockets, invisible to the socket module

        for name in ("open", "scout"):
            self._patch(zenoh, name, f"zenoh.{name}")
        import rerun  # native gRPC sockets and the viewer process

        for name in ("connect_grpc", "serve_grpc", "serve_web_viewer", "spawn", "GrpcServerSink", "GrpcSink"):
            self._patch(rerun, name, f"rerun.{name}")
        for name in ("connect_grpc", "serve_grpc", "serve_web_viewer", "spawn"):
            self._patch(rerun.RecordingStream, name, f"rerun.RecordingStream.{name}")

    def _uninstall(self) -> None:
        while self._originals:
            owner, name, original, own = self._originals.pop()
            if own:
                setattr(owner, name, original)
            else:  # inherited (socket.socket's methods are _socket.socket's): drop the shadow
                delattr(owner, name)

    @contextmanager
    def armed(self) -> Iterator[None]:
        self._threads_before = {id(t) for t in threading.enumerate()}
        self._install()
        try:
            yield
        finally:
            self._uninstall()

    def tripped(self) -> list[str]:
        """What the test did that it may not (and forget it)."""
        out, self._tripped = self._tripped, []
        return out

    @contextmanager
    def expect_trip(self) -> Iterator[list[str]]:
        """For the guard's own tests: the block must trip the guard; the trip is not held against the test."""
        before = len(self._tripped)
        seen: list[str] = []
        try:
            yield seen
        except UnmarkedProcessError:
            pass
        seen.extend(self._tripped[before:])
        del self._tripped[before:]
        if not seen:
            raise AssertionError("the fast tier's guard did not trip")


GUARD = Guard()

