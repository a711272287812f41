"""The scene file (TOML): the one contract users write, calibration fills and every part reads.

This module owns its schema, its loading and validation, and its writing. Lengths are in the
file's one `units`; angles are degrees in the file and radians in the dataclasses.
See docs/scene-file.md for the keys.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from camnet.camera import distort, floor_normal
from camnet.errors import UserError, read_user_text
from camnet.fields import FieldReader
from camnet.scene_people import PeopleModel, default_people, people_lines, read_people
from camnet.files import atomic_write_text, toml_float, toml_value
from camnet.polygons import (  # noqa: F401  re-exported: camnet.scene is where readers look first
    CIRCLE_POLYGON_VERTICES, circle_polygon, distance_to_polygon_edges, point_in_polygon, polygon_area,
    polygon_centroid)
from camnet.protocol import ProtocolError, validate_name

UNITS = ("inch", "ft", "m", "cm", "mm")
_DIGITS = 10  # decimals a scene file keeps (its values are measured to far less)
METRES_PER_UNIT = {"inch": 0.0254, "ft": 0.3048, "m": 1.0, "cm": 0.01, "mm": 0.001}
OCCLUSION_MODELS = ("exact", "paper")
TARGET_POSITIONS = ("prior", "uniform")  # room design's targets: from [target]'s Gaussian, or uniform over the floor
SELECTION_METHODS = ("greedy", "optimal", "closest", "uniform")
MIN_QUADRATURE_POINTS = 16  # smallest quadrature rule accepted ([selection] quadrature_points, --quadrature-points)
MIN_FOV_DEG = 0.1  # narrower is no lab camera (a telescope, or a value in radians)
MAX_QUADRATURE_POINTS = 8192  # largest: the metric's tables grow with it (512 is converged to 1 %, docs/math.md)


class SceneError(UserError):
    """A scene file that cannot be used: names the file, the key and the reason."""


# ---------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class GaussianPrior:
    """A 2-D Gaussian over floor positions (scene units)."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2), symmetric positive definite


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one camera (pixels) and OpenCV distortion (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @staticmethod
    def from_fov(width: int, height: int, fov: float) -> "Intrinsics":
        """Ideal intrinsics for a horizontal field of view `fov` (radians)."""
        fx = (width / 2.0) / math.tan(fov / 2.0)
        return Intrinsics(width, height, fx, fx, (width - 1) / 2.0, (height - 1) / 2.0)


@dataclass(frozen=True)
class Camera:
    id: str
    position: np.ndarray  # (2,) floor position of the optical centre
    theta: float  # optical-axis angle, radians counter-clockwise from +x
    fov: float  # horizontal field of view, radians, in (0, pi)
    sigma_o: float  # noise model sigma_v^2 = sigma_o^2 + zeta * d^2 (length units)
    zeta: float  # (dimensionless)
    height: float | None = None  # optical centre above the floor (length units), if known
    tilt: float = 0.0  # downward pitch, radians
    intrinsics: Intrinsics | None = None
    home_room: str | None = None  # the room whose node serves it (a shared camera); None: the scene's room
    roll: float = 0.0  # about the optical axis, radians (camnet.camera's sign: the horizon rises to the right)

    @property
    def axis(self) -> np.ndarray:
        """Unit optical axis in the floor plane."""
        return np.array([math.cos(self.theta), math.sin(self.theta)])

    @property
    def a(self) -> np.ndarray:
        """The paper's a_i: the image's leftward direction on the floor, [-sin(theta), cos(theta)]
        without roll (`camnet.camera.floor_normal`; docs/math.md, "One camera geometry")."""
        return floor_normal(self.theta, self.tilt, self.roll)


@dataclass(frozen=True)
class Room:
    boundary: np.ndarray  # (K, 2) polygon, counter-clockwise
    circle: tuple[np.ndarray, float] | None = None  # (center, radius) when given as a circle
    name: str = "lab"

    @property
    def center(self) -> np.ndarray:
        if self.circle is not None:
            return self.circle[0]
        return polygon_centroid(self.boundary)

    def contains(self, points: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
        """True for points inside the room or on its boundary (within `tolerance`)."""
        pts = np.atleast_2d(np.asarray(points, float))
        if self.circle is not None:
            c, r = self.circle
            return np.linalg.norm(pts - c, axis=1) <= r * (1 + tolerance) + tolerance
        scale = float(np.ptp(self.boundary, axis=0).max())
        return point_in_polygon(pts, self.boundary) | (
            distance_to_polygon_edges(pts, self.boundary) <= tolerance * max(scale, 1.0)
        )


@dataclass(frozen=True)
class StaticOccluder:
    polygon: np.ndarray  # (K, 2)
    height: float | None = None  # for rendering; the metric treats occluders as full height


@dataclass(frozen=True)
class MovingOccluders:
    diameter: float
    priors: tuple[GaussianPrior, ...] = ()


@dataclass(frozen=True)
class SelectionConfig:
    k: int | None = None
    method: str = "greedy"
    occlusion_model: str = "exact"
    quadrature_points: int | None = None  # None: the converged default of clusterhead.core.quadrature


@dataclass(frozen=True)
class Scene:
    units: str
    room: Room
    cameras: tuple[Camera, ...]
    static_occluders: tuple[StaticOccluder, ...]
    target: GaussianPrior
    moving_occluders: MovingOccluders
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    source: str = "<scene>"
    target_height: float | None = None  # [target] height as given (scene units); see `target_centre_height`
    people_given: PeopleModel | None = None  # [people] as given; see `people`
    target_height_sd: float | None = None  # [target] height_sd (scene units): rows inform the Bayes fix when given
    target_positions: str = "prior"  # [target] positions: where room design draws targets (TARGET_POSITIONS)

    @property
    def people(self) -> PeopleModel:
        """The people's body model and tracker settings: `[people]`, else its defaults in these units."""
        return self.people_given or default_people(METRES_PER_UNIT[self.units])

    @property
    def target_centre_height(self) -> float | None:
        """Height of the target's centre above the floor (scene units) that the localizers and the
        metric linearize at: `[target] height`, else the cameras' mean height (exactly their
        common height when they share one); None when no camera has a height (the target is then
        taken at each camera's own height)."""
        if self.target_height is not None:
            return self.target_height
        heights = [c.height for c in self.cameras if c.height is not None]
        if not heights:
            return None
        if all(h == heights[0] for h in heights):
            return float(heights[0])
        return float(np.mean(heights))

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(c.id for c in self.cameras)

    @property
    def shared_cameras(self) -> dict[str, str]:
        """Camera id -> home room, for the cameras another room's node serves (asked under that
        room's keys); the scene's own cameras are not in it."""
        return {c.id: c.home_room for c in self.cameras if c.home_room not in (None, self.room.name)}

    def camera_index(self, ids: Iterable[str]) -> list[int]:
        lookup = {c.id: i for i, c in enumerate(self.cameras)}
        out = []
        for cid in ids:
            if cid not in lookup:
                raise UserError(f"unknown camera id {cid!r} (scene has {', '.join(lookup)})",
                                source=self.source, field="cameras")
            out.append(lookup[cid])
        return out

    def with_priors(self, target: GaussianPrior | None = None,
                    moving: Iterable[GaussianPrior] | None = None) -> "Scene":
        mo = self.moving_occluders
        if moving is not None:
            mo = replace(mo, priors=tuple(moving))
        return replace(self, target=target or self.target, moving_occluders=mo)


# ---------------------------------------------------------------------------- loading


class _Reader(FieldReader):
    """The scene file's reader: the generic field checks plus polygons and Gaussian priors."""

    error = SceneError

    def polygon(self, value: Any, key: str) -> np.ndarray:
        poly = self.array(value, key, (None, 2))
        if len(poly) < 3:
            raise self.fail(key, f"a polygon needs at least 3 vertices, got {len(poly)}")
        area = polygon_area(poly)
        if abs(area) < 1e-12:
            raise self.fail(key, "polygon has zero area")
        return poly if area > 0 else poly[::-1].copy()

    def gaussian(self, data: Any, key: str) -> GaussianPrior:
        data = self.table(data, key)
        self.keys(data, key, ("mean", "cov"))
        mean = self.array(self.require(data, key, "mean"), f"{key}.mean", (2,))
        cov = self.array(self.require(data, key, "cov"), f"{key}.cov", (2, 2))
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
            raise self.fail(f"{key}.cov", "must be symmetric")
        eig = np.linalg.eigvalsh(cov)
        if eig.min() <= 0:
            raise self.fail(f"{key}.cov", f"not positive definite (eigenvalues {eig[0]:.4g}, {eig[1]:.4g})")
        return GaussianPrior(mean, 0.5 * (cov + cov.T))


_TOP_KEYS = ("units", "room", "cameras", "static_occluders", "target", "moving_occluders", "selection", "people")
_CAMERA_KEYS = ("id", "position", "theta_deg", "fov_deg", "sigma_o", "zeta", "height", "tilt_deg", "roll_deg",
                "intrinsics", "room")
_INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "distortion")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; raises SceneError with file, key and reason."""
    return parse_scene(read_user_text(path, SceneError), str(path))


def parse_scene(text: str, source: str = "<scene>") -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"invalid TOML: {exc}", source=source) from None
    return scene_from_dict(data, source)


def scene_from_dict(data: Mapping[str, Any], source: str = "<scene>") -> Scene:
    r = _Reader(source)
    r.keys(data, "", _TOP_KEYS)
    units = r.string(r.require(data, "", "units"), "units")
    if units not in UNITS:
        raise r.fail("units", f"unknown unit {units!r} (expected one of: {', '.join(UNITS)})")

    room = _read_room(r, r.require(data, "", "room"))
    cameras = _read_cameras(r, r.require(data, "", "cameras"), room)

    static = []
    occ_list = data.get("static_occluders", [])
    if not isinstance(occ_list, list):
        raise r.fail("static_occluders", "must be an array of tables ([[static_occluders]])")
    for i, occ in enumerate(occ_list):
        key = f"static_occluders[{i}]"
        occ = r.table(occ, key)
        r.keys(occ, key, ("polygon", "height"))
        poly = r.polygon(r.require(occ, key, "polygon"), f"{key}.polygon")
        if not room.contains(poly).any() and not room.contains(poly.mean(axis=0)[None, :])[0]:
            raise r.fail(f"{key}.polygon", "lies entirely outside the room (check its units and the room's)")
        h = r.number(occ["height"], f"{key}.height", positive=True) if "height" in occ else None
        static.append(StaticOccluder(poly, h))

    target_data = r.table(r.require(data, "", "target"), "target")
    r.keys(target_data, "target", ("mean", "cov", "height", "height_sd", "positions"))
    target = r.gaussian({k: v for k, v in target_data.items() if k in ("mean", "cov")}, "target")
    positions = r.string(target_data.get("positions", "prior"), "target.positions", TARGET_POSITIONS)
    target_height, height_sd = (r.number(target_data[k], f"target.{k}", positive=True) if k in target_data else None
                                for k in ("height", "height_sd"))
    if not room.contains(np.asarray(target.mean, float)[None, :])[0]:
        raise r.fail("target.mean", f"{np.asarray(target.mean).tolist()} is outside the room: the target is in it")

    mo_data = r.table(data.get("moving_occluders", {"diameter": 0.0}), "moving_occluders")
    r.keys(mo_data, "moving_occluders", ("diameter", "priors"))
    priors_data = mo_data.get("priors", [])
    if not isinstance(priors_data, list):
        raise r.fail("moving_occluders.priors", "must be an array of tables ([[moving_occluders.priors]])")
    priors = tuple(r.gaussian(p, f"moving_occluders.priors[{i}]") for i, p in enumerate(priors_data))
    if priors and "diameter" not in mo_data:
        raise r.fail("moving_occluders.diameter", "missing")
    diameter = r.number(mo_data.get("diameter", 0.0), "moving_occluders.diameter", nonneg=True)
    if priors and diameter <= 0:
        raise r.fail("moving_occluders.diameter", f"must be > 0 when priors are given, got {diameter:g}")

    selection = _read_selection(r, data.get("selection", {}), len(cameras))
    people = read_people(r, data["people"], METRES_PER_UNIT[units]) if "people" in data else None
    return Scene(units, room, cameras, tuple(static), target, MovingOccluders(diameter, priors),
                 selection, source, target_height, people, target_height_sd=height_sd, target_positions=positions)


def _read_room(r: _Reader, data: Any) -> Room:
    data = r.table(data, "room")
    r.keys(data, "room", ("boundary", "name"))
    name = _key_name(r, data.get("name", "lab"), "room.name", "room name")
    b = r.require(data, "room", "boundary")
    if isinstance(b, Mapping):
        r.keys(b, "room.boundary", ("center", "radius"))
        center = r.array(r.require(b, "room.boundary", "center"), "room.boundary.center", (2,))
        radius = r.number(r.require(b, "room.boundary", "radius"), "room.boundary.radius", positive=True)
        return Room(circle_polygon(center, radius), (center, radius), name)
    return Room(r.polygon(b, "room.boundary"), None, name)


def _key_name(r: _Reader, value: Any, key: str, what: str) -> str:
    """Room names and camera ids name zenoh keys: the wire contract's rule decides what is valid."""
    name = r.string(value, key)
    try:
        return validate_name(name, what)
    except ProtocolError as exc:
        raise r.fail(key, str(exc)) from None


def _read_cameras(r: _Reader, data: Any, room: Room) -> tuple[Camera, ...]:
    if not isinstance(data, list) or not data:
        raise r.fail("cameras", "must be a non-empty array of tables ([[cameras]])")
    cams: list[Camera] = []
    seen: dict[str, int] = {}
    for i, c in enumerate(data):
        key = f"cameras[{i}]"
        c = r.table(c, key)
        r.keys(c, key, _CAMERA_KEYS)
        cid = _key_name(r, r.require(c, key, "id"), f"{key}.id", "camera id")
        if cid in seen:
            raise r.fail(f"{key}.id", f"duplicate camera id {cid!r} (also cameras[{seen[cid]}])")
        seen[cid] = i
        pos = r.array(r.require(c, key, "position"), f"{key}.position", (2,))
        if not room.contains(pos[None, :])[0]:
            raise r.fail(f"{key}.position", f"camera {cid!r} at {pos.tolist()} is outside the room")
        theta_deg = r.number(r.require(c, key, "theta_deg"), f"{key}.theta_deg")
        fov_deg = r.number(r.require(c, key, "fov_deg"), f"{key}.fov_deg")
        if not 0.0 < fov_deg < 180.0:
            raise r.fail(f"{key}.fov_deg", f"must be in (0, 180) degrees, got {fov_deg:g}")
        if fov_deg < MIN_FOV_DEG:
            raise r.fail(f"{key}.fov_deg", f"no camera sees less than {MIN_FOV_DEG:g} degrees, got {fov_deg:g}")
        sigma_o = r.number(r.require(c, key, "sigma_o"), f"{key}.sigma_o", nonneg=True)
        zeta = r.number(r.require(c, key, "zeta"), f"{key}.zeta", nonneg=True)
        if sigma_o == 0 and zeta == 0:
            raise r.fail(f"{key}.sigma_o", "sigma_o and zeta cannot both be 0 (a noiseless camera)")
        height = r.number(c["height"], f"{key}.height", positive=True) if "height" in c else None
        tilt = math.radians(r.number(c.get("tilt_deg", 0.0), f"{key}.tilt_deg"))
        if not -math.pi / 2 < tilt < math.pi / 2:
            raise r.fail(f"{key}.tilt_deg", "must be in (-90, 90) degrees")
        roll_deg = r.number(c.get("roll_deg", 0.0), f"{key}.roll_deg", minimum=-180.0, maximum=180.0)
        intr = _read_intrinsics(r, c["intrinsics"], f"{key}.intrinsics") if "intrinsics" in c else None
        home = _key_name(r, c["room"], f"{key}.room", "room name") if "room" in c else None
        cams.append(Camera(cid, pos, math.radians(theta_deg), math.radians(fov_deg), sigma_o, zeta,
                           height, tilt, intr, home, math.radians(roll_deg)))
    return tuple(cams)


def _read_intrinsics(r: _Reader, data: Any, key: str) -> Intrinsics:
    data = r.table(data, key)
    r.keys(data, key, _INTRINSICS_KEYS)
    w = r.integer(r.require(data, key, "width"), f"{key}.width", minimum=1)
    h = r.integer(r.require(data, key, "height"), f"{key}.height", minimum=1)
    vals = [r.number(r.require(data, key, n), f"{key}.{n}", positive=n in ("fx", "fy"))
            for n in ("fx", "fy", "cx", "cy")]
    dist = tuple(r.array(data.get("distortion", [0.0] * 5), f"{key}.distortion", (None,)).tolist())
    if len(dist) not in (4, 5, 8, 12, 14):
        raise r.fail(f"{key}.distortion", f"OpenCV takes 4, 5, 8, 12 or 14 coefficients, got {len(dist)}")
    fx, fy, cx, cy = vals
    for name, value, size in (("cx", cx, w), ("cy", cy, h)):
        if not 0.0 <= value <= size:
            raise r.fail(f"{key}.{name}", f"the principal point must lie in the image (0..{size}), got {value:g}")
    problem = _lens_problem(fx, fy, cx, cy, w, h, dist)
    if problem:
        raise r.fail(f"{key}.distortion", problem)
    return Intrinsics(w, h, *vals, distortion=dist)


def _lens_problem(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                  distortion: tuple[float, ...]) -> str | None:
    """Why these coefficients are no lens (the image folds over itself before its corners), or None.

    A real lens maps the undistorted radius to the distorted one monotonically across the image;
    coefficients that fold it (or flip its sign) give two scene directions for one pixel."""
    if not any(distortion):
        return None
    corner = max(math.hypot(max(cx, width - cx) / fx, max(cy, height - cy) / fy), 1e-6)
    t = np.linspace(0.0, 1.0, 256)
    for dx, dy in ((1.0, 0.0), (0.0, 1.0), (math.sqrt(0.5), math.sqrt(0.5))):
        x, y = distort(t * corner * dx, t * corner * dy, distortion)
        radius = np.hypot(x, y)
        if not np.all(np.isfinite(radius)) or np.any(np.diff(radius) <= 0):
            return ("no lens has these coefficients: the image would fold over itself before its corners "
                    "(recalibrate, or give fewer coefficients)")
    return None


def _read_selection(r: _Reader, data: Any, n_cameras: int) -> SelectionConfig:
    data = r.table(data, "selection")
    r.keys(data, "selection", ("k", "method", "occlusion_model", "quadrature_points"))
    k = None
    if "k" in data:
        k = r.integer(data["k"], "selection.k", minimum=1)
        if k > n_cameras:
            raise r.fail("selection.k", f"k = {k} is larger than the number of cameras ({n_cameras})")
    method = r.string(data.get("method", "greedy"), "selection.method", SELECTION_METHODS)
    model = r.string(data.get("occlusion_model", "exact"), "selection.occlusion_model", OCCLUSION_MODELS)
    q = None
    if "quadrature_points" in data:
        q = r.integer(data["quadrature_points"], "selection.quadrature_points", minimum=MIN_QUADRATURE_POINTS,
                      maximum=MAX_QUADRATURE_POINTS)
    return SelectionConfig(k, method, model, q)


def check_k(scene: Scene, k: int, flag: str = "-k") -> int:
    """Validate a subset size from the command line against the scene."""
    if k < 1:
        raise UserError(f"must be >= 1, got {k}", source=flag)
    if k > len(scene.cameras):
        raise UserError(f"k = {k} is larger than the number of cameras ({len(scene.cameras)}) in {scene.source}",
                        source=flag)
    return k


# ---------------------------------------------------------------------------- writing


def _fmt(x: float) -> str:
    return toml_float(x, _DIGITS)


def _vec(v: Iterable[float]) -> str:
    return "[" + ", ".join(_fmt(x) for x in v) + "]"


def _mat(m: np.ndarray) -> str:
    return "[" + ", ".join(_vec(row) for row in np.asarray(m)) + "]"


def intrinsics_to_table(i: Intrinsics) -> dict[str, Any]:
    """The `[cameras.intrinsics]` table of a camera, as plain Python values."""
    return {"width": int(i.width), "height": int(i.height), "fx": float(i.fx), "fy": float(i.fy),
            "cx": float(i.cx), "cy": float(i.cy), "distortion": [float(d) for d in i.distortion]}


def camera_to_table(cam: Camera) -> dict[str, Any]:
    """The TOML table of a camera, as plain Python values (degrees at the file boundary)."""
    t: dict[str, Any] = {
        "id": cam.id,
        "position": [float(x) for x in cam.position],
        "theta_deg": round(math.degrees(cam.theta), 10),
        "fov_deg": round(math.degrees(cam.fov), 10),
        "sigma_o": float(cam.sigma_o),
        "zeta": float(cam.zeta),
    }
    if cam.height is not None:
        t["height"] = float(cam.height)
    if cam.tilt:
        t["tilt_deg"] = round(math.degrees(cam.tilt), 10)
    if cam.roll:
        t["roll_deg"] = round(math.degrees(cam.roll), 10)
    if cam.home_room is not None:
        t["room"] = cam.home_room
    if cam.intrinsics is not None:
        t["intrinsics"] = intrinsics_to_table(cam.intrinsics)
    return t


def scene_to_toml(scene: Scene, header: str = "") -> str:
    """Serialise a scene; `parse_scene(scene_to_toml(s))` gives back the same scene."""
    out = [f"# {line}" for line in header.splitlines()]
    out.append(f'units = "{scene.units}"')
    out.append("")
    out.append("[room]")
    out.append(f'name = "{scene.room.name}"')
    if scene.room.circle is not None:
        c, rad = scene.room.circle
        out.append(f"boundary = {{ center = {_vec(c)}, radius = {_fmt(rad)} }}")
    else:
        out.append(f"boundary = {_mat(scene.room.boundary)}")
    for cam in scene.cameras:
        t = camera_to_table(cam)
        intr = t.pop("intrinsics", None)
        out += ["", "[[cameras]]"]
        for k, v in t.items():
            out.append(f"{k} = {_toml_value(v)}")
        if intr:
            out.append("[cameras.intrinsics]")
            for k, v in intr.items():
                out.append(f"{k} = {_toml_value(v)}")
    for occ in scene.static_occluders:
        out += ["", "[[static_occluders]]", f"polygon = {_mat(occ.polygon)}"]
        if occ.height is not None:
            out.append(f"height = {_fmt(occ.height)}")
    out += ["", "[target]", f"mean = {_vec(scene.target.mean)}", f"cov = {_mat(scene.target.cov)}"]
    out += [f"{k} = {_fmt(v)}" for k, v in (("height", scene.target_height), ("height_sd", scene.target_height_sd))
            if v is not None]
    if scene.target_positions != "prior":
        out.append(f'positions = "{scene.target_positions}"')
    out += ["", "[moving_occluders]", f"diameter = {_fmt(scene.moving_occluders.diameter)}"]
    for p in scene.moving_occluders.priors:
        out += ["", "[[moving_occluders.priors]]", f"mean = {_vec(p.mean)}", f"cov = {_mat(p.cov)}"]
    sel = scene.selection
    out += ["", "[selection]"]
    if sel.k is not None:
        out.append(f"k = {sel.k}")
    out.append(f'method = "{sel.method}"')
    out.append(f'occlusion_model = "{sel.occlusion_model}"')
    if sel.quadrature_points is not None:
        out.append(f"quadrature_points = {sel.quadrature_points}")
    out += people_lines(scene.people_given, _fmt)
    return "\n".join(out) + "\n"


def _toml_value(v: Any) -> str:
    return toml_value(v, _DIGITS)


def save_scene(scene: Scene, path: str | Path, header: str = "") -> None:
    atomic_write_text(path, scene_to_toml(scene, header))


def update_cameras(path: str | Path, updates: Mapping[str, Mapping[str, Any]]) -> Scene:
    """Update camera entries of a scene file in place, keeping the user's other keys and comments.

    `updates` maps camera id -> {key: value} with file-boundary values (degrees, lists; a nested
    "intrinsics" dict replaces that sub-table). The result is validated before it replaces the
    file, atomically; on any error the file is untouched.
    """
    import tomlkit  # 9 ms: only the calibration's in-place edit needs it, never a command that reads a scene

    path = Path(path)
    load_scene(path)  # the file must be valid before we touch it
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    by_id = {str(c["id"]): c for c in doc["cameras"]}
    for cid, fields in updates.items():
        if cid not in by_id:
            raise SceneError(f"no camera {cid!r} in the scene (has {', '.join(by_id)})", source=str(path),
                             field="cameras")
        table = by_id[cid]
        for key, value in fields.items():
            if key == "intrinsics":
                sub = tomlkit.table()
                for ik, iv in value.items():
                    sub[ik] = iv
                table[key] = sub
            else:
                table[key] = value
    text = tomlkit.dumps(doc)
    scene = parse_scene(text, str(path))
    atomic_write_text(path, text)
    return scene
