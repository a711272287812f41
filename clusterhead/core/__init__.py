"""The head's pure core: geometry, occlusion, quadrature, the metric, the selectors, the localizers,
the Bayes grid, fusion, the tracker. No I/O; no zenoh, Rerun or OpenCV (tests/test_layers.py)."""
