"""camnet cluster head: the room model, the occlusion-aware selection metric, the selectors,
the localizers, and (at the edges) the service that queries lab nodes and streams to Rerun."""
