"""The metric's kernels built ahead of time, for a one-shot command (`clusterhead select`, `evaluate`).

`load()` finds the extension module `python -m clusterhead.kernels_aot` built (`make kernels`),
checks its sidecar against today's kernel files (their CRC-32 and size), numpy's version and this
machine's CPU, imports it and hands its exports to `clusterhead.core.kernels`, before any kernel
runs: that process then never imports numba (0.9 s of its start). Anything amiss (no module, a file
edited since the build, another numpy or CPU, a broken file) leaves the JIT, with the same numbers.
"""

from __future__ import annotations

import importlib.util
import json
import platform
import zlib
from pathlib import Path

import numpy as np

from clusterhead.core import kernels

AOT_NAME = "_aot_kernels"  # the extension module's name, built into AOT_DIR
AOT_DIR = Path(__file__).resolve().parent / "core"
SIDECAR = AOT_NAME + ".json"  # the checksums and each export's argument types
SOURCES = ("kernels.py", "occlusion.py", "metric.py", "geometry.py", "selection.py")  # the Makefile's KERNEL_SOURCES


def sources_checksum() -> str:
    """CRC-32 and size of each file that holds kernels (SOURCES, in clusterhead/core): the module's
    validity (zlib, loaded with numpy anyway; hashlib's OpenSSL would add 5-10 ms to the start)."""
    parts = []
    for name in SOURCES:
        data = (AOT_DIR / name).read_bytes()
        parts.append(f"{name}:{len(data)}:{zlib.crc32(data):08x}")
    return " ".join(parts)


def cpu_id() -> str:
    """This machine's processor model and instruction-set flags (Linux: /proc/cpuinfo), as a
    checksum: the module is compiled for the building machine's CPU, so a copy on another machine
    (an image built elsewhere) must fall back to the JIT rather than fault on an instruction."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            lines = [line for line in f.read().split("\n\n")[0].splitlines()
                     if line.startswith(("model name", "flags", "Features", "CPU part"))]
        text = "\n".join(lines)
    except OSError:
        text = platform.machine() + " " + platform.processor()
    return f"{platform.machine()}:{zlib.crc32(text.encode()):08x}"


def read_sidecar(directory: Path) -> dict:
    return json.loads((directory / SIDECAR).read_text(encoding="utf-8"))


def current_module(directory: Path = AOT_DIR) -> tuple[object, dict] | None:
    """(the built module, its sidecar) if it is there and was built from today's files here, else None."""
    try:
        meta = read_sidecar(directory)
        if (meta.get("sources") != sources_checksum() or meta.get("numpy") != np.__version__
                or meta.get("cpu") != cpu_id()):
            return None
        spec = importlib.util.spec_from_file_location(AOT_NAME, directory / meta["file"])
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module, meta
    except (OSError, ValueError, KeyError, ImportError):
        return None


def load(directory: Path = AOT_DIR) -> bool:
    """Run the kernels ahead of time from now on, if the module is current and no kernel has run yet."""
    found = current_module(Path(directory))
    if found is None:
        return False
    module, meta = found
    return kernels.use_ahead_of_time({key: [(specs, getattr(module, symbol)) for symbol, specs in exports]
                                      for key, exports in meta["exports"].items()})
