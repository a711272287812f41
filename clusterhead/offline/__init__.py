"""Offline runs: a recorded session replayed through real node processes (`replay`, `nodes`),
the simulation study (`simulate`), and their reports (`reports`, `simulate_report`)."""
