"""Single-threaded BLAS for the head's small matrices, set by the head's entry points.

The metric multiplies small matrices (e.g. 30 x 150 x 500): BLAS threads only add contention, and
on a busy 2-core machine they stall badly (30 ms instead of 0.1 ms). So the head's commands, its
worker processes and the benchmarks run BLAS single-threaded: through the environment when numpy
is not loaded yet, through threadpoolctl when it is. CAMNET_BLAS_THREADS overrides.
"""

from __future__ import annotations

import os
import sys

_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_blas_threads() -> int:
    """Limit BLAS to CAMNET_BLAS_THREADS threads (default 1) in this process and its children."""
    threads = os.environ.get("CAMNET_BLAS_THREADS", "1")
    for variable in _VARIABLES:
        os.environ.setdefault(variable, threads)
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        threadpool_limits(int(threads), user_api="blas")
    return int(threads)
