"""Writing files: atomically (a reader sees the old file or the new one, never half of one), and
TOML through one writer."""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f]")


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, mode: int | None = None) -> None:
    """Write `data` to `path` through a temporary file in the same folder, fsync'd, then renamed.

    The file keeps the mode it had (a new one gets 0644), unless `mode` is given: private keys are
    written 0600 and never exist with wider permissions, even for a moment."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)  # created 0600
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        elif path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o777)
        else:
            os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: str | os.PathLike, text: str, *, mode: int | None = None) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), mode=mode)


# ---------------------------------------------------------------------------- the one TOML writer
# camnet writes its TOML files (scenes, sessions, node.toml, exports) line by line with these two
# functions, so their layout is stable byte for byte (the bundled recordings are rebuilt and
# compared); tomlkit is used where a user's file is edited in place, keeping its comments.


def toml_float(x: float, digits: int | None = None) -> str:
    """A float as TOML: `repr` (shortest round-trip), or rounded to `digits` decimals — keeping 12
    significant digits of a value below 1e-3, which decimals alone would wipe out (a noise
    coefficient ζ of 1e-7); nan and inf spelled as TOML spells them."""
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if digits is not None:
        kept = round(x, digits) if abs(x) >= 1e-3 or x == 0.0 else float(f"{x:.12g}")
        return repr(kept).replace("e+", "e")
    return repr(x)


def toml_value(value: Any, digits: int | None = None) -> str:
    """A Python or numpy value as a TOML value: strings (escaped), booleans, integers, floats,
    arrays (nested lists, tuples, numpy arrays) and inline tables (mappings)."""
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        # TOML forbids the other control characters in a string (tab aside): \uXXXX them
        return '"' + _CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", escaped) + '"'
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return toml_float(value, digits)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v, digits) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {toml_value(v, digits)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")
