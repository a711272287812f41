"""camnet calibration: camera intrinsics, room pose (theta_i) and the noise model (sigma_o, zeta).

Math on arrays in `intrinsics`, `pose`, `noise`, `variance`, `interop` and `synthetic` (the camera
model is `camnet.camera`); `views` and `sessions` read the user's images, videos and recorded
sessions (through the lab node's scan-line); `calibration.commands` holds the `calibrate`
commands, one module each, and `cli` dispatches to them. Errors are in `errors`.
"""
