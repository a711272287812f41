"""camnet cluster head: the room model, the occlusion-aware selection metric, the selectors,
the localizers, and (at the edges) the service that queries lab nodes and streams to Rerun."""

import os as _os

# The metric multiplies small matrices: BLAS threads only add contention, and on a loaded
# machine they stall badly (30 ms instead of 0.1 ms for a 30x149x509 product). Effective
# when camnet is imported before numpy; a user's explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
