"""The ``labnode`` commands, one module each (`run`, `query`, `list_cameras`, `record`): each adds its
parser (`add_parser(subparsers)`, which sets `func`) and runs it (`run(args) -> int`), turning flags
into plain values and library errors into one line naming the flag."""
