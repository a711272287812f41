"""A fresh clone's set-up prints nothing alarming: the editable install that `make demo` and
`make test` run (pip install -e .) raises no warning from the build backend.

The build backend's PEP 660 hook runs here as pip runs it (in a subprocess, in a copy of the
project), offline: with the setuptools this interpreter has, which the `dev` extra keeps new
enough. pip shows the backend's Python warnings to the user as a `!!`-framed block; logging
output it hides, so that is not checked."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("camnet", "labnode", "clusterhead", "calibration", "recordings")
SETUPTOOLS_FOR_SPDX = (77, 0)  # the first that reads `license = "BSD-3-Clause"` (PEP 639)

BUILD = """
import json, sys, tempfile, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    from setuptools import build_meta
    wheel = build_meta.build_editable(tempfile.mkdtemp())
print(json.dumps({"wheel": wheel,
                  "warnings": [f"{w.category.__name__}: {str(w.message).strip().splitlines()[0]}" for w in caught]}))
"""


def _setuptools_version() -> tuple[int, ...] | None:
    try:
        import setuptools
    except ImportError:
        return None
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2] if p.isdigit())


def _copy_project(dest: Path) -> None:
    """pyproject.toml, the README it names and the packages' Python files (what discovery reads)."""
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, dest / name)
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, dest / pkg, ignore=lambda d, names: [
            n for n in names if n == "__pycache__" or (Path(d, n).is_file() and not n.endswith(".py"))])


def test_the_editable_install_raises_no_build_warning(tmp_path):
    version = _setuptools_version()
    if version is None or version < SETUPTOOLS_FOR_SPDX:
        pytest.skip(f"setuptools {version} cannot build this project offline (the dev extra installs >= 77)")
    _copy_project(tmp_path)
    run = subprocess.run([sys.executable, "-c", BUILD], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["wheel"].endswith(".whl")
    assert result["warnings"] == [], result["warnings"]
    assert "!!" not in run.stderr and "Traceback" not in run.stderr, run.stderr
