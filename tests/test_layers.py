"""The layers run one way (docs/architecture.md): every import in the tree, function-level ones
included, follows the table below, and importing the camera PC's `labnode` loads neither the
head nor numba. A new edge means a new row here, argued in docs/architecture.md."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Layer of a module: the longest prefix that matches.
LAYERS = {
    "camnet": "contracts",
    "camnet.network": "contracts-net",  # the zenoh session configuration (imports zenoh)
    "camnet.keys": "contracts-net",  # the lab's certificates (imports cryptography)
    "camnet.access": "contracts-net",  # access control generated from the lab's keys folder
    "camnet.flags": "contracts-net",  # the commands' shared network flags
    "recordings": "recordings",
    "labnode": "labnode",
    "clusterhead.core": "head-core",
    "clusterhead": "head-edges",  # the loose entry points: cli, blas, demo
    "clusterhead.live": "head-edges",  # the live head: its driver and the link to the nodes
    "clusterhead.offline": "head-edges",  # replay, simulation study, their reports
    "clusterhead.views": "head-edges",  # Rerun, the lab view
    "clusterhead.commands": "head-edges",
    "calibration": "calibration",
}

# layer -> the project layers it may import (itself always allowed)
ALLOWED = {
    "contracts": {"contracts"},
    "contracts-net": {"contracts", "contracts-net"},
    "recordings": {"contracts"},
    "labnode": {"contracts", "contracts-net", "recordings"},
    "head-core": {"contracts"},
    "head-edges": {"contracts", "contracts-net", "head-core", "recordings"},
    "calibration": {"contracts", "head-core", "recordings", "labnode"},
}

# layer -> third-party packages it must not import (the standard library and the rest are free)
FORBIDDEN = {
    "contracts": {"zenoh", "rerun", "cv2", "gi", "numba", "scipy", "matplotlib", "usb", "tqdm", "threadpoolctl",
                  "cryptography"},
    "contracts-net": {"rerun", "cv2", "gi", "numba", "scipy", "matplotlib", "usb", "tqdm"},
    "recordings": {"zenoh", "rerun", "numba", "gi", "usb"},
    "labnode": {"rerun", "numba", "matplotlib"},
    "head-core": {"zenoh", "rerun", "cv2", "gi", "matplotlib", "usb", "tqdm"},
    "head-edges": {"gi", "usb"},
    "calibration": {"zenoh", "rerun", "gi", "usb"},
}

PACKAGES = ("camnet", "recordings", "labnode", "clusterhead", "calibration")


def layer_of(module: str) -> str | None:
    best = None
    for prefix, layer in LAYERS.items():
        if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, layer)
    return best[1] if best else None


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import statement in the file, at any depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
    return found


def source_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def test_every_import_follows_the_layer_table():
    bad = []
    for path in source_files():
        own = layer_of(module_name(path))
        assert own is not None, path
        for line, target in imports(path):
            top = target.split(".")[0]
            other = layer_of(target)
            where = f"{path.relative_to(REPO)}:{line} imports {target}"
            if other is not None and other != own and other not in ALLOWED[own]:
                bad.append(f"{where} ({own} -> {other} is not an allowed edge)")
            if other is None and top in FORBIDDEN[own]:
                bad.append(f"{where} ({own} must not depend on {top})")
    assert not bad, "\n".join(bad)


def test_no_package_init_has_side_effects():
    """A package's __init__ holds a docstring, imports and constants: nothing that runs."""
    allowed = (ast.Expr, ast.Import, ast.ImportFrom, ast.Assign, ast.AnnAssign)
    for path in sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("__init__.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            assert isinstance(node, allowed), f"{path.relative_to(REPO)}:{node.lineno} runs code at import"
            if isinstance(node, ast.Expr):
                assert isinstance(node.value, ast.Constant), f"{path.relative_to(REPO)}:{node.lineno} calls at import"


@pytest.mark.parametrize("module", ["labnode.cli", "labnode.node", "labnode.record", "labnode.sources"])
def test_the_camera_pc_never_loads_the_head(module):
    code = (f"import sys, {module}\n"
            "print(','.join(m for m in ('clusterhead', 'numba', 'rerun') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"import {module} loaded: {r.stdout.strip()}"


def test_the_core_loads_no_io_dependency():
    core = sorted(module_name(p) for p in (REPO / "clusterhead" / "core").glob("*.py"))
    code = ("import sys\n" + "".join(f"import {m}\n" for m in core)
            + "print(','.join(m for m in ('zenoh', 'rerun', 'cv2', 'gi', 'matplotlib', 'usb', 'tqdm') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"the core loaded: {r.stdout.strip()}"
