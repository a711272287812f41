"""camnet cluster head: `clusterhead.core` is the pure math (the room model, the occlusion-aware
selection metric, the selectors, the localizers, the tracker); the modules beside it are the
edges (the link to the lab nodes, the live loop, the replay, Rerun, the commands).

Importing it has no side effects: the head's entry points limit BLAS threads
(`clusterhead.blas.limit_blas_threads`)."""
