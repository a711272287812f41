"""Calibrations of other tools: caliscope `camera_array.toml` and aniposelib/anipose `calibration.toml`.

Both hold OpenCV pinhole intrinsics and a world-to-camera pose x_cam = R X + t (caliscope: R as
a 3x3 matrix, aniposelib: a Rodrigues vector): a `camnet.camera.PinholeCamera.from_world`. camnet
needs the pose on the floor plane, so a `FloorFrame` (origin, up normal, x direction, world-to-scene
scale) maps a camera's centre C = -R^T t to the floor position and height, and its rotation, turned
into the floor frame, to yaw theta, tilt and roll (`camnet.camera.floor_pose_from_rotation`).
Export goes the other way (`camnet.camera.rotation`), with the floor frame as the world (Z up,
scene units by default), written with the one TOML writer (`camnet.files.toml_value`).
Text in, dataclasses out; the commands do the files. Errors name the input ("floor", "floor_x",
"floor_origin"), and the command names its flag.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import BadInput
from camnet.camera import LENS_LENGTHS, PinholeCamera, floor_pose_from_rotation, rotation
from camnet.errors import UserError
from camnet.files import toml_value
from camnet.scene import Camera, Intrinsics

FILE_LENS_LENGTHS = tuple(n for n in LENS_LENGTHS if n)
"""Distortion lengths a calibration file may hold (OpenCV's, but not none at all)."""


@dataclass(frozen=True)
class WorldCamera:
    """A camera of another tool, in that tool's world frame and units."""

    name: str
    intrinsics: Intrinsics
    rotation: np.ndarray  # (3, 3) world -> camera
    translation: np.ndarray  # (3,) world units
    error: float | None = None  # the tool's reported RMS (px), if any

    @property
    def camera(self) -> PinholeCamera:
        """The camera model, in the tool's world frame and units."""
        return PinholeCamera.from_world(self.rotation, self.translation, self.intrinsics)

    @property
    def center(self) -> np.ndarray:
        """The optical centre C = -R^T t (world units)."""
        return self.camera.centre

    @property
    def optical_axis(self) -> np.ndarray:
        """Unit world direction of the optical axis, R^T [0, 0, 1]."""
        return self.rotation.T @ np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------- reading the files


def _numbers(value, source: str, key: str) -> np.ndarray:
    """A TOML array of numbers as floats; anything else is the user's error, not a traceback."""
    try:
        return np.asarray(value, float)
    except (TypeError, ValueError):
        raise UserError("must be an array of numbers", source=source, field=key) from None


def _rotation(value, source: str, key: str) -> np.ndarray:
    """A Rodrigues vector or a 3x3 rotation matrix (re-orthonormalized) as a matrix."""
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
    """size, matrix and distortions of one camera table (pixels)."""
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
    if len(dist) not in FILE_LENS_LENGTHS:
        takes = ", ".join(map(str, FILE_LENS_LENGTHS[:-1])) + f" or {FILE_LENS_LENGTHS[-1]}"
        raise UserError(f"distortions: OpenCV takes {takes} coefficients, got {len(dist)}",
                        source=source, field=f"{key}.distortions")
    return Intrinsics(w, h, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), dist)


def _caliscope_cameras(tables: dict, source: str) -> list[WorldCamera]:
    """caliscope's [cameras.N] tables (ignored ones skipped), named cam_N."""
    cams = []
    for key, t in tables.items():
        where = f"cameras.{key}"
        if not isinstance(t, dict) or t.get("ignore", False):
            continue
        if "rotation" not in t or "translation" not in t:
            raise UserError("has no pose (rotation, translation): run caliscope's extrinsic calibration first",
                            source=source, field=where)
        cams.append(WorldCamera(f"cam_{t.get('cam_id', key)}", _intrinsics(t, source, where),
                                _rotation(t["rotation"], source, f"{where}.rotation"),
                                _numbers(t["translation"], source, f"{where}.translation").ravel(), t.get("error")))
    return cams


def _aniposelib_cameras(data: dict, source: str) -> list[WorldCamera]:
    """aniposelib's [cam_N] tables (any table with a matrix but metadata), named by their `name`."""
    cams = []
    for key, t in data.items():
        if key == "metadata" or not isinstance(t, dict) or "matrix" not in t:
            continue
        for need in ("rotation", "translation"):
            if need not in t:
                raise UserError("missing", source=source, field=f"{key}.{need}")
        cams.append(WorldCamera(str(t.get("name", key)), _intrinsics(t, source, key),
                                _rotation(t["rotation"], source, f"{key}.rotation"),
                                _numbers(t["translation"], source, f"{key}.translation").ravel()))
    return cams


def parse_calibration(text: str, source: str = "<calibration>") -> tuple[str, list[WorldCamera]]:
    """(format, cameras) of a caliscope camera_array.toml or an aniposelib calibration.toml."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"not TOML ({exc})", source=source) from None
    if isinstance(data.get("cameras"), dict):
        fmt, cams = "caliscope", _caliscope_cameras(data["cameras"], source)
    else:
        fmt, cams = "aniposelib", _aniposelib_cameras(data, source)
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
        """The frame with this up `normal`; e1 is `x_direction` (default world x) on the floor."""
        n = np.asarray(normal, float)
        if np.linalg.norm(n) < 1e-12:
            raise BadInput("the floor normal is zero", parameter="floor")
        n = n / np.linalg.norm(n)
        x = np.array([1.0, 0.0, 0.0]) if x_direction is None else np.asarray(x_direction, float)
        x = x - (x @ n) * n
        if np.linalg.norm(x) < 1e-6:
            if x_direction is not None:
                raise BadInput("the floor x direction is perpendicular to the floor", parameter="floor_x")
            x = np.array([0.0, 1.0, 0.0]) - n[1] * n
        e1 = x / np.linalg.norm(x)
        e2 = np.cross(n, e1)
        return FloorFrame(np.asarray(origin, float), e1, e2, n, float(scale))

    @property
    def basis(self) -> np.ndarray:
        """(3, 3) columns e1, e2, n: floor-frame directions to world ones."""
        return np.column_stack([self.e1, self.e2, self.normal])

    def to_floor(self, world_point: np.ndarray) -> tuple[np.ndarray, float]:
        """(floor position (2,), height above the floor), in scene units."""
        d = np.asarray(world_point, float) - self.origin
        return self.scale * np.array([d @ self.e1, d @ self.e2]), float(self.scale * (d @ self.normal))


def _vec3(text: str, parameter: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in re.split(r"[,\s]+", text.strip()) if x], float)
    except ValueError:
        raise BadInput(f"{text!r} is not three numbers X,Y,Z", parameter=parameter) from None
    if v.shape != (3,):
        raise BadInput(f"{text!r} is not three numbers X,Y,Z", parameter=parameter)
    if not np.all(np.isfinite(v)):
        raise BadInput(f"{text!r}: X,Y,Z must be finite", parameter=parameter)
    return v


FLOOR_HELP = ("xy (world z = 0, +z up) | xz | yz | point:X,Y,Z:normal:NX,NY,NZ | points:X,Y,Z;X,Y,Z;X,Y,Z | "
              "level:HEIGHT (up = the cameras' mean image-up direction, floor HEIGHT below their mean centre) | "
              "fit:HEIGHT (the plane through the camera centres is HEIGHT above the floor)")


def image_up(cam: "WorldCamera") -> np.ndarray:
    """World direction of the camera's image up (-y): the room's up for a camera mounted level."""
    return -cam.rotation.T @ np.array([0.0, 1.0, 0.0])


def mean_image_up(cams: list["WorldCamera"]) -> np.ndarray:
    """The cameras' mean image-up direction (unit)."""
    up = np.mean([image_up(c) for c in cams], axis=0)
    if np.linalg.norm(up) < 1e-6:
        raise BadInput("the cameras' up directions cancel out; give the floor explicitly", parameter="floor")
    return up / np.linalg.norm(up)


def _spec_height(spec: str, kind: str) -> float:
    """HEIGHT of `fit:HEIGHT` or `level:HEIGHT` (world units)."""
    try:
        height = float(spec[len(kind) + 1:])
    except ValueError:
        raise BadInput(f"cannot read {spec!r}; expected {kind}:HEIGHT (world units)", parameter="floor") from None
    if not math.isfinite(height):
        raise BadInput(f"{spec!r}: HEIGHT must be finite", parameter="floor")
    return height


def _axis_plane(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """xy, xz, yz: a world coordinate plane through the origin."""
    return np.zeros(3), np.eye(3)[{"xy": 2, "xz": 1, "yz": 0}[spec]]


def _point_and_normal(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """point:X,Y,Z:normal:NX,NY,NZ."""
    m = re.fullmatch(r"point:([^:]+):normal:([^:]+)", spec)
    if not m:
        raise BadInput(f"cannot read {spec!r}; expected {FLOOR_HELP}", parameter="floor")
    return _vec3(m[1], "floor"), _vec3(m[2], "floor")


def _three_points(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """points:X,Y,Z;X,Y,Z;X,Y,Z: three marked floor points, not on one line."""
    pts = [_vec3(p, "floor") for p in spec[len("points:"):].split(";")]
    if len(pts) != 3:
        raise BadInput(f"needs exactly 3 points on the floor, got {len(pts)}", parameter="floor")
    n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
    if np.linalg.norm(n) < 1e-9 * max(1.0, float(np.abs(pts).max()) ** 2):
        raise BadInput("the 3 floor points are on one line", parameter="floor")
    return pts[0], n


def _fitted_plane(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """fit:HEIGHT: the plane through the camera centres is HEIGHT above the floor."""
    height = _spec_height(spec, "fit")
    if len(cams) < 3:
        raise BadInput(f"fitting the floor needs at least 3 cameras, the file has {len(cams)}", parameter="floor")
    centers = np.array([c.center for c in cams])
    c0 = centers.mean(axis=0)
    _, s, vt = np.linalg.svd(centers - c0)
    if s[1] < 1e-6 * max(s[0], 1e-12):
        raise BadInput("the camera centres are on one line: give the floor as points: or point:...:normal:",
                       parameter="floor")
    n = vt[2]
    up = mean_image_up(cams)
    if n @ up < 0:
        n = -n
    angle = math.degrees(math.acos(float(np.clip(n @ up / np.linalg.norm(up), -1, 1))))
    if angle > 30:
        raise BadInput(f"the plane through the camera centres is {angle:.0f}° from the cameras' up direction: "
                       "the cameras are not at one height; use level:HEIGHT or give the floor", parameter="floor")
    return c0 - height * n, n


def _level_plane(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """level:HEIGHT: up is the cameras' mean image up, the floor HEIGHT below their mean centre."""
    height = _spec_height(spec, "level")
    n = mean_image_up(cams)
    spread = max(math.degrees(math.acos(float(np.clip(u @ n / np.linalg.norm(n), -1, 1))))
                 for u in (image_up(c) for c in cams))
    if spread > 20:
        raise BadInput(f"the cameras' up directions differ by up to {spread:.0f}° from their mean: some camera is "
                       "rolled or upside down; give the floor as points: or point:...:normal:", parameter="floor")
    centers = np.array([c.center for c in cams])
    return centers.mean(axis=0) - height * n / np.linalg.norm(n), n


_FLOOR_KINDS = (("point:", _point_and_normal), ("points:", _three_points), ("fit:", _fitted_plane),
                ("level:", _level_plane))


def _floor_plane(spec: str, cams: list[WorldCamera]) -> tuple[np.ndarray, np.ndarray]:
    """(a point on the floor, a normal) of a floor spec, world units."""
    if spec in ("xy", "xz", "yz"):
        return _axis_plane(spec, cams)
    for prefix, plane in _FLOOR_KINDS:
        if spec.startswith(prefix):
            return plane(spec, cams)
    raise BadInput(f"cannot read {spec!r}; expected {FLOOR_HELP}", parameter="floor")


def floor_from_spec(spec: str, cams: list[WorldCamera], x_direction: str | None = None,
                    origin: str | None = None, scale: float = 1.0) -> FloorFrame:
    """A floor spec (`FLOOR_HELP`, world units) -> FloorFrame; the normal is turned toward the cameras.

    `x_direction` (X,Y,Z): the floor's x axis; `origin` (X,Y,Z): the world point that is the
    scene's (0, 0); `scale`: scene length per world length.
    """
    spec = spec.strip()
    xdir = _vec3(x_direction, "floor_x") if x_direction else None
    point, n = _floor_plane(spec, cams)
    if np.linalg.norm(n) < 1e-12:
        raise BadInput("the floor normal is zero", parameter="floor")
    n = n / np.linalg.norm(n)
    centers = np.array([c.center for c in cams])
    if np.mean((centers - point) @ n) < 0:  # cameras are above the floor
        n = -n
    o = _vec3(origin, "floor_origin") if origin else point
    o = o - ((o - point) @ n) * n  # the origin on the plane
    return FloorFrame.make(o, n, xdir, scale)


@dataclass(frozen=True)
class FloorPose:
    name: str
    position: np.ndarray  # (2,) scene units
    theta: float  # radians
    height: float  # scene units above the floor
    tilt: float  # radians, downward positive
    roll: float  # radians, about the optical axis (camnet.camera's sign), kept in the scene as roll_deg
    intrinsics: Intrinsics


def floor_pose(cam: WorldCamera, floor: FloorFrame) -> FloorPose:
    """The camera's pose on the floor: its rotation in the floor frame, read as (theta, tilt, roll)."""
    pos, height = floor.to_floor(cam.center)
    theta, tilt, roll = floor_pose_from_rotation(cam.rotation @ floor.basis)
    return FloorPose(cam.name, pos, theta, height, tilt, roll, cam.intrinsics)


# ---------------------------------------------------------------------------- export


def world_from_floor(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a scene camera with the floor frame (X, Y on the floor, Z up) as the world."""
    if cam.height is None:
        raise UserError(f"camera {cam.id!r} has no height; exporting a 3-D pose needs it (set cameras.height)",
                        field="cameras")
    r = rotation(cam.theta, cam.tilt, cam.roll)
    center = np.array([cam.position[0], cam.position[1], cam.height])
    return r, -r @ center


def aniposelib_toml(cameras: tuple[Camera, ...], scale: float = 1.0) -> str:
    """aniposelib's calibration.toml for the scene cameras (world = floor frame, lengths times `scale`)."""
    out = []
    for i, cam in enumerate(cameras):
        if cam.intrinsics is None:
            raise UserError(f"camera {cam.id!r} has no intrinsics; run `calibrate intrinsics` first", field="cameras")
        r, t = world_from_floor(cam)
        k = cam.intrinsics
        out += [f"[cam_{i}]", f"name = {toml_value(cam.id)}", f"size = {toml_value([int(k.width), int(k.height)])}",
                f"matrix = {toml_value(k.matrix)}", f"distortions = {toml_value([float(v) for v in k.distortion])}",
                f"rotation = {toml_value(cv2.Rodrigues(r)[0].ravel())}", f"translation = {toml_value(t * scale)}", ""]
    out += ["[metadata]", f"adjusted = {toml_value(False)}", f"error = {toml_value(0.0)}", ""]
    return "\n".join(out)
