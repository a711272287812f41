"""Recipes of the bundled sessions; regenerates them bit-for-bit.

    python -m recordings.build demo          # recordings/demo/
    python -m recordings.build calib-demo    # recordings/calib-demo/
    python -m recordings.build walkers       # recordings/walkers/
    python -m recordings.build all --check   # regenerate into a temporary folder and compare bytes

`demo`: the experimental room of the paper (section 3.2, Fig. 8/9): 16 webcams (FOV 47 deg) around a
22' x 19' room, inches; the target placed 100 times from the Fig. 9 prior, 2 frames per placement
after 6 empty-room frames. The scene's static occluders (and moving-occluder priors) are virtual,
as in the paper: not in the pixels. Each camera's measurement carries the paper's measured noise
(sigma_o = 1 in, zeta = 0.0012), injected as a lateral offset of the marker in that camera's view.

`calib-demo`: a calibration session in the same room: the target at a 6 x 5 grid of floor points,
visited 3 times; the cameras' true theta differs from the nominal scene by up to 2 deg. The session
holds the nominal scene; `truth.toml` beside it holds the true one (theta, sigma_o = 0.5 in,
zeta = 1e-4), so calibration tests can check what they recover.

`walkers`: several people (issue 20): the same room seen by 8 of its cameras, 6 walkers on their own
random-waypoint paths for 12 s, the last wearing the target colour round its waist (the target,
`RenderOptions.marked_walker`), the others the session's people; the scene's `[people]` section
holds the walkers' body (radius 6 in, height 1.72 m), so `clusterhead run` tracks everyone.
"""

from __future__ import annotations

import filecmp
import math
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from camnet.errors import UserError
from camnet.presets import paper_fig9_scene
from camnet.scene import Intrinsics, MovingOccluders, Scene
from camnet.scene_people import PeopleModel

from recordings.session import Session, load_session
from recordings.synth import (FrameSchedule, RenderOptions, grid_points, placement_plan, prior_placements,
                              render_session, walkers_plan)

RECORDINGS = Path(__file__).resolve().parent
NAMES = ("demo", "calib-demo", "walkers")
WALKER_CAMERAS = ("cam01", "cam03", "cam05", "cam07", "cam09", "cam11", "cam13", "cam15")


@dataclass(frozen=True)
class Recipe:
    """How a bundled session is rendered (everything `render` needs)."""

    name: str
    scene: Scene  # what the pixels are rendered from
    recorded_scene: Scene | None  # what the session says, when it differs (calibration)
    plan: FrameSchedule  # the target per frame
    seed: int
    opts: RenderOptions
    people: int = 0


def lab_cameras(scene: Scene, rng: np.random.Generator, width: int = 320, height: int = 240,
                tilt_deg: float = 2.0) -> Scene:
    """Give every camera calibrated-looking intrinsics (mild barrel distortion, principal point
    a little off centre) and a slight downward tilt, as webcams on a lab's walls have."""
    cams = []
    for c in scene.cameras:
        base = Intrinsics.from_fov(width, height, c.fov)
        k1 = round(-0.06 + 0.01 * float(rng.standard_normal()), 5)
        intr = Intrinsics(width, height, round(base.fx, 4), round(base.fy, 4),
                          round(base.cx + float(rng.normal(0, 2.0)), 3), round(base.cy + float(rng.normal(0, 2.0)), 3),
                          (k1, 0.012, 0.0, 0.0, 0.0))
        cams.append(replace(c, intrinsics=intr, tilt=math.radians(tilt_deg)))
    return replace(scene, cameras=tuple(cams))


def demo_recipe(placements: int = 100) -> Recipe:
    seed = 2006
    scene = lab_cameras(paper_fig9_scene(np.random.default_rng(9)), np.random.default_rng((seed, 11)))
    scene = replace(scene, source="recordings/demo/scene.toml")
    pts = prior_placements(scene, placements, np.random.default_rng((seed, 8)), margin=12.0)
    plan = placement_plan(pts, frames_per_placement=2, background_frames=6)
    opts = RenderOptions(noise_sigma_o=1.0, noise_zeta=0.0012, render_static_occluders=False)
    return Recipe("demo", scene, None, plan, seed, opts)


def calib_recipe() -> Recipe:
    seed = 2007
    nominal = lab_cameras(paper_fig9_scene(np.random.default_rng(9)), np.random.default_rng((seed, 11)))
    nominal = replace(nominal, static_occluders=(), moving_occluders=MovingOccluders(12.0, ()))
    rng = np.random.default_rng((seed, 12))
    true_cams = []
    for c in nominal.cameras:
        d_theta = float(np.clip(rng.normal(0.0, 1.0), -2.0, 2.0))
        true_cams.append(replace(c, theta=c.theta + math.radians(round(d_theta, 4)), sigma_o=0.5, zeta=1e-4))
    truth = replace(nominal, cameras=tuple(true_cams))
    pts = grid_points(nominal, 6, 5, margin=30.0)
    visits = np.vstack([pts, pts[::-1], pts])
    plan = placement_plan(visits, frames_per_placement=1, background_frames=6, kind="calibration")
    opts = RenderOptions(noise_sigma_o=0.5, noise_zeta=1e-4, render_static_occluders=False)
    return Recipe("calib-demo", truth, nominal, plan, seed, opts)


def walkers_recipe(walkers: int = 6, seconds: float = 12.0) -> Recipe:
    seed = 2020
    room = lab_cameras(paper_fig9_scene(np.random.default_rng(9)), np.random.default_rng((2006, 11)))
    people = PeopleModel(radius=6.0, height=round(1.72 / 0.0254, 2), birth_hits=2, death_misses=15,
                         gate=round(1.0 / 0.0254, 2), accel_sigma=round(0.3 / 0.0254, 2),
                         speed_sigma=round(1.0 / 0.0254, 2))
    scene = replace(room, cameras=tuple(c for c in room.cameras if c.id in WALKER_CAMERAS), static_occluders=(),
                    moving_occluders=MovingOccluders(12.0, ()), people_given=people,
                    source="recordings/walkers/scene.toml")
    opts = RenderOptions(supersample=1, quality=40, render_static_occluders=False, marked_walker=True,
                         person_diameter=12.0 * 0.0254)
    plan = walkers_plan(scene, walkers, int(round(seconds * opts.fps)), seed, opts)
    return Recipe("walkers", scene, None, plan, seed, opts, people=walkers - 1)


def recipe(name: str) -> Recipe:
    if name == "walkers":
        return walkers_recipe()
    if name == "demo":
        return demo_recipe()
    if name == "calib-demo":
        return calib_recipe()
    raise UserError(f"unknown session {name!r} (expected one of: {', '.join(NAMES)})", source="recordings.build")


def render(r: Recipe, out: Path, only_cameras: Sequence[str] | None = None, progress: bool = True) -> Session:
    meta = {"recipe": f"python -m recordings.build {r.name}", "seed": r.seed}
    return render_session(out, r.scene, r.plan, seed=r.seed, people=r.people, opts=r.opts,
                          recorded_scene=r.recorded_scene, meta=meta, progress=progress, only_cameras=only_cameras)


def build(name: str, out: Path | None = None) -> Session:
    """Render into a temporary folder beside the target, then swap it in."""
    r = recipe(name)
    out = out or RECORDINGS / name
    tmp = out.parent / f".{out.name}.building"
    old = out.parent / f".{out.name}.old"
    for p in (tmp, old):
        shutil.rmtree(p, ignore_errors=True)
    render(r, tmp)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    return load_session(out)


def compare_folders(a: Path, b: Path) -> list[str]:
    """Names of files that differ or exist on one side only."""
    names = sorted({p.name for p in a.iterdir()} | {p.name for p in b.iterdir()})
    return [n for n in names if not ((a / n).is_file() and (b / n).is_file()
                                     and filecmp.cmp(a / n, b / n, shallow=False))]


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


if __name__ == "__main__":  # python -m recordings.build (the command is recordings.commands.build)
    from camnet.cli import run_command

    sys.exit(run_command("recordings.commands.build"))
