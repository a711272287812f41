"""The math core stays pure: importing it pulls in no I/O-heavy dependency (zenoh, Rerun,
OpenCV, GStreamer), so it is cheap to reuse and to test."""

from __future__ import annotations

import subprocess
import sys

CORE = ["clusterhead.scene", "clusterhead.geometry", "clusterhead.quadrature", "clusterhead.occlusion",
        "clusterhead.metric", "clusterhead.selection", "clusterhead.localization", "clusterhead.presets"]
HEAVY = ["zenoh", "rerun", "cv2", "gi", "matplotlib", "usb", "tqdm"]


def test_core_imports_no_heavy_dependency():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in CORE)
        + f"bad = [m for m in {HEAVY!r} if m in sys.modules]\n"
        + "print(','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"core modules imported: {r.stdout.strip()}"
