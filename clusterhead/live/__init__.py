"""The live head: the driver of the ticks (`loop`), the link to the nodes and its parts
(`link`: discovery, the per-camera queries and their health, the clock book, the occluder feed),
the background watch (`monitor`) and the selection thread (`selector`). The decisions a tick makes
are `clusterhead.core.tick`'s (pure); everything here talks to zenoh, threads and the clock."""
