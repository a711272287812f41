"""`python -m benchmarks [NAME ...]`: run every benchmarks/bench_*.py (or the named ones); the
hour-long ones (ONLY_WHEN_NAMED) only when named."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
import time
from pathlib import Path

from clusterhead.blas import limit_blas_threads

ONLY_WHEN_NAMED = ("bench_soak",)  # an hour by default: `python -m benchmarks soak`


def main(argv: list[str]) -> int:
    limit_blas_threads()
    here = Path(__file__).resolve().parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    wanted = [a for a in argv if not a.startswith("-")]
    if wanted:
        names = [n for n in names if n in wanted or n.removeprefix("bench_") in wanted]
    else:
        names = [n for n in names if n not in ONLY_WHEN_NAMED]
    failed = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        module = importlib.import_module(f"benchmarks.{name}")
        try:
            rc = module.main([]) if _takes_argv(module.main) else module.main()
        except SystemExit as exc:  # argparse-based mains
            rc = exc.code
        if rc:
            failed.append(name)
        print(f"({name}: {time.perf_counter() - t0:.1f} s)", flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def _takes_argv(fn) -> bool:
    return len(inspect.signature(fn).parameters) > 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
