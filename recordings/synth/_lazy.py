"""The synth package's names, each loaded from its module on first use (PEP 562: `recordings.synth`
imports `__getattr__` from here), so ``python -m recordings.synth`` reaches its signal handlers
(`camnet.cli.run_command`) before numpy and OpenCV load. With every module imported up front, a
Ctrl-C in the first half second of a fresh clone (no bytecode cache) met Python's default handler
inside OpenCV's loader, whose bare ``except:`` swallowed it: the render then ran on for minutes."""

from __future__ import annotations

import importlib
import sys

MODULES = {
    "cameras": ("RAY_ITERATIONS", "complete_scene", "pinhole"),
    "options": ("METRES", "TRUTH_FILE", "RenderOptions"),
    "plans": ("FrameSchedule", "grid_points", "inside_with_margin", "placement_plan", "prior_placements", "read_points",
              "trajectory_plan"),
    "render": ("CameraRenderer", "marked_walker_objects", "people_paths", "person_diameter", "person_objects",
               "render_session", "sigma_v", "tripod_objects", "walkers_plan"),
    "turn": ("render_turning_camera",),
    "views": ("TargetViews", "target_views", "true_scene"),
    "world": ("Box", "Column", "Room3D", "Rod", "Sphere", "trace_objects"),
}
"""recordings.synth's submodule -> the names the package gives from it."""
MODULE_OF = {name: module for module, names in MODULES.items() for name in names}
PACKAGE = "recordings.synth"

__all__ = sorted(MODULE_OF)


def __getattr__(name: str):
    """`recordings.synth.<name>`: imported from its module the first time, then kept in the package."""
    module = MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {PACKAGE!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{PACKAGE}.{module}"), name)
    setattr(sys.modules[PACKAGE], name, value)
    return value


def __dir__() -> list[str]:
    return sorted(set(vars(sys.modules[PACKAGE])) | set(__all__))
