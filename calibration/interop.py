"""Calibrations of other tools: caliscope `camera_array.toml` and aniposelib/anipose `calibration.toml`.

Both hold OpenCV pinhole intrinsics and a world-to-camera pose x_cam = R X + t (caliscope: R as
a 3x3 matrix, aniposelib: a Rodrigues vector). camnet needs the pose on the floor plane, so a
`FloorFrame` (origin, up normal, x direction, world-to-scene scale) maps a camera's centre
C = -R^T t and optical axis R^T [0, 0, 1] to the floor position, yaw theta, height and tilt.
Export goes the other way, with the floor frame as the world (Z up, scene units by default).
Text in, dataclasses out; the CLI does the files.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass

import cv2
import numpy as np

from camnet.errors import UserError
from camnet.scene import METRES_PER_UNIT, Camera, Intrinsics

LENGTH_IN_M = METRES_PER_UNIT  # the scene's own table of units


@dataclass(frozen=True)
class WorldCamera:
    """A camera of another tool, in that tool's world frame and units."""

    name: str
    intrinsics: Intrinsics
    rotation: np.ndarray  # (3, 3) world -> camera
    translation: np.ndarray  # (3,)
    error: float | None = None  # the tool's reported RMS (px), if any

    @property
    def center(self) -> np.ndarray:
        return -self.rotation.T @ self.translation

    @property
    def optical_axis(self) -> np.ndarray:
        return self.rotation.T @ np.array([0.0, 0.0, 1.0])


def _numbers(value, source: str, key: str) -> np.ndarray:
    """A TOML array of numbers as floats; anything else is the user's error, not a traceback."""
    try:
        return np.asarray(value, float)
    except (TypeError, ValueError):
        raise UserError("must be an array of numbers", source=source, field=key) from None


def _rotation(value, source: str, key: str) -> np.ndarray:
    arr = _numbers(value, source, key)
    if arr.shape == (3,):
        return cv2.Rodrigues(arr)[0]
    if arr.shape == (3, 3):
        u, _, vt = np.linalg.svd(arr)
        if np.abs(arr - u @ vt).max() > 1e-3 or np.linalg.det(arr) < 0:
            raise UserError("is not a rotation matrix", source=source, field=key)
        return u @ vt
    raise UserError(f"must be a Rodrigues vector [3] or a matrix [3, 3], got shape {list(arr.shape)}",
                    source=source, field=key)


def _intrinsics(table: dict, source: str, key: str) -> Intrinsics:
    try:
        w, h = (int(x) for x in table["size"])
        k = np.asarray(table["matrix"], float)
        dist = tuple(float(x) for x in np.asarray(table.get("distortions", [0.0] * 5), float).ravel())
    except KeyError as exc:
        raise UserError("missing", source=source, field=f"{key}.{exc.args[0]}") from None
    except (TypeError, ValueError):
        raise UserError("size, matrix or distortions not numeric", source=source, field=key) from None
    if k.shape != (3, 3) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise UserError(f"matrix must be a 3x3 camera matrix, got {k.tolist()}", source=source, field=f"{key}.matrix")
    if len(dist) not in (4, 5, 8, 12, 14):
        raise UserError(f"distortions: OpenCV takes 4, 5, 8, 12 or 14 coefficients, got {len(dist)}",
                        source=source, field=f"{key}.distortions")
    return Intrinsics(w, h, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), dist)


def parse_calibration(text: str, source: str = "<calibration>") -> tuple[str, list[WorldCamera]]:
    """(format, cameras) of a caliscope camera_array.toml or an aniposelib calibration.toml."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"not TOML ({exc})", source=source) from None
    cams: list[WorldCamera] = []
    if isinstance(data.get("cameras"), dict):  # caliscope
        fmt = "caliscope"
        for key, t in data["cameras"].items():
            where = f"cameras.{key}"
            if not isinstance(t, dict):
                continue
            if t.get("ignore", False):
                continue
            if "rotation" not in t or "translation" not in t:
                raise UserError("has no pose (rotation, translation): run caliscope's extrinsic calibration first",
                                source=source, field=where)
            name = f"cam_{t.get('cam_id', key)}"
            cams.append(WorldCamera(name, _intrinsics(t, source, where), _rotation(t["rotation"], source,
                                    f"{where}.rotation"), _numbers(t["translation"], source, f"{where}.translation").ravel(),
                                    t.get("error")))
    else:
        fmt = "aniposelib"
        for key, t in data.items():
            if key == "metadata" or not isinstance(t, dict) or "matrix" not in t:
                continue
            for need in ("rotation", "translation"):
                if need not in t:
                    raise UserError("missing", source=source, field=f"{key}.{need}")
            cams.append(WorldCamera(str(t.get("name", key)), _intrinsics(t, source, key),
                                    _rotation(t["rotation"], source, f"{key}.rotation"),
                                    _numbers(t["translation"], source, f"{key}.translation").ravel()))
    if not cams:
        raise UserError("no cameras found (expected caliscope [cameras.N] or aniposelib [cam_N] tables)",
                        source=source)
    for c in cams:
        if c.translation.shape != (3,):
            raise UserError(f"translation must have 3 numbers, got {c.translation.size}", source=source,
                            field=c.name)
    return fmt, cams


# ---------------------------------------------------------------------------- the floor


@dataclass(frozen=True)
class FloorFrame:
    """The floor in a world frame: origin and basis (e1, e2 on the floor, n up), world units -> scene."""

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    scale: float = 1.0  # scene length per world length

    @staticmethod
    def make(origin, normal, x_direction=None, scale: float = 1.0) -> "FloorFrame":
        n = np.asarray(normal, float)
        if np.linalg.norm(n) < 1e-12:
            raise UserError("the floor normal is zero", source="--floor")
        n = n / np.linalg.norm(n)
        x = np.array([1.0, 0.0, 0.0]) if x_direction is None else np.asarray(x_direction, float)
        x = x - (x @ n) * n
        if np.linalg.norm(x) < 1e-6:
            if x_direction is not None:
                raise UserError("the floor x direction is perpendicular to the floor", source="--floor-x")
            x = np.array([0.0, 1.0, 0.0]) - n[1] * n
        e1 = x / np.linalg.norm(x)
        e2 = np.cross(n, e1)
        return FloorFrame(np.asarray(origin, float), e1, e2, n, float(scale))

    def to_floor(self, world_point: np.ndarray) -> tuple[np.ndarray, float]:
        """(floor position (2,), height above the floor), in scene units."""
        d = np.asarray(world_point, float) - self.origin
        return self.scale * np.array([d @ self.e1, d @ self.e2]), float(self.scale * (d @ self.normal))


def _vec3(text: str, flag: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in re.split(r"[,\s]+", text.strip()) if x], float)
    except ValueError:
        raise UserError(f"{text!r} is not three numbers X,Y,Z", source=flag) from None
    if v.shape != (3,):
        raise UserError(f"{text!r} is not three numbers X,Y,Z", source=flag)
    return v


FLOOR_HELP = ("xy (world z = 0, +z up) | xz | yz | point:X,Y,Z:normal:NX,NY,NZ | points:X,Y,Z;X,Y,Z;X,Y,Z | "
              "level:HEIGHT (up = the cameras' mean image-up direction, floor HEIGHT below their mean centre) | "
              "fit:HEIGHT (the plane through the camera centres is HEIGHT above the floor)")


def image_up(cam: "WorldCamera") -> np.ndarray:
    """World direction of the camera's image up (-y): the room's up for a camera mounted level."""
    return -cam.rotation.T @ np.array([0.0, 1.0, 0.0])


def mean_image_up(cams: list["WorldCamera"]) -> np.ndarray:
    up = np.mean([image_up(c) for c in cams], axis=0)
    if np.linalg.norm(up) < 1e-6:
        raise UserError("the cameras' up directions cancel out; give the floor explicitly", source="--floor")
    return up / np.linalg.norm(up)


def floor_from_spec(spec: str, cams: list[WorldCamera], x_direction: str | None = None,
                    origin: str | None = None, scale: float = 1.0) -> FloorFrame:
    """The --floor option (world units) -> FloorFrame; the normal is turned toward the cameras."""
    spec = spec.strip()
    centers = np.array([c.center for c in cams])
    xdir = _vec3(x_direction, "--floor-x") if x_direction else None
    if spec in ("xy", "xz", "yz"):
        axis = {"xy": 2, "xz": 1, "yz": 0}[spec]
        n = np.eye(3)[axis]
        point = np.zeros(3)
    elif spec.startswith("point:"):
        m = re.fullmatch(r"point:([^:]+):normal:([^:]+)", spec)
        if not m:
            raise UserError(f"cannot read {spec!r}; expected {FLOOR_HELP}", source="--floor")
        point, n = _vec3(m[1], "--floor"), _vec3(m[2], "--floor")
    elif spec.startswith("points:"):
        pts = [_vec3(p, "--floor") for p in spec[len("points:"):].split(";")]
        if len(pts) != 3:
            raise UserError(f"needs exactly 3 points on the floor, got {len(pts)}", source="--floor")
        n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
        if np.linalg.norm(n) < 1e-9 * max(1.0, float(np.abs(pts).max()) ** 2):
            raise UserError("the 3 floor points are on one line", source="--floor")
        point = pts[0]
    elif spec.startswith("fit:"):
        try:
            height = float(spec[4:])
        except ValueError:
            raise UserError(f"cannot read {spec!r}; expected fit:HEIGHT (world units)", source="--floor") from None
        if len(cams) < 3:
            raise UserError(f"fitting the floor needs at least 3 cameras, the file has {len(cams)}", source="--floor")
        c0 = centers.mean(axis=0)
        _, s, vt = np.linalg.svd(centers - c0)
        if s[1] < 1e-6 * max(s[0], 1e-12):
            raise UserError("the camera centres are on one line: give the floor as points: or point:...:normal:",
                            source="--floor")
        n = vt[2]
        up = mean_image_up(cams)
        if n @ up < 0:
            n = -n
        angle = math.degrees(math.acos(float(np.clip(n @ up / np.linalg.norm(up), -1, 1))))
        if angle > 30:
            raise UserError(f"the plane through the camera centres is {angle:.0f}° from the cameras' up direction: "
                            "the cameras are not at one height; use level:HEIGHT or give the floor", source="--floor")
        point = c0 - height * n
    elif spec.startswith("level:"):
        try:
            height = float(spec[6:])
        except ValueError:
            raise UserError(f"cannot read {spec!r}; expected level:HEIGHT (world units)", source="--floor") from None
        n = mean_image_up(cams)
        spread = max(math.degrees(math.acos(float(np.clip(u @ n / np.linalg.norm(n), -1, 1))))
                     for u in (image_up(c) for c in cams))
        if spread > 20:
            raise UserError(f"the cameras' up directions differ by up to {spread:.0f}° from their mean: some camera is "
                            "rolled or upside down; give the floor as points: or point:...:normal:", source="--floor")
        point = centers.mean(axis=0) - height * n / np.linalg.norm(n)
    else:
        raise UserError(f"cannot read {spec!r}; expected {FLOOR_HELP}", source="--floor")
    if np.linalg.norm(n) < 1e-12:
        raise UserError("the floor normal is zero", source="--floor")
    n = n / np.linalg.norm(n)
    if np.mean((centers - point) @ n) < 0:  # cameras are above the floor
        n = -n
    o = _vec3(origin, "--floor-origin") if origin else point
    o = o - ((o - point) @ n) * n  # the origin on the plane
    return FloorFrame.make(o, n, xdir, scale)


@dataclass(frozen=True)
class FloorPose:
    name: str
    position: np.ndarray  # (2,) scene units
    theta: float  # radians
    height: float  # scene units above the floor
    tilt: float  # radians, downward positive
    roll: float  # radians, the image's horizon against the floor (camnet assumes 0)
    intrinsics: Intrinsics


def floor_pose(cam: WorldCamera, floor: FloorFrame) -> FloorPose:
    pos, height = floor.to_floor(cam.center)
    z = cam.optical_axis
    x = cam.rotation.T @ np.array([1.0, 0.0, 0.0])
    theta = math.atan2(z @ floor.e2, z @ floor.e1)
    tilt = math.asin(float(np.clip(-(z @ floor.normal), -1.0, 1.0)))
    # roll: the camera's x axis against the horizontal direction perpendicular to the axis
    horiz = np.cross(z, floor.normal)
    roll = 0.0
    if np.linalg.norm(horiz) > 1e-9:
        horiz /= np.linalg.norm(horiz)
        roll = math.atan2(float(np.cross(horiz, x) @ z), float(horiz @ x))
    return FloorPose(cam.name, pos, theta, height, tilt, roll, cam.intrinsics)


# ---------------------------------------------------------------------------- export


def world_from_floor(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a scene camera with the floor frame (X, Y on the floor, Z up) as the world."""
    if cam.height is None:
        raise UserError(f"camera {cam.id!r} has no height; exporting a 3-D pose needs it (set cameras.height)",
                        field="cameras")
    c, s = math.cos(cam.theta), math.sin(cam.theta)
    fwd, left, up = np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0.0, 0.0, 1.0])
    ct, st = math.cos(cam.tilt), math.sin(cam.tilt)
    z = fwd * ct - up * st
    y = -up * ct - fwd * st
    x = -left
    r = np.vstack([x, y, z])
    center = np.array([cam.position[0], cam.position[1], cam.height])
    return r, -r @ center


def aniposelib_toml(cameras: tuple[Camera, ...], scale: float = 1.0) -> str:
    """aniposelib's calibration.toml for the scene cameras (world = floor frame, times `scale`)."""
    out = []
    for i, cam in enumerate(cameras):
        if cam.intrinsics is None:
            raise UserError(f"camera {cam.id!r} has no intrinsics; run `calibrate intrinsics` first", field="cameras")
        r, t = world_from_floor(cam)
        rvec = cv2.Rodrigues(r)[0].ravel()
        k = cam.intrinsics
        out += [f"[cam_{i}]", f'name = "{cam.id}"', f"size = [ {k.width}, {k.height},]",
                "matrix = [ " + ", ".join("[ " + ", ".join(repr(float(v)) for v in row) + ",]" for row in k.matrix)
                + ",]",
                "distortions = [ " + ", ".join(repr(float(v)) for v in k.distortion) + ",]",
                "rotation = [ " + ", ".join(repr(float(v)) for v in rvec) + ",]",
                "translation = [ " + ", ".join(repr(float(v) * scale) for v in t) + ",]", ""]
    out += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    return "\n".join(out)
