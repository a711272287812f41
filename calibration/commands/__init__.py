"""The `calibrate` commands, one module each: `add_parser(subparsers)` (which sets `func`) and
`run(args) -> int`. `calibration.cli` is the dispatcher; `flags` holds the flags the commands share
and maps the library's domain errors to them; `common` the scene, session and output helpers."""
