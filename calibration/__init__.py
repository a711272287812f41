"""camnet calibration: camera intrinsics, room pose (theta_i) and the noise model (sigma_o, zeta).

Pure math lives in `intrinsics`, `pose`, `noise`, `interop` and `synthetic`; `sessions` reads
recorded sessions through the lab node's scan-line; `cli` is the `calibrate` command.
"""
