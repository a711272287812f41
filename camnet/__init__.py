"""camnet's shared contracts: errors, files, the scene, the wire protocol and the one camera model.

Every other package (labnode, recordings, calibration, clusterhead) builds on these modules, and
they import nothing of camnet's other packages. Importing camnet has no side effects.
"""
