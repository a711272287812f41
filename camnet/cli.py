"""What every camnet command does the same way at the command line (standard library only, so the
commands of every package use it; the network flags are `camnet.flags`):

- `OneLineParser` turns argparse's own errors (a missing flag, a bad choice, a value `number`
  refused) into a `camnet.errors.UserError`, so `run_cli` prints one line,
  ``error: --fps: must be <= 1000 (frames/s), got '5000'``, and exits with 2;
- `number(...)` is an argparse `type=`; `check_range`, `positive_float` and `nonnegative_float`
  check a value known only later (a bound from a file, a flag parsed as a plain float); all four
  say it in `camnet.fields.number_problem`'s words, as the files' checks do;
- signals: `interrupt_on_signals` makes SIGINT and SIGTERM end a command as Ctrl-C does ("interrupted",
  exit code 130, after its clean-up ran; never inside an import, see `_importing`),
  `interrupts_deferred` keeps such an interrupt out of a block that must not be cut (a frame's video
  chunk and its timestamp line, closing a session), and `on_stop_signals` lets a service (a node, a
  router) stop at its own pace instead;
- `run_command(module)`: a ``python -m`` entry point, interruptible from its first import on;
- `command_modules(table, argv)`: a dispatcher imports only the command it runs, so a command's
  engine (numba, zenoh, cryptography) loads only for that command and the modules import at the top.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from contextlib import contextmanager
from types import ModuleType
from typing import Callable, Iterator, Mapping, NoReturn, Sequence

from camnet.errors import UserError, run_cli
from camnet.fields import check_number, number_problem, shown

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C; a service manager's or `kill`'s stop
REDELIVER_S = 0.01  # s: a signal that lands in an import is sent again this much later


# ------------------------------------------------------------------ the one-line parser and numbers


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (UserError, exit code 2), not usage + message."""

    def error(self, message: str) -> NoReturn:
        if message.startswith("argument ") and ": " in message:
            flag, reason = message[len("argument "):].split(": ", 1)
            raise UserError(reason, source=flag.split("/")[0])  # "error: --fps: must be finite, got 'nan'"
        raise UserError(f"{message} (see {self.prog} --help)")


def number(minimum: float | None = None, maximum: float | None = None, *, integer: bool = False,
           above: float | None = None, unit: str = "") -> Callable[[str], float | int]:
    """An argparse type: a finite number (an integer when `integer`) in [minimum, maximum], or
    strictly above `above`; the error says which bound failed."""

    def parse(text: str) -> float | int:
        try:
            value: float | int = int(text) if integer else float(text)
        except ValueError:
            value = text  # type: ignore[assignment]  # refused below as "must be a number" / "an integer"
        reason = number_problem(value, integer=integer, minimum=minimum, maximum=maximum, above=above, unit=unit)
        if reason:
            raise argparse.ArgumentTypeError(f"{reason}, got {shown(text)}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in its messages
    return parse


def check_range(value: float, flag: str, minimum: float | None = None, maximum: float | None = None,
                unit: str = "") -> float:
    """A bound known only after a file is read (e.g. the room's size): one line naming the flag."""
    return check_number(value, flag, minimum=minimum, maximum=maximum, unit=unit)


def positive_float(value: float | None, flag: str, *, allow_none: bool = False) -> float | None:
    """A finite number > 0 from a flag parsed as a plain float, refused in `number`'s words."""
    if value is None and allow_none:
        return None
    return float(check_number(value, flag, above=0))


def nonnegative_float(value: float, flag: str) -> float:
    """A finite number >= 0 from a flag parsed as a plain float, refused in `number`'s words."""
    return float(check_range(value, flag, minimum=0))


# ------------------------------------------------------------------------------------ signals


class _Deferral:
    """The main thread's `interrupts_deferred` depth and the signal that arrived meanwhile."""

    depth = 0
    pending: int | None = None


_DEFERRAL = _Deferral()


def _interrupt(signum: int, frame) -> None:
    if _DEFERRAL.depth:  # inside interrupts_deferred(): raised when the block ends
        _DEFERRAL.pending = signum
        return
    if _importing(frame):  # raised once the import is over: the signal comes again shortly
        timer = threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    raise KeyboardInterrupt


def _importing(frame) -> bool:
    """Whether `frame` runs inside an import. A KeyboardInterrupt must not start there: an import's
    bare ``except:`` (OpenCV's loader has two) swallows it, and one escaping the text that
    dataclasses and namedtuple exec at import makes CPython end the process by SIGINT (status -2)
    even after the command caught it and chose 130."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib._bootstrap"):
            return True
        frame = frame.f_back
    return False


def interrupt_on_signals() -> None:
    """SIGINT (Ctrl-C) and SIGTERM (a service manager, `kill`) end the command as Ctrl-C does:
    KeyboardInterrupt, so its clean-up runs and `run_cli` prints "interrupted" and exits with 130.

    SIGINT is installed even when the process started with it ignored: a background job of a
    non-interactive shell (``cmd &`` in a script, a CI runner, a test started that way) inherits
    SIGINT ignored, and Python then leaves Ctrl-C and ``kill -INT`` without any effect."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _interrupt)


@contextmanager
def signals_interrupt() -> Iterator[None]:
    """`interrupt_on_signals` while inside; the previous handlers are restored on the way out."""
    previous = {sig: signal.signal(sig, _interrupt) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Inside, a SIGINT or SIGTERM handled by `interrupt_on_signals` waits for the block to end,
    then raises KeyboardInterrupt: for writes that must not stop half-way (the block should be
    short). Nested blocks raise at the outermost end; off the main thread (where signals are never
    handled) and under other handlers it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _DEFERRAL.depth += 1
    try:
        yield
    except BaseException:
        _DEFERRAL.depth -= 1
        if not _DEFERRAL.depth and _DEFERRAL.pending is not None:
            _DEFERRAL.pending = None
            raise KeyboardInterrupt  # the user's interrupt wins; the error stays as its context
        raise
    _DEFERRAL.depth -= 1
    if not _DEFERRAL.depth and _DEFERRAL.pending is not None:
        _DEFERRAL.pending = None
        raise KeyboardInterrupt


@contextmanager
def on_stop_signals(handler: Callable[[int], None]) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM call `handler(signum)` (a service stops at its own pace:
    sets an event, finishes its tick); the previous handlers are restored on the way out."""
    previous = {sig: signal.signal(sig, lambda signum, _frame: handler(signum)) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def run_command(module: str, argv: Sequence[str] | None = None) -> int:
    """A ``python -m`` entry point: `interrupt_on_signals` first, then `module.main(argv)` through
    `run_cli`. The command is imported inside, with interrupts deferred to the end of the import: a
    Ctrl-C during it (a second or more in a fresh clone, with no bytecode cache) is "interrupted" and
    130 too, never a traceback, and never lost in a library's bare ``except:`` (OpenCV's loader has
    two) with the command then running on as if nothing had been pressed."""
    interrupt_on_signals()

    def main(args: Sequence[str] | None) -> int:
        with interrupts_deferred():
            command = importlib.import_module(module)
        return command.main(args)

    return run_cli(main, argv)


def command_modules(table: Mapping[str, str], argv: Sequence[str] | None = None) -> list[ModuleType]:
    """The command modules (`table`: command name -> module) a dispatcher builds its parser from:
    only the one `argv` names when it names one (`clusterhead select` never loads the live head's
    zenoh or the keys' cryptography), else all of them (``--help``, a misspelt command)."""
    args = sys.argv[1:] if argv is None else list(argv)
    named = next((a for a in args if a in table), None)
    names = [named] if named is not None else list(table)
    return [importlib.import_module(table[name]) for name in names]
