"""Reading users' files field by field: every value checked for type, finiteness and range, and a
refusal named by file and dotted key (one line, exit code 2).

The scene file, the session files and node.toml all read through `FieldReader`; a flag's number
(`camnet.cli.number`, `positive_float`, ...), node.toml's settings and a source's options go
through `number_problem` too, so a number is refused in the same words wherever a user writes one:
``must be a number``, ``must be an integer``, ``must be finite``, ``must be > 0 (s)``,
``must be <= 1000 (frames/s)``, followed by ``got`` and the value as the user gave it (`shown`).
"""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING, Any, Iterable, Mapping

from camnet.errors import UserError

if TYPE_CHECKING:
    import numpy as np


def number_problem(value: Any, *, integer: bool = False, minimum: float | None = None,
                   maximum: float | None = None, above: float | None = None, below: float | None = None,
                   unit: str = "") -> str | None:
    """Why `value` is not a number this field takes (a finite number, an integer when `integer`, in
    [minimum, maximum], strictly above `above` and below `below`; `unit` names the bound's unit),
    in the one wording of every file and flag, or None when it is fine."""
    in_unit = f" ({unit})" if unit else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or (
            integer and not isinstance(value, numbers.Integral)):
        return ("must be an integer" if integer else "must be a number") + in_unit
    if not math.isfinite(value):
        return "must be finite"
    for bound, refused, sign in ((above, lambda b: not value > b, ">"), (below, lambda b: not value < b, "<"),
                                 (minimum, lambda b: value < b, ">="), (maximum, lambda b: value > b, "<=")):
        if bound is not None and refused(bound):
            return f"must be {sign} {bound:g}{in_unit}" if isinstance(bound, float) else \
                f"must be {sign} {bound}{in_unit}"
    return None


def shown(value: Any) -> str:
    """A value as the user gave it, for "got ...": text quoted ('5000'), numbers as written (0.5, 1e-06, 64)."""
    if isinstance(value, float) and math.isfinite(value) and float(f"{value:g}") == value:
        return f"{value:g}"
    return repr(value) if isinstance(value, (str, float)) or not isinstance(value, numbers.Real) else str(value)


def check_number(value: Any, source: str | None = None, field: str | None = None, *,
                 error: type[UserError] = UserError, **bounds: Any) -> Any:
    """`value` when `number_problem(value, **bounds)` finds nothing, else `error` in one line naming
    `source` and `field`: "--rate: must be <= 1000 (ticks/s), got 5000"."""
    reason = number_problem(value, **bounds)
    if reason:
        raise error(f"{reason}, got {shown(value)}", source=source, field=field)
    return value


class FieldReader:
    """Walks a parsed TOML table, checking keys and types, with the dotted path for errors."""

    error: type[UserError] = UserError  # subclasses name their file's own error

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, reason: str) -> UserError:
        """The one-line error for `key` (raise it)."""
        return self.error(reason, source=self.source, field=key)

    def table(self, data: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(data, Mapping):
            raise self.fail(key, f"must be a table, got {type(data).__name__}")
        return data

    def keys(self, data: Mapping[str, Any], key: str, allowed: Iterable[str]) -> None:
        allowed = tuple(allowed)
        for k in data:
            if k not in allowed:
                where = f"{key}.{k}" if key else k
                raise self.fail(where, f"unknown key (expected one of: {', '.join(allowed)})")

    def require(self, data: Mapping[str, Any], key: str, name: str) -> Any:
        if name not in data:
            raise self.fail(f"{key}.{name}" if key else name, "missing")
        return data[name]

    def number(self, value: Any, key: str, *, positive: bool = False, nonneg: bool = False,
               minimum: float | None = None, maximum: float | None = None, unit: str = "") -> float:
        """A finite number (> 0 when `positive`, >= 0 when `nonneg`, in [minimum, maximum])."""
        if nonneg:
            minimum = 0.0 if minimum is None else max(minimum, 0.0)
        self._check(value, key, minimum=minimum, maximum=maximum, above=0.0 if positive else None, unit=unit)
        return float(value)

    def integer(self, value: Any, key: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
        """An integer in [minimum, maximum] (a TOML float such as 3.0 is refused)."""
        self._check(value, key, integer=True, minimum=minimum, maximum=maximum)
        return int(value)

    def _check(self, value: Any, key: str, **bounds: Any) -> None:
        reason = number_problem(value, **bounds)
        if reason:
            raise self.fail(key, f"{reason}, got {shown(value)}")

    def boolean(self, value: Any, key: str) -> bool:
        """A TOML boolean: the string "false" or the number 1 is refused, never read as a switch."""
        if not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {value!r}")
        return value

    def string(self, value: Any, key: str, choices: Iterable[str] | None = None) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        if choices is not None and value not in tuple(choices):
            raise self.fail(key, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def array(self, value: Any, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
        import numpy as np  # camnet.cli checks numbers here: a command's signal handlers come before numpy

        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, f"must be a numeric array of shape {shape_str(shape)}") from None
        if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
            raise self.fail(key, f"must have shape {shape_str(shape)}, got {list(arr.shape)}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "must be finite")
        return arr


def shape_str(shape: tuple[int | None, ...]) -> str:
    return "[" + ", ".join("N" if s is None else str(s) for s in shape) + "]"
