"""Build the metric's and the selectors' kernels ahead of time (issue 22: a one-shot `clusterhead
select` that never imports numba).

    python -m clusterhead.kernels_aot [--out DIR] [--check]

Runs every selection method on the two preset rooms and the example scene with both occlusion
models through numba's JIT, takes the argument types each kernel was compiled for, and exports
those signatures with `numba.pycc` into one extension module (`clusterhead/core/_aot_kernels*.so`,
for this machine's CPU, as the JIT compiles) with a sidecar JSON: the checksums of the kernels'
sources and of the CPU, numpy's version and each export's argument types. `clusterhead.core.kernels`
loads it only while they match, so an edited kernel falls back to the JIT until the next build.
`make venv` builds it; `--check` then runs the same selections ahead of time in a fresh process and
compares them with the JIT's, digit for digit. About a minute on the 2-core VM.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from camnet.files import atomic_write_text
from camnet.presets import preset_scene
from camnet.scene import SELECTION_METHODS, Scene, load_scene
from clusterhead import aot
from clusterhead.commands.select import scene_metric
from clusterhead.core import kernels
from clusterhead.core.selection import select

EXAMPLE_SCENE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "paper-fig9.toml"


def workload_scenes() -> list[Scene]:
    """The rooms whose selections fix the kernels' argument types."""
    scenes = [preset_scene(name, np.random.default_rng(7)) for name in ("paper-fig6", "paper-fig9")]
    if EXAMPLE_SCENE.exists():
        scenes.append(load_scene(EXAMPLE_SCENE))
    return scenes


def selections(scenes: list[Scene]) -> list[dict]:
    """Every method at k = 2 and 9 (fewer when the room is smaller), both occlusion models: subset and MSE."""
    out = []
    for scene in scenes:
        for model in ("exact", "paper"):
            room, build = scene_metric(scene, model, None)
            for method in SELECTION_METHODS:
                for k in sorted({min(2, room.n), min(9, room.n)}):
                    result = select(method, build(), k)
                    out.append({"model": model, "method": method, "k": k, "subset": [int(c) for c in result.cameras],
                                "mse": result.mse})
    return out


def _signatures() -> dict[str, list]:
    """kernel key -> [(numba Signature, argument specs)] of what the JIT compiled."""
    found: dict[str, list] = {}
    for kernel in kernels.kernels():
        for args in kernel.target.signatures:
            specs = [kernels.describe_type(t) for t in args]
            if all(s is not None for s in specs):
                found.setdefault(kernel.key, []).append((kernel.target.overloads[args].signature, specs))
    return found


def build(out_dir: Path) -> dict:
    """Compile the exports into out_dir; returns the sidecar written."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import llvmlite.binding as llvm  # numba's pycc warns of its pending deprecation at import: only when building
        from numba.pycc import CC

    kernels.use_jit()
    selections(workload_scenes())
    cc = CC(aot.AOT_NAME)
    cc.output_dir = str(out_dir)
    cc.target_cpu = llvm.get_host_cpu_name()  # the JIT's target: the same instructions
    cc.verbose = False
    exports: dict[str, list] = {}
    by_key = {k.key: k for k in kernels.kernels()}
    for key, sigs in sorted(_signatures().items()):
        for n, (signature, specs) in enumerate(sigs):
            symbol = f"{key.rpartition('.')[2].replace(':', '__')}__{n}"
            cc.export(symbol, signature)(by_key[key].py_func)
            exports.setdefault(key, []).append([symbol, specs])
    _compile_with_numpy_errors(cc)
    meta = {"file": Path(cc.output_file).name, "sources": aot.sources_checksum(), "numpy": np.__version__,
            "cpu": aot.cpu_id(), "exports": exports}
    atomic_write_text(out_dir / aot.SIDECAR, json.dumps(meta, indent=1) + "\n")
    return meta


def _compile_with_numpy_errors(cc) -> None:
    """cc.compile() with the kernels' error_model="numpy" (pycc's own flags default to Python's,
    which raises on x / 0 where the JIT gives inf)."""
    from numba.pycc import compiler  # imported by build() already (it warns at import)

    plain = compiler.Flags

    def flags():
        f = plain()
        f.error_model = "numpy"
        return f

    compiler.Flags = flags
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
    finally:
        compiler.Flags = plain


_FRESH = """
import json, sys
from pathlib import Path
from clusterhead import aot
from clusterhead.core import kernels
if sys.argv[1] == "aot":
    aot.load(Path(sys.argv[2]))
from clusterhead import kernels_aot
result = kernels_aot.selections(kernels_aot.workload_scenes())
print(json.dumps({"mode": kernels.mode(), "numba": "numba" in sys.modules, "selections": result}))
"""


def run_fresh(way: str, out_dir: Path) -> dict:
    """`selections` in a fresh process, way "jit" or "aot" (the module in out_dir): its mode, whether
    it imported numba, the selections."""
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    run = subprocess.run([sys.executable, "-c", _FRESH, way, str(out_dir)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def check(out_dir: Path) -> list[str]:
    """The selections ahead of time against the JIT's, each in a fresh process: the problems found."""
    jit, aot = run_fresh("jit", out_dir), run_fresh("aot", out_dir)
    problems = []
    if aot["mode"] != "aot" or aot["numba"]:
        problems.append(f"the ahead-of-time process ran in {aot['mode']} mode, numba imported: {aot['numba']}")
    if jit["mode"] != "jit":
        problems.append(f"the JIT process ran in {jit['mode']} mode")
    for a, b in zip(jit["selections"], aot["selections"], strict=True):
        if a != b:
            problems.append(f"{a} (JIT) != {b} (ahead of time)")
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m clusterhead.kernels_aot", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=aot.AOT_DIR, help="directory of the module (default: "
                                                                  "clusterhead/core, where clusterhead.aot looks)")
    p.add_argument("--check", action="store_true", help="then compare its selections with the JIT's")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    meta = build(args.out)
    count = sum(len(v) for v in meta["exports"].values())
    print(f"built {args.out / meta['file']}: {count} exports of {len(meta['exports'])} kernels in "
          f"{time.perf_counter() - t0:.1f} s")
    if args.check:
        problems = check(args.out)
        for line in problems:
            print("mismatch:", line)
        if problems:
            return 1
        print("check: every selection ahead of time equals the JIT's (subsets and MSEs, bit for bit)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
