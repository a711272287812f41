"""camnet cluster head, in folders that follow the data: `clusterhead.core` is the pure math (the
room model, the occlusion-aware selection metric, the selectors, the localizers, the tracker, the
tick's policy); `clusterhead.live` the live head (its driver, the link to the lab nodes);
`clusterhead.offline` the replay and the simulation study with their reports; `clusterhead.views`
Rerun and the lab view; `clusterhead.commands` the commands.

Importing it has no side effects: the head's entry points limit BLAS threads
(`clusterhead.blas.limit_blas_threads`)."""
