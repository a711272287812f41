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
- the functions compiled ahead of time (`use_ahead_of_time`, which `clusterhead.aot.load` calls for a
  one-shot command before any kernel runs, with the module `python -m clusterhead.kernels_aot` built
  from today's sources on this machine): numba is never imported; each call whose arguments have
  the types of an exported signature (dtype, dimensions, layout, writeable) runs the exported
  function, the same numba-compiled code (tests/clusterhead/test_kernels_aot.py holds the results
  equal, digit for digit). A call with other types switches the process to the JIT, which gives the
  same numbers.

No I/O here: finding, checking and importing the built module is `clusterhead.aot`'s.
"""

from __future__ import annotations

import threading
from typing import Callable

import numpy as np

OPTIONS = {"cache": True, "error_model": "numpy", "nogil": True}
Exports = dict[str, list[tuple[list, Callable]]]  # kernel key -> [(argument specs, exported function)]

_lock = threading.RLock()
_registry: list["Kernel"] = []
_mode: str | None = None  # None until the first call: "jit" or "aot"
_exports: Exports = {}  # in AOT mode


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
            kernel.exports = _exports.get(kernel.key, [])
    return kernel


def kernels() -> list[Kernel]:
    return list(_registry)


def mode() -> str | None:
    """"jit", "aot", or None before the first call."""
    return _mode


def use_ahead_of_time(exports: Exports) -> bool:
    """Run the kernels through these exports from now on, if no kernel has run yet (else the JIT
    stays: the same numbers); whether they are in use."""
    global _mode, _exports
    with _lock:
        if _mode is None:
            _exports = dict(exports)
            for kernel in _registry:
                kernel.exports = _exports.get(kernel.key, [])
            _mode = "aot"
        return _mode == "aot"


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
    """The first call with nothing installed ahead of time: the JIT."""
    with _lock:
        if _mode is None:
            use_jit()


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
