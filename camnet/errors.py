"""User-facing errors: one line naming the file, the field and the reason; exit code 2."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

USER_ERROR_EXIT_CODE = 2


class PermanentError(Exception):
    """A failure that trying again will not cure (a setting the device refuses, a URI naming no
    valid source): whoever retries on failure (a node's camera source) stops and reports it instead.
    Library code raises it; a command turns it into a one-line UserError."""


class UserError(Exception):
    """An error the user can fix (bad file, bad flag). Printed as one line, never a traceback."""

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = source
        self.field = field
        self.reason = message
        parts = [p for p in (source, field) if p]
        super().__init__(": ".join([*parts, message]))


def run_cli(main_fn, argv=None) -> int:
    """Run a CLI entry point, turning UserError into one stderr line and exit code 2."""
    try:
        return int(main_fn(argv) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


def read_user_text(path, error: type[UserError] = UserError, missing: str = "no such file") -> str:
    """A user's text file, or one line saying why it cannot be read (file named)."""
    source = str(path)
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(missing, source=source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read ({exc})", source=source) from None


def read_user_toml(path, error: type[UserError] = UserError, missing: str = "no such file") -> dict:
    """A user's TOML file as a dict, or one line saying why not (file named)."""
    text = read_user_text(path, error, missing)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"invalid TOML: {exc}", source=str(path)) from None
