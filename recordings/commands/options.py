"""Numeric command-line options checked like file fields: type, finiteness and a documented range,
refused in one line naming the flag (exit code 2), never a traceback or a silent default.

`number(...)` is an argparse `type=`; `OneLineParser` turns argparse's own errors (a missing flag,
a bad choice, a value `number` refused) into a `camnet.errors.UserError`, so `run_cli` prints one
line, ``error: --fps: must be <= 1000 (frames/s), got '5000'``, and exits with 2. The `calibrate`
commands use them too.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable, NoReturn

from camnet.errors import UserError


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
        kind = "an integer" if integer else "a number"
        try:
            value: float | int = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {kind}{_unit(unit)}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if above is not None and not value > above:
            raise argparse.ArgumentTypeError(f"must be > {above:g}{_unit(unit)}, got {text!r}")
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum:g}{_unit(unit)}, got {text!r}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum:g}{_unit(unit)}, got {text!r}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in its messages
    return parse


def _unit(unit: str) -> str:
    return f" ({unit})" if unit else ""


def check_range(value: float, flag: str, minimum: float | None = None, maximum: float | None = None,
                unit: str = "") -> float:
    """A bound known only after a file is read (e.g. the room's size): one line naming the flag."""
    if minimum is not None and value < minimum:
        raise UserError(f"must be >= {minimum:g}{_unit(unit)}, got {value:g}", source=flag)
    if maximum is not None and value > maximum:
        raise UserError(f"must be <= {maximum:g}{_unit(unit)}, got {value:g}", source=flag)
    return value


def sigterm_as_interrupt() -> None:
    """SIGTERM (a service manager, `kill`) ends a command like Ctrl-C: `run_cli` prints
    "interrupted" and exits with 130, after the command's own clean-up ran."""
    import signal

    def _raise(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)
