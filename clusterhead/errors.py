"""User-facing errors: one line naming the file, the field and the reason; exit code 2."""

from __future__ import annotations

USER_ERROR_EXIT_CODE = 2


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
    import sys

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
