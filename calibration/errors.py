"""Calibration's domain errors: they name the input that is wrong, never the flag it came from.

Library code (intrinsics, pose, interop, sessions) raises these; the `calibrate` commands
(`calibration.commands`) know which flag carried which input and say so
(`calibration.commands.flags.naming_flags`). Both are `camnet.errors.UserError`s, so a library
caller that does not map them still gets one line and exit code 2.
"""

from __future__ import annotations

from camnet.errors import UserError


class BadInput(UserError):
    """A value given to a calibration function cannot be used.

    `parameter` is the function's own name for the input ("board", "loss", "floor", "floor_x",
    "floor_origin"): the command maps it to its flag.
    """

    def __init__(self, message: str, *, parameter: str, field: str | None = None):
        super().__init__(message, field=field)
        self.parameter = parameter


class NoGroundTruth(UserError):
    """A session without the target's known floor positions: the command says how to give them."""
