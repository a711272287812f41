"""Validated fields of the camnet wire payloads (camnet.protocol's checks, kept apart so that the
contract module stays readable); every failure is a :class:`ProtocolError`. Import them through
camnet.protocol."""

from __future__ import annotations

import math
import re


class ProtocolError(ValueError):
    """A payload or key expression that does not follow the contract."""


# --------------------------------------------------------------------------- names (key-expression chunks)

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")


def validate_name(name: object, what: str = "name") -> str:
    """Room and camera ids become key-expression chunks: 1-64 chars of [A-Za-z0-9_.-], no wildcards."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):  # fullmatch: `$` lets a final newline by
        raise ProtocolError(
            f"{what} {name!r} must be 1-64 characters of letters, digits, '_', '.', '-' "
            "and start with a letter or digit"
        )
    return name


def _finite(value: object, what: str, *, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(f"{what} must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ProtocolError(f"{what} must be finite, got {value!r}")
    if minimum is not None and v < minimum:
        raise ProtocolError(f"{what} must be >= {minimum}, got {value!r}")
    return v


def _int(value: object, what: str, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f"{what} must be an integer, got {type(value).__name__}")
    if minimum is not None and value < minimum:
        raise ProtocolError(f"{what} must be >= {minimum}, got {value!r}")
    return int(value)


def _str(value: object, what: str, *, max_len: int = 1024) -> str:
    if not isinstance(value, str):
        raise ProtocolError(f"{what} must be a string, got {type(value).__name__}")
    if len(value) > max_len:
        raise ProtocolError(f"{what} is longer than {max_len} characters")
    return value


def _bool(value: object, what: str) -> bool:
    if not isinstance(value, bool):
        raise ProtocolError(f"{what} must be true or false, got {value!r}")
    return value


def _name_list(value: object, what: str) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)):
        raise ProtocolError(f"{what} must be a list of camera ids")
    return tuple(validate_name(v, f"{what} entry") for v in value)


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)
