"""Reading users' files field by field: every value checked for type, finiteness and range, and a
refusal named by file and dotted key (one line, exit code 2).

The scene file, the session files and node.toml all read through `FieldReader`, so a number is
checked the same way wherever a user writes one.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

from camnet.errors import UserError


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
               minimum: float | None = None, maximum: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {value!r}")
        if nonneg and v < 0:
            raise self.fail(key, f"must be >= 0, got {value!r}")
        if minimum is not None and v < minimum:
            raise self.fail(key, f"must be >= {minimum:g}, got {value!r}")
        if maximum is not None and v > maximum:
            raise self.fail(key, f"must be <= {maximum:g}, got {value!r}")
        return v

    def integer(self, value: Any, key: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be <= {maximum}, got {value}")
        return int(value)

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
