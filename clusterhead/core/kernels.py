"""The metric's and the selectors' compiled kernels: numba's JIT, or one module compiled ahead of time.

Every kernel of occlusion.py, metric.py, geometry.py and selection.py is declared `@compiled`
(numba.njit with cache=True, error_model="numpy", nogil=True, as before) but stays a plain Python
function until a kernel is first called, and numba is imported only then. Why: importing numba
and building its compiler context costs about 0.9 s, the larger part of a one-shot
`clusterhead select`, while a long-running head pays it once.

At the first call, `_resolve` picks one of two ways for the whole process:

- the JIT (the default): each kernel becomes numba's dispatcher, in its module's globals too, so
  the Python callers and the compiled callers reach the dispatcher directly, as they did with the
  decorator applied at import;
- the ahead-of-time module (`prefer_ahead_of_time()`, which the one-shot command calls, and only if
  `python -m clusterhead.kernels_aot` built it from today's sources on this machine: the sidecar's
  checksums of the kernel files and of the CPU's model and flags must match): numba is never
  imported; each call whose arguments have the types of an exported signature (dtype, dimensions,
  layout, writeable) runs the exported function, the same numba-compiled code
  (tests/clusterhead/test_kernels_aot.py holds the results equal, digit for digit). A call with
  other types switches the process to the JIT, which gives the same numbers.
"""

from __future__ import annotations

import importlib.util
import json
import platform
import threading
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

OPTIONS = {"cache": True, "error_model": "numpy", "nogil": True}
AOT_NAME = "_aot_kernels"  # the extension module's name, built into AOT_DIR
AOT_DIR = Path(__file__).resolve().parent
SIDECAR = AOT_NAME + ".json"  # the sources' hash and each export's argument types
SOURCES = ("kernels.py", "occlusion.py", "metric.py", "geometry.py", "selection.py")  # the Makefile's KERNEL_SOURCES

_lock = threading.RLock()
_registry: list["Kernel"] = []
_mode: str | None = None  # None until the first call: "jit" or "aot"
_aot_wanted = False
_aot_dir: Path = AOT_DIR
_aot_exports: tuple[Any, dict] | None = None  # (the loaded module, the sidecar's exports) in AOT mode


class Kernel:
    """A compiled kernel in waiting: calls go to numba's dispatcher or to the ahead-of-time export."""

    def __init__(self, function: Callable):
        self.py_func = function
        self.target: Callable | None = None  # the dispatcher, once in JIT mode
        self.exports: list[tuple[list, Callable]] | None = None  # (argument specs, function) in AOT mode
        self.__name__, self.__qualname__ = function.__name__, function.__qualname__
        self.__module__, self.__doc__, self.__wrapped__ = function.__module__, function.__doc__, function

    @property
    def key(self) -> str:
        return f"{self.__module__}:{self.__qualname__}"

    def __call__(self, *args):
        if _mode is None:
            _resolve()
        if self.target is not None:
            return self.target(*args)
        for specs, function in self.exports or ():
            if len(specs) == len(args) and all(map(_matches, specs, args)):
                return function(*args)
        use_jit()  # types the module was not built for: the JIT gives the same numbers
        return self.target(*args)

    def __repr__(self) -> str:
        return f"<compiled kernel {self.key} ({_mode or 'not yet loaded'})>"


def compiled(function: Callable) -> Callable:
    """The decorator of the kernels (instead of numba.njit(**OPTIONS))."""
    kernel = Kernel(function)
    with _lock:
        _registry.append(kernel)
        if _mode == "jit":  # a module imported after the first call: its globals get the dispatcher
            _jit_one(kernel)
            return kernel.target
        if _mode == "aot":
            _bind_exports(kernel)
    return kernel


def kernels() -> list[Kernel]:
    return list(_registry)


def mode() -> str | None:
    """"jit", "aot", or None before the first call."""
    return _mode


def prefer_ahead_of_time(directory: Path | None = None) -> None:
    """Use the ahead-of-time module, when it is built and current, if no kernel has run yet."""
    global _aot_wanted, _aot_dir
    with _lock:
        _aot_wanted = True
        if directory is not None:
            _aot_dir = Path(directory)


def use_jit() -> None:
    """Every kernel through numba's JIT from now on (module globals rebound to the dispatchers)."""
    global _mode
    with _lock:
        if _mode == "jit":
            return
        for kernel in _registry:
            _jit_one(kernel)
        _mode = "jit"


def _jit_one(kernel: Kernel) -> None:
    import numba  # only here: a process that never calls a kernel, or runs them ahead of time, never loads it

    dispatcher = numba.njit(**OPTIONS)(kernel.py_func)
    kernel.target, kernel.exports = dispatcher, None
    if kernel.py_func.__globals__.get(kernel.__name__) is kernel:
        kernel.py_func.__globals__[kernel.__name__] = dispatcher


def _resolve() -> None:
    global _mode
    with _lock:
        if _mode is not None:
            return
        module = _load_aot() if _aot_wanted else None
        if module is None:
            use_jit()
            return
        global _aot_exports
        _aot_exports = (module, _read_sidecar(_aot_dir)["exports"])
        for kernel in _registry:
            _bind_exports(kernel)
        _mode = "aot"


def _bind_exports(kernel: Kernel) -> None:
    module, exports = _aot_exports
    kernel.exports = [(specs, getattr(module, symbol)) for symbol, specs in exports.get(kernel.key, [])]


def sources_hash() -> str:
    """CRC-32 and size of each file that holds kernels (SOURCES): the ahead-of-time module's validity
    (zlib, already loaded with numpy; hashlib's OpenSSL would add 5-10 ms to the one-shot start)."""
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


def _read_sidecar(directory: Path) -> dict:
    return json.loads((directory / SIDECAR).read_text(encoding="utf-8"))


def _load_aot() -> Any | None:
    """The built module if it is there and was built from today's sources, else None."""
    try:
        meta = _read_sidecar(_aot_dir)
        if meta.get("sources") != sources_hash() or meta.get("numpy") != np.__version__ or meta.get("cpu") != cpu_id():
            return None
        path = _aot_dir / meta["file"]
        spec = importlib.util.spec_from_file_location(AOT_NAME, path)
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    except (OSError, ValueError, KeyError, ImportError):
        return None


# ------------------------------------------------------------------ argument types

def _matches(spec: list, value: object) -> bool:
    """Whether `value` has the numba type `spec` describes (`describe_type`)."""
    kind = spec[0]
    if kind == "array":
        _, dtype, ndim, layout, mutable = spec
        if type(value) is not np.ndarray or value.ndim != ndim or value.dtype.name != dtype:
            return False
        if mutable and not value.flags.writeable:
            return False
        return layout == "A" or (value.flags.c_contiguous if layout == "C" else value.flags.f_contiguous)
    if kind == "bool":
        return type(value) is bool or type(value) is np.bool_
    if kind == "int":
        return (type(value) is int and spec[1] == "int64") or (isinstance(value, np.integer)
                                                                 and value.dtype.name == spec[1])
    if kind == "float":
        return (type(value) is float and spec[1] == "float64") or (isinstance(value, np.floating)
                                                                     and value.dtype.name == spec[1])
    return False


def describe_type(numba_type) -> list | None:
    """A numba argument type as a JSON spec `_matches` checks, or None if not supported."""
    from numba.core import types  # numba only at build time (kernels_aot), never on the one-shot path

    if isinstance(numba_type, types.Array):
        return ["array", str(numba_type.dtype), numba_type.ndim, numba_type.layout, bool(numba_type.mutable)]
    if isinstance(numba_type, types.Boolean):
        return ["bool"]
    if isinstance(numba_type, types.Integer):
        return ["int", str(numba_type)]
    if isinstance(numba_type, types.Float):
        return ["float", str(numba_type)]
    return None
