"""Which tier a test is in. Three, by two markers (pyproject.toml registers them):

- `process`: the test starts a process or opens a socket (node and head processes, zenoh peers,
  gcc). Set here, at collection, when the test function, a fixture it uses, or a test-side function
  or class they call (tests/support's helpers, a module's `_run` or `Head`; followed transitively)
  uses `subprocess`, `socket`, `zenoh` or `multiprocessing`, or imports from them; by hand otherwise.
- `slow`: neither, but over a second (a Monte-Carlo reference, a rendered session); by hand.
- neither: the fast tier, `make test-fast` (`-m "not process and not slow"`).

Library code is not followed (clusterhead/nodes.py names subprocess for its launcher, not for every
caller): a test that starts processes through the library alone is caught by the guard
(tests/support/isolation.py), in every run, and then marked `@pytest.mark.process` by hand."""

from __future__ import annotations

import dis
import inspect
from types import CodeType, FunctionType
from typing import Any, Iterable

import pytest

from tests.support.isolation import MARK

PROCESS_MODULES = frozenset({"subprocess", "socket", "zenoh", "multiprocessing"})
# Not followed: the guard names sockets to refuse them, and waiting starts nothing (it reads what an
# exited process wrote, so it names subprocess).
NOT_FOLLOWED = ("tests.support.isolation", "tests.support.tiers", "tests.support.wait")


def _test_side(obj: Any) -> bool:
    module = getattr(obj, "__module__", None) or ""
    return module.startswith("tests.") and not module.startswith(NOT_FOLLOWED)


def _codes(code: CodeType) -> Iterable[CodeType]:
    yield code
    for const in code.co_consts:
        if isinstance(const, CodeType):
            yield from _codes(const)


def _process_side(value: Any) -> bool:
    """A module among PROCESS_MODULES, or something imported from one (`from subprocess import run`)."""
    name = value.__name__ if inspect.ismodule(value) else getattr(value, "__module__", None)
    return isinstance(name, str) and name.split(".")[0] in PROCESS_MODULES


def _imports(code: CodeType, module: str) -> bool:
    """Whether `code` imports `module` itself (`import zenoh` inside a function), not just names an attribute."""
    return any(i.opname == "IMPORT_NAME" and i.argval.split(".")[0] == module for i in dis.get_instructions(code))


class Reach:
    """Memoised walk over the test-side code a test can call. A name counts by what it is bound to in
    the function's module (so `sock.socket`, an attribute, is not the socket module, and `import
    subprocess as sp` is), or, for a module imported inside the function, by the import."""

    def __init__(self) -> None:
        self._known: dict[int, bool] = {}

    def function(self, fn: Any) -> bool:
        fn = inspect.unwrap(fn)
        if not isinstance(fn, FunctionType):
            return False
        key = id(fn.__code__)
        if key not in self._known:
            self._known[key] = False  # a recursion back here adds nothing
            self._known[key] = any(self._reaches(fn.__globals__, code, name) for code in _codes(fn.__code__)
                                   for name in code.co_names)
        return self._known[key]

    def _reaches(self, namespace: dict, code: CodeType, name: str) -> bool:
        value = namespace.get(name)
        if value is None:
            root = name.split(".")[0]
            return root in PROCESS_MODULES and _imports(code, root)
        if _process_side(value):
            return True
        if not _test_side(value):
            return False
        if inspect.isclass(value):
            return any(self.function(v) for klass in value.__mro__ if _test_side(klass) for v in vars(klass).values()
                       if isinstance(v, FunctionType))
        return self.function(value)


REACH = Reach()


def starts_processes(item: pytest.Item) -> bool:
    """Whether `item` (a collected test function) reaches a process or socket through test-side code."""
    fn = getattr(item, "function", None)
    if fn is not None and REACH.function(fn):
        return True
    info = getattr(item, "_fixtureinfo", None)
    for defs in (info.name2fixturedefs.values() if info else ()):
        if defs and _test_side(defs[-1].func) and REACH.function(defs[-1].func):
            return True
    return False


def classify(items: list[pytest.Item]) -> None:
    """Mark every test that reaches processes `process` (those marked by hand stay so)."""
    for item in items:
        if item.get_closest_marker(MARK) is None and starts_processes(item):
            item.add_marker(MARK)


SLOW_MARK = "slow"
OVER_S = 1.5  # a fast-tier test over this (set-up, call and tear-down) is listed at the end of `make test-fast`


class Timings:
    """How long each fast-tier test took, so that `make test-fast` names the ones that grew slow (a
    name, not a failure: timing under load is no verdict, but the tier's budget is 60 s)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, report: pytest.TestReport) -> None:
        if MARK in report.keywords or SLOW_MARK in report.keywords:
            return
        self.seconds[report.nodeid] = self.seconds.get(report.nodeid, 0.0) + report.duration

    def over(self) -> list[tuple[float, str]]:
        return sorted(((s, n) for n, s in self.seconds.items() if s > OVER_S), reverse=True)


TIMINGS = Timings()
