"""camnet cluster head: the room model, the occlusion-aware selection metric, the selectors,
the localizers, and (at the edges) the service that queries lab nodes and streams to Rerun."""

import os as _os
import sys as _sys

# The metric multiplies small matrices (e.g. 30 x 150 x 500): BLAS threads only add
# contention, and on a busy 2-core machine they stall badly (30 ms instead of 0.1 ms). So
# camnet runs BLAS single-threaded: through the environment when it is imported before numpy,
# through threadpoolctl when numpy is already loaded. CAMNET_BLAS_THREADS overrides.
_threads = _os.environ.get("CAMNET_BLAS_THREADS", "1")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, _threads)
if "numpy" in _sys.modules:
    try:
        from threadpoolctl import threadpool_limits as _limits

        _limits(int(_threads), user_api="blas")
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass
