"""A camera's view reference: the image of the empty room it saw when it was calibrated, and the
pose and camera matrix it had then, so a node can tell that its camera has since turned.

The file is written by `calibrate reference` (after the room's calibration) and rewritten by
`calibrate repose` (after a bumped camera's pose is re-estimated); `labnode` reads it (node.toml's
`reference = "..."` of a camera) and compares its background with the image every few seconds
(`labnode.drift`). One TOML file names its image (PNG, beside it), both by default in the scene's
folder, ``references/<camera>.toml`` and ``references/<camera>.png`` (docs/calibration.md,
"A bumped camera"):

    camera = "cam03"
    image = "cam03.png"       # relative to this file
    width = 320               # px, the image's size (and the camera's)
    height = 240
    fx = 367.97               # px, the camera matrix when the reference was taken
    fy = 367.97
    cx = 158.45
    cy = 121.26
    theta_deg = 48.39         # the scene's pose of the camera then (degrees, as in the scene file)
    tilt_deg = 2.0
    roll_deg = 0.0

The pose is what turns an image shift into degrees of yaw and pitch with the one camera model
(`camnet.camera.turn_homography`); the node reports the change in those terms (`NodeInfo`'s
``pan_change_deg`` and ``tilt_change_deg``, docs/protocol.md), which is what `calibrate repose`
adds to the scene's theta and tilt. Angles in degrees in the file, radians inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from camnet.errors import read_user_toml
from camnet.fields import FieldReader
from camnet.files import atomic_write_bytes, atomic_write_text, toml_float
from camnet.scene import Intrinsics

REFERENCES_FOLDER = "references"
"""The folder, beside the scene file, that holds the cameras' references by default."""

MOVED_AT_DEG = 0.5
"""A camera whose view turned or tilted by this much (degrees) or more is moved: the head stops using
it (a turn of 1 degree moves the target's bearing by 1 degree, ten times a good pose fit's error;
the estimate's noise is a few hundredths of a degree, so 0.2 degrees is never taken for a bump)."""

BACK_BELOW_DEG = 0.3
"""A moved camera is back (usable again) once both changes are below this (degrees): the gap to
`MOVED_AT_DEG` keeps one that sits on the threshold from going back and forth."""

_KEYS = ("camera", "image", "width", "height", "fx", "fy", "cx", "cy", "theta_deg", "tilt_deg", "roll_deg")


@dataclass(frozen=True)
class ViewReference:
    """What a reference file says (angles in radians, lengths in pixels)."""

    camera_id: str
    image: Path  # the reference image (absolute, or relative to the working folder)
    lens: Intrinsics  # the camera matrix then and the image's size (the scene's own lens record)
    theta: float
    tilt: float
    roll: float = 0.0

    @property
    def width(self) -> int:
        return self.lens.width

    @property
    def height(self) -> int:
        return self.lens.height

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.theta, self.tilt, self.roll

    def matrix(self, scale: float = 1.0) -> list[list[float]]:
        """The camera matrix (3, 3) for the image scaled by `scale` (a node compares downscaled images)."""
        s, k = float(scale), self.lens
        return [[k.fx * s, 0.0, (k.cx + 0.5) * s - 0.5], [0.0, k.fy * s, (k.cy + 0.5) * s - 0.5], [0.0, 0.0, 1.0]]


def reference_path(scene_path: str | Path, camera_id: str) -> Path:
    """Where a camera's reference lives by default: ``references/<camera>.toml`` beside the scene file."""
    return Path(scene_path).parent / REFERENCES_FOLDER / f"{camera_id}.toml"


class _Reader(FieldReader):
    pass


def load_view_reference(path: str | Path) -> ViewReference:
    """Read and check a reference file; camnet.errors.UserError naming the file and the key."""
    path = Path(path)
    r = _Reader(str(path))
    data = read_user_toml(path)
    r.keys(data, "", _KEYS)
    camera = r.string(r.require(data, "", "camera"), "camera")
    image = path.parent / r.string(r.require(data, "", "image"), "image")
    if not image.is_file():
        raise r.fail("image", f"no such file {image}")
    width = r.integer(r.require(data, "", "width"), "width", minimum=8)
    height = r.integer(r.require(data, "", "height"), "height", minimum=8)
    fx, fy = (r.number(r.require(data, "", k), k, positive=True, unit="px") for k in ("fx", "fy"))
    cx, cy = (r.number(r.require(data, "", k), k, unit="px") for k in ("cx", "cy"))
    theta = r.number(r.require(data, "", "theta_deg"), "theta_deg")
    tilt = r.number(data.get("tilt_deg", 0.0), "tilt_deg", minimum=-89.0, maximum=89.0)
    roll = r.number(data.get("roll_deg", 0.0), "roll_deg", minimum=-180.0, maximum=180.0)
    return ViewReference(camera, image, Intrinsics(width, height, fx, fy, cx, cy), math.radians(theta),
                         math.radians(tilt), math.radians(roll))


def view_reference_text(ref: ViewReference) -> str:
    """The reference file's text (its image named relative to it: the two stay side by side)."""
    lines = [f"# camnet view reference of camera {ref.camera_id}: the empty room it saw when calibrated, and its pose",
             "# then (docs/calibration.md, \"A bumped camera\"); written by calibrate reference / calibrate repose",
             f"camera = \"{ref.camera_id}\"", f"image = \"{ref.image.name}\"",
             f"width = {ref.width}", f"height = {ref.height}"]
    k = ref.lens
    lines += [f"{name} = {toml_float(v, 6)}" for name, v in (("fx", k.fx), ("fy", k.fy), ("cx", k.cx), ("cy", k.cy))]
    lines += [f"{k} = {toml_float(math.degrees(v), 10)}" for k, v in
              (("theta_deg", ref.theta), ("tilt_deg", ref.tilt), ("roll_deg", ref.roll))]
    return "\n".join(lines) + "\n"


def write_view_reference(path: str | Path, ref: ViewReference, png: bytes) -> None:
    """Write the image (PNG bytes), then the file naming it, each atomically: a node that rereads the
    file when it changes never sees a file whose image is not there yet."""
    path = Path(path)
    atomic_write_bytes(path.parent / ref.image.name, png)
    atomic_write_text(path, view_reference_text(ref))


def turn_words(pan_deg: float, tilt_deg: float) -> str:
    """A view change in words: "turned 2.1° left", "tilted 1.0° down", or both."""
    parts = []
    if abs(pan_deg) >= 0.05 or abs(tilt_deg) < 0.05:
        parts.append(f"turned {abs(pan_deg):.1f}° {'left' if pan_deg >= 0 else 'right'}")
    if abs(tilt_deg) >= 0.05:
        parts.append(f"tilted {abs(tilt_deg):.1f}° {'down' if tilt_deg > 0 else 'up'}")
    return " and ".join(parts)


def is_moved(pan_deg: float, tilt_deg: float, was_moved: bool = False) -> bool:
    """Moved, with the hysteresis of `MOVED_AT_DEG` and `BACK_BELOW_DEG` (`was_moved`: it was so far)."""
    change = max(abs(pan_deg), abs(tilt_deg))
    return change >= BACK_BELOW_DEG if was_moved else change >= MOVED_AT_DEG
