"""Conventions the camera PCs, the renderer and the tests share."""

from __future__ import annotations

TARGET_BGR = (40, 220, 40)  # the target's nominal colour (B, G, R): the scan-line's default and the renderer's
