"""Single-threaded BLAS for the head's small matrices, and the selection's own thread count, set by
the head's entry points.

The metric multiplies small matrices (e.g. 30 x 150 x 500): BLAS threads only add contention, and
on a busy 2-core machine they stall badly (30 ms instead of 0.1 ms). So the head's commands, its
worker processes and the benchmarks run BLAS single-threaded: through the environment when numpy
is not loaded yet, through threadpoolctl when it is. CAMNET_BLAS_THREADS overrides.

The metric's per-camera tables can be split over threads instead (`clusterhead.core.parallel`:
the same numbers, bit for bit, whatever the count). CAMNET_SELECTION_THREADS sets how many
(default 1; `auto`: every CPU this process may run on), capped at the CPUs available. Only rooms
with at least 2 x `parallel.MIN_ROWS` cameras that can see the prior are split at all. Leave it 1
where the cores are already shared (the simulation study's workers, a replay's nodes on the
head's machine, `clusterhead run --selection-thread`, whose selection already runs beside the
ticks on the second core); set 2 on a 2-core head that selects on its loop thread.
"""

from __future__ import annotations

import os
import sys

from camnet.errors import USER_ERROR_EXIT_CODE, UserError

_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
SELECTION_THREADS = "CAMNET_SELECTION_THREADS"


def limit_blas_threads() -> int:
    """Limit BLAS to CAMNET_BLAS_THREADS threads (default 1) in this process and its children, and
    set the selection's threads (CAMNET_SELECTION_THREADS) in this process."""
    threads = os.environ.get("CAMNET_BLAS_THREADS", "1")
    for variable in _VARIABLES:
        os.environ.setdefault(variable, threads)
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits  # only once numpy is loaded (else the variables do it)

        threadpool_limits(int(threads), user_api="blas")
    try:
        set_selection_threads()
    except UserError as exc:  # an entry point: one line and exit 2, as for a bad flag
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(USER_ERROR_EXIT_CODE) from None
    return int(threads)


def set_selection_threads(value: str | None = None) -> int:
    """The metric's thread count from `value` (default: CAMNET_SELECTION_THREADS, else 1): a
    positive integer or `auto`; returns the count in force (at most the CPUs available)."""
    from clusterhead.core import parallel  # imports numpy: not before the BLAS variables are set

    text = (os.environ.get(SELECTION_THREADS, "1") if value is None else value).strip().lower()
    if text == "auto":
        return parallel.set_threads(parallel.available_cpus())
    try:
        count = int(text)
    except ValueError:
        count = 0
    if count < 1:
        raise UserError(f"{text!r} is not a positive integer or 'auto'", source="environment", field=SELECTION_THREADS)
    return parallel.set_threads(count)
