"""`python -m clusterhead.demo --out out` (what `make demo` runs): the `clusterhead demo` command
(`clusterhead.commands.demo`), kept under this name so the Makefile and users' habits keep working."""

from __future__ import annotations

import sys

from clusterhead.commands.demo import main

if __name__ == "__main__":
    sys.exit(main())
