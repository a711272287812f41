"""The one pinhole camera model: OpenCV's lens, the floor pose, projection and back-projection.

Conventions (radians inside; pixels in the image; scene length units in the world):

- world: x, y on the floor, z up; camera (OpenCV): x right, y down, z forward along the optical axis.
- `rotation(theta, tilt, roll)` maps world directions to camera ones (x_cam = R (X - C)).
  theta: yaw of the optical axis on the floor, counter-clockwise from +x.
  tilt: pitch of the optical axis below the horizon (positive looks down).
  roll: about the optical axis, right-handed about camera +z (forward): positive roll turns the
  camera's x (right) axis toward its y (down) axis, i.e. the camera turns clockwise as seen from
  behind it and the scene appears turned counter-clockwise in the image (the world horizon rises
  to the right). `floor_pose_from_rotation` is its inverse.
- lens: OpenCV's model on normalized coordinates, 0, 4, 5, 8, 12 or 14 coefficients in OpenCV's
  order k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 τx τy; the tilted sensor (τx, τy) is applied after the
  radial/tangential/prism distortion, as `cv2.projectPoints` does.

The target's plane: `lateral_offset` turns a pixel (column, row when known) into the paper's
z_i = a_iᵀ(x − c_i) for a target whose centre is on a horizontal plane, with a_i = `floor_normal`;
docs/math.md, section 7a, derives it. `BeyondHorizonError` is a row whose ray never meets that plane.

Who uses it: the cluster head's linear localizers (`lateral_offset`, through
`clusterhead.core.localization.column_measurement`) and its metric (`floor_normal`, through
`clusterhead.core.geometry.CameraArray.a` and `camnet.scene.Camera.a`); the Bayes likelihood
(`clusterhead.core.bayes.CameraModel`: `rotation`, and `distort` after its own compiled
geometry pass, which is `project_floor`'s arithmetic); the synthetic recordings (`project`, `rays`
with the scene's tilt and roll); calibration (`column_tangent` in the pose and noise fits,
`floor_pose_from_rotation` and `rotation` in the caliscope/aniposelib interop).

Why numpy only: the camera PC's node imports neither numba nor OpenCV's projection helpers, and one
definition everybody can import is what keeps copies from drifting. `lens_terms` is plain
arithmetic, so `numba.njit(lens_terms)` gives the same bits (tested); the head's kernels do not
inline it (numba's cache checks only the caller's file) and apply the lens with `distort`. The
arithmetic order of `lens_terms`, `distort`, `undistort`, `rotation` and `column_tangent` is kept
fixed: the regression tables (docs/results.md, `make demo`) depend on their bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

LENS_LENGTHS = (0, 4, 5, 8, 12, 14)
"""Numbers of distortion coefficients OpenCV accepts."""

UNDISTORT_ITERATIONS = 20
"""Fixed-point iterations of `undistort` (what the head has always used)."""

__all__ = [
    "BeyondHorizonError",
    "LENS_LENGTHS",
    "UNDISTORT_ITERATIONS",
    "PinholeCamera",
    "distort",
    "floor_normal",
    "floor_pose_from_rotation",
    "inverse_tilt_matrix",
    "lens_coefficients",
    "lens_terms",
    "rotation",
    "tilt_matrix",
    "turn_from_shift",
    "turn_homography",
    "undistort",
]


class BeyondHorizonError(ValueError):
    """A pixel whose ray never meets the target's horizontal plane (a row at or above that plane's
    horizon in the image): no floor position can have been seen there."""


# ---------------------------------------------------------------------------- lens


def lens_coefficients(distortion) -> np.ndarray:
    """The distortion as OpenCV's 14 coefficients (zero-padded), float64, shape (14,).

    `None` or an empty sequence is no distortion. Raises ValueError for a length OpenCV does not
    take (anything but 0, 4, 5, 8, 12 or 14): a silently padded 6 or 13 is a misread file.
    """
    d = [] if distortion is None else [float(c) for c in np.ravel(np.asarray(distortion, float))]
    if len(d) not in LENS_LENGTHS:
        raise ValueError(f"OpenCV takes 0, 4, 5, 8, 12 or 14 distortion coefficients, got {len(d)}")
    return np.array(d + [0.0] * (14 - len(d)))


def lens_terms(x, y, d):
    """Radial factor and tangential + thin-prism offsets of OpenCV's model at undistorted (x, y).

    x, y: normalized coordinates (scalars or arrays); d: the coefficients of `lens_coefficients`
    (only d[0]..d[11] are read; the tilt is separate). Distorted = (x * radial + dx,
    y * radial + dy). Plain arithmetic in a fixed order, so `numba.njit(lens_terms)` compiles it
    and gives the same bits as this numpy call.
    """
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], \
        d[10], d[11]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
    return radial, dx, dy


def _tilt_parts(tau_x: float, tau_y: float) -> np.ndarray:
    """OpenCV's matRotXY = RotY(τy) · RotX(τx) of the tilted sensor."""
    ctx, stx = math.cos(tau_x), math.sin(tau_x)
    cty, sty = math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, ctx, stx], [0.0, -stx, ctx]])
    rot_y = np.array([[cty, 0.0, -sty], [0.0, 1.0, 0.0], [sty, 0.0, cty]])
    return rot_y @ rot_x


def tilt_matrix(tau_x: float, tau_y: float) -> np.ndarray:
    """OpenCV's computeTiltProjectionMatrix (τx, τy in radians): the homography (3, 3) from the
    distorted normalized plane to the tilted sensor's, applied as (x, y, 1) -> divide by the third."""
    r = _tilt_parts(tau_x, tau_y)
    proj_z = np.array([[r[2, 2], 0.0, -r[0, 2]], [0.0, r[2, 2], -r[1, 2]], [0.0, 0.0, 1.0]])
    return proj_z @ r


def inverse_tilt_matrix(tau_x: float, tau_y: float) -> np.ndarray:
    """The inverse of `tilt_matrix`, as OpenCV builds it (matRotXY^T · invMatProjZ) for undistorting."""
    r = _tilt_parts(tau_x, tau_y)
    inv = 1.0 / r[2, 2]
    inv_proj_z = np.array([[inv, 0.0, inv * r[0, 2]], [0.0, inv, inv * r[1, 2]], [0.0, 0.0, 1.0]])
    return r.T @ inv_proj_z


def _homography(m: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y, 1) through the 3x3 `m`, divided by the third component (1 where it is 0, as OpenCV)."""
    w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    with np.errstate(divide="ignore"):
        inv = np.where(w != 0, 1.0 / np.where(w != 0, w, 1.0), 1.0)
    return inv * (m[0, 0] * x + m[0, 1] * y + m[0, 2]), inv * (m[1, 0] * x + m[1, 1] * y + m[1, 2])


def distort(x, y, distortion) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's lens model forward: undistorted to distorted normalized coordinates.

    Any length of `LENS_LENGTHS`; the tilted sensor (τx, τy) after the distortion, as
    cv2.projectPoints. No distortion returns the inputs themselves.
    """
    d = lens_coefficients(distortion)
    if not d.any():
        return x, y
    xd, yd = np.asarray(x, float), np.asarray(y, float)
    if d[:12].any():
        radial, dx, dy = lens_terms(xd, yd, d)
        xd, yd = xd * radial + dx, yd * radial + dy
    if d[12] or d[13]:
        xd, yd = _homography(tilt_matrix(d[12], d[13]), xd, yd)
    return xd, yd


def undistort(x, y, distortion, iterations: int = UNDISTORT_ITERATIONS) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's lens model inverted: distorted to undistorted normalized coordinates.

    The tilt is removed first (exactly, a homography), then `iterations` fixed-point steps
    xu = (xd - dx(xu)) / radial(xu) starting at xu = xd (no early stop: the same bits every time).
    Converges where the lens is invertible and not too strong at that radius; raise `iterations`
    near the corners of a wide-angle lens. No distortion returns the inputs themselves.
    """
    d = lens_coefficients(distortion)
    if not d.any():
        return x, y
    xd, yd = np.asarray(x, float), np.asarray(y, float)
    if d[12] or d[13]:
        xd, yd = _homography(inverse_tilt_matrix(d[12], d[13]), xd, yd)
    if not d[:12].any():
        return xd, yd
    if xd.size == 1 and yd.size == 1:  # one pixel (a localizer's): Python floats, the same IEEE arithmetic, 10x faster
        shape = np.broadcast_shapes(xd.shape, yd.shape)
        coefficients = d.tolist()
        xs, ys = float(xd.reshape(-1)[0]), float(yd.reshape(-1)[0])
        xus, yus = xs, ys
        try:
            for _ in range(iterations):
                radial, dx, dy = lens_terms(xus, yus, coefficients)
                xus = (xs - dx) / radial
                yus = (ys - dy) / radial
            return np.full(shape, xus), np.full(shape, yus)
        except (ZeroDivisionError, OverflowError):  # diverged: numpy's inf and nan below
            xd, yd = np.broadcast_to(xd, shape), np.broadcast_to(yd, shape)
    xu, yu = xd.copy(), yd.copy()
    for _ in range(iterations):
        radial, dx, dy = lens_terms(xu, yu, d)
        xu = (xd - dx) / radial
        yu = (yd - dy) / radial
    return xu, yu


# ---------------------------------------------------------------------------- pose


def rotation(theta: float, tilt: float, roll: float = 0.0) -> np.ndarray:
    """World -> camera rotation (3, 3) of a camera with yaw `theta`, downward pitch `tilt` and
    `roll` about its optical axis (radians; roll sign: see the module docstring).

    Rows are the camera's x (right), y (down) and z (forward) axes in the world. For roll = 0 the
    arithmetic is that of the synthetic renderer (y = z × x), bit for bit.
    """
    x0, x1, x2 = math.sin(theta), -math.cos(theta), 0.0
    z0, z1, z2 = math.cos(tilt) * math.cos(theta), math.cos(tilt) * math.sin(theta), -math.sin(tilt)
    # y = z × x written out (np.cross's own products and order, so the same bits; 15x faster on 3-vectors)
    x = np.array([x0, x1, x2])
    y = np.array([z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0])
    if roll:
        cr, sr = math.cos(roll), math.sin(roll)
        x, y = cr * x + sr * y, cr * y - sr * x
    return np.array([x, y, [z0, z1, z2]])


def floor_normal(theta: float, tilt: float, roll: float = 0.0) -> np.ndarray:
    """a_i (2,) of a camera with this pose (radians): `PinholeCamera.floor_normal`. Without roll
    it is [-sin θ, cos θ] whatever the tilt (the camera's x axis stays level)."""
    if roll == 0.0:
        return np.array([-math.sin(theta), math.cos(theta)])
    r0 = rotation(theta, tilt, roll)[0]
    return -r0[:2] / math.hypot(r0[0], r0[1])


def floor_pose_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """(theta, tilt, roll) in radians of a world -> camera rotation (world z up): `rotation`'s inverse.

    Another world's R is rotated into the floor frame first (R @ [e1 e2 n]), as
    `calibration.interop.floor_pose` does. A camera looking straight
    up or down has no defined roll: 0 is returned (and theta is then that of rounding).
    """
    r = np.asarray(r, float)
    up = np.array([0.0, 0.0, 1.0])
    z = r.T @ up  # the optical axis in the world
    x = r.T @ np.array([1.0, 0.0, 0.0])
    theta = math.atan2(z @ np.array([0.0, 1.0, 0.0]), z @ np.array([1.0, 0.0, 0.0]))
    tilt = math.asin(float(np.clip(-(z @ up), -1.0, 1.0)))
    horiz = np.cross(z, up)  # the level direction to the camera's right
    roll = 0.0
    if np.linalg.norm(horiz) > 1e-9:
        horiz /= np.linalg.norm(horiz)
        roll = math.atan2(float(np.cross(horiz, x) @ z), float(horiz @ x))
    return theta, tilt, roll


def turn_homography(matrix, pose: tuple[float, float, float], d_theta: float, d_tilt: float) -> np.ndarray:
    """The pixel homography (3, 3) from the image of a camera at floor `pose` (theta, tilt, roll,
    radians) with camera matrix `matrix` (3, 3) to its image once turned by `d_theta` (yaw, as
    theta: positive turns left) and tilted by `d_tilt` (positive looks further down), radians.

    A pure rotation about the optical centre moves every pixel by K R' Rᵀ K⁻¹ whatever its depth,
    so the view a bumped camera now has is its reference warped by this (the lens is left out:
    a turn of a few degrees moves a pixel across a few percent of the image)."""
    theta, tilt, roll = pose
    k = np.asarray(matrix, float)
    relative = rotation(theta + d_theta, tilt + d_tilt, roll) @ rotation(theta, tilt, roll).T
    return k @ relative @ np.linalg.inv(k)


def turn_from_shift(dx: float, dy: float, fx: float, fy: float, tilt: float) -> tuple[float, float]:
    """(d_theta, d_tilt), radians, of the turn that moves the image content near the principal
    point by (dx, dy) pixels (dx positive to the right, dy down) for a camera tilted by `tilt`:
    turning left moves the scene right (by fx tan(d_theta) cos(tilt) at the centre), looking
    further down moves it up. First order in the turn: `turn_homography` is the exact model,
    this is the step that refines it."""
    return math.atan(dx / fx) / math.cos(tilt), -math.atan(dy / fy)


# ---------------------------------------------------------------------------- the camera


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """One camera's full projection model: intrinsics (pixels), OpenCV lens, pose (world units).

    `floor_pose` keeps (theta, tilt, roll) when the camera was built from them, so the floor-plane
    formulas (`column_tangent`) use the very angles the head has always used, not ones recovered
    from the matrix (which may differ in the last bit).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...]
    centre: np.ndarray  # (3,) world position of the optical centre
    rotation: np.ndarray  # (3, 3) world -> camera (rows: camera x right, y down, z forward)
    floor_pose: tuple[float, float, float] | None = None  # (theta, tilt, roll) radians, if known

    def __post_init__(self):
        object.__setattr__(self, "distortion", tuple(float(c) for c in self.distortion))
        object.__setattr__(self, "_lens", lens_coefficients(self.distortion))  # validates the length
        centre = np.asarray(self.centre, float)
        rot = np.asarray(self.rotation, float)
        if centre.shape != (3,) or rot.shape != (3, 3):
            raise ValueError(f"centre must be (3,) and rotation (3, 3), got {centre.shape} and {rot.shape}")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "rotation", rot)

    @staticmethod
    def from_floor(position_xy, height: float, theta: float, tilt: float, intrinsics: Any,
                   roll: float = 0.0) -> PinholeCamera:
        """A camera at floor position `position_xy` and `height` above the floor (scene units),
        pose in radians; `intrinsics`: anything with fx, fy, cx, cy (pixels) and distortion."""
        centre = np.array([position_xy[0], position_xy[1], height], float)
        return PinholeCamera(float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy),
                             tuple(intrinsics.distortion or ()), centre, rotation(theta, tilt, roll),
                             (float(theta), float(tilt), float(roll)))

    @staticmethod
    def from_world(rotation_matrix: np.ndarray, translation: np.ndarray, intrinsics: Any) -> PinholeCamera:
        """A camera from another tool's world-to-camera pose x_cam = R X + t (centre C = -R^T t)."""
        r = np.asarray(rotation_matrix, float)
        return PinholeCamera(float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy),
                             tuple(intrinsics.distortion or ()), -r.T @ np.asarray(translation, float), r)

    @property
    def matrix(self) -> np.ndarray:
        """The camera matrix K (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def translation(self) -> np.ndarray:
        """t of x_cam = R X + t (OpenCV's tvec), world units."""
        return -self.rotation @ self.centre

    def pose(self) -> tuple[float, float, float]:
        """(theta, tilt, roll), radians: the ones given, else recovered from the rotation."""
        return self.floor_pose if self.floor_pose is not None else floor_pose_from_rotation(self.rotation)

    def project(self, points_3d) -> tuple[np.ndarray, np.ndarray]:
        """Distorted pixel positions (N, 2) of world points (N, 3), and their depth (N,) along the
        optical axis (scene units). A point behind the camera (depth <= 0) gets a meaningless
        position, as with cv2.projectPoints: check the depth."""
        rel = np.asarray(points_3d, float).reshape(-1, 3) - self.centre
        r = self.rotation
        depth = rel @ r[2]
        with np.errstate(divide="ignore"):
            inv = np.where(depth != 0, 1.0 / np.where(depth != 0, depth, 1.0), 1.0)
        xd, yd = distort((rel @ r[0]) * inv, (rel @ r[1]) * inv, self.distortion)
        return np.column_stack([self.fx * xd + self.cx, self.fy * yd + self.cy]), depth

    def rays(self, uv, iterations: int = UNDISTORT_ITERATIONS) -> np.ndarray:
        """Unit world directions (N, 3) of the rays through distorted pixel positions uv (N, 2)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        xu, yu = undistort((uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy, self.distortion,
                           iterations)
        d = np.column_stack([xu, yu, np.ones(len(uv))]) @ self.rotation
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def floor_point(self, uv, height=0.0, iterations: int = UNDISTORT_ITERATIONS) -> np.ndarray:
        """World points (N, 3) where the rays through pixels uv (N, 2) meet the plane z = `height`
        (scene units; a scalar or one per pixel); NaN rows where the ray is parallel to the plane
        or points away from it."""
        d = self.rays(uv, iterations)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (np.asarray(height, float) - self.centre[2]) / d[:, 2]
        ok = np.isfinite(t) & (t > 0)
        out = np.full(d.shape, np.nan)
        out[ok] = self.centre + t[ok, None] * d[ok]
        return out

    def project_floor(self, points_xy, target_height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Image column u (pixels) and depth (scene units, along the optical axis) of floor points
        (G, 2) with the target at `target_height` above the floor (None: at the camera's height).

        The Bayes grid's projection, in the head's arithmetic order: a point behind the camera
        gets depth <= 0 and a meaningless column (its depth is clamped at 1e-9 for the division).
        """
        pts = np.atleast_2d(np.asarray(points_xy, float))
        cam_h = float(self.centre[2])
        dz = (cam_h if target_height is None else float(target_height)) - cam_h
        rot = self.rotation
        dx, dy = pts[:, 0] - self.centre[0], pts[:, 1] - self.centre[1]
        depth = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
        inv = 1.0 / np.where(depth > 1e-9, depth, 1e-9)
        xn = (rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz) * inv
        if self._lens.any():
            yn = (rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz) * inv
            xn, _ = distort(xn, yn, self.distortion)
        return self.fx * xn + self.cx, depth

    def column_tangent(self, column, row=None) -> np.ndarray:
        """tan of the horizontal (floor-plane) angle between the optical axis and the ray through
        image `column` (pixels), positive to the LEFT (the paper's a_i direction); `row` (pixels)
        defaults to the centre row cy.

        Distortion removed, then for a level camera (roll 0) a ray (x, y, 1) pitched down by the
        tilt points x / (cos tilt - y sin tilt) to the right of the axis on the floor: the head's
        formula, bit for bit. A rolled camera takes the ray through its full rotation.
        """
        x = (np.asarray(column, float) - self.cx) / self.fx
        y = np.full_like(x, 0.0) if row is None else (np.asarray(row, float) - self.cy) / self.fy
        x, y = np.broadcast_arrays(x, y)
        xu, yu = undistort(x, y, self.distortion)
        theta, tilt, roll = self.pose()
        if roll == 0.0:
            return -xu / (np.cos(tilt) - yu * np.sin(tilt))
        r = self.rotation
        w = xu[..., None] * r[0] + yu[..., None] * r[1] + r[2]  # world direction of the ray
        forward = w[..., 0] * math.cos(theta) + w[..., 1] * math.sin(theta)
        left = -w[..., 0] * math.sin(theta) + w[..., 1] * math.cos(theta)
        return left / forward

    # ------------------------------------------------------------------ the target's plane

    def floor_normal(self) -> np.ndarray:
        """The paper's a_i (2,): the unit floor direction of the image's leftward axis (minus the
        camera's x axis, its vertical part dropped). A camera without roll: [-sin θ, cos θ].

        The column's plane through the lens, (x_cam − x_u z_cam) = 0, cuts the target's plane in
        a line whose floor normal is that of x_cam alone once the depth term is moved to the
        measurement's side (docs/math.md, "One camera geometry"): so a_i is one vector per
        camera, whatever the prior, the column or the row.
        """
        if self.floor_pose is not None:
            return floor_normal(*self.floor_pose)
        r0 = self.rotation[0]
        return -r0[:2] / math.hypot(r0[0], r0[1])

    def rows_at(self, points_xy, target_height: float | None = None) -> np.ndarray:
        """Distorted image rows (pixels) at which the camera sees floor points (N, 2) with the target
        at `target_height` (None: at the camera's height). A point at or behind the camera's
        image plane has no row: the centre row cy is returned for it (it cannot have been seen)."""
        pts = np.atleast_2d(np.asarray(points_xy, float))
        h = float(self.centre[2]) if target_height is None else float(target_height)
        uv, depth = self.project(np.column_stack([pts, np.full(len(pts), h)]))
        return np.where(depth > 1e-9, uv[:, 1], self.cy)

    def lateral_offset(self, column, row, at_xy, target_height: float | None = None,
                       min_depth: float = 1e-6, image_rows: tuple[float, float] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The paper's z_i = a_iᵀ(x − c_i) (scene units) of pixels (column, row), linearized at the
        floor points `at_xy` (N, 2), and its slope dz/d(at_xy) (N, 2).

        The target is on the plane `target_height` above the floor (None: at the camera's height).
        `row` (pixels; scalar, (N,) or None, NaN entries too): None is the row at which the camera
        sees `at_xy` on that plane (`rows_at`), clamped to `image_rows` (first, last; pixels) when
        given: the target was seen in the image, and far outside it a lens model folds. With x_u
        the pixel's undistorted normalized x, r0 and r2 the camera's x and z axes and
        D(x) = r2ᵀ(X − C) the optical depth of the point X of the plane above x, the column's plane
        gives exactly r0ᵀ(X − C) = x_u D(x); so
        a_iᵀ(x − c_i) = (r0_z Δh − x_u D(x)) / |r0_xy| with Δh the target's height above the lens,
        and D is frozen at `at_xy` (clamped at `min_depth`). A level camera with the target at its
        height and no roll: z = tan(bearing) · (the axis depth of at_xy), the paper's.
        Raises BeyondHorizonError for a pixel whose ray never meets the plane.
        """
        at = np.atleast_2d(np.asarray(at_xy, float))
        if len(at) == 1 and row is not None:
            fast = self._lateral_offset_one(column, row, at, target_height, min_depth)
            if fast is not None:
                return fast
        col = np.broadcast_to(np.asarray(column, float), (len(at),))
        v = np.full(len(at), np.nan) if row is None else np.broadcast_to(np.asarray(row, float), (len(at),)).copy()
        unknown = np.isnan(v)
        if unknown.any():
            derived = self.rows_at(at[unknown], target_height)
            v[unknown] = derived if image_rows is None else np.clip(derived, *image_rows)
        x = (col - self.cx) / self.fx
        y = (v - self.cy) / self.fy
        xu, yu = undistort(x, y, self.distortion)
        xu, yu = np.asarray(xu, float), np.asarray(yu, float)
        theta, tilt, roll = self.pose()
        dh = 0.0 if target_height is None else float(target_height) - float(self.centre[2])
        r = self.rotation
        if dh != 0.0:
            up = xu * r[0, 2] + yu * r[1, 2] + r[2, 2]  # the ray's vertical component
            away = ~(up * dh > 0) & np.isfinite(col)
            if away.any():
                j = int(np.flatnonzero(away)[0])
                raise BeyondHorizonError(
                    f"pixel (column {col[j]:.6g}, row {v[j]:.6g}) looks {'above' if dh < 0 else 'below'} the horizon "
                    f"of the target's plane {abs(dh):.6g} {'below' if dh < 0 else 'above'} the lens: its ray never "
                    "meets it (a wrong row, tilt or target height)")
        axis = np.array([math.cos(theta), math.sin(theta)])
        rel = at - self.centre[:2]
        forward = np.array([float(axis @ rel_j) for rel_j in rel])  # the floor depth, as the head always had it
        depth = np.maximum(forward * math.cos(tilt) - math.sin(tilt) * dh, min_depth)
        if roll == 0.0:
            z = -xu * depth
            slope = -xu[:, None] * (math.cos(tilt) * axis)[None, :]
        else:
            scale = math.hypot(r[0, 0], r[0, 1])
            z = (r[0, 2] * dh - xu * depth) / scale
            slope = -xu[:, None] * (r[2, :2] / scale)[None, :]
        return z, slope

    def _lateral_offset_one(self, column, row, at: np.ndarray, target_height: float | None,
                            min_depth: float) -> tuple[np.ndarray, np.ndarray] | None:
        """`lateral_offset` of one pixel with its row known at one point (1, 2), in Python floats:
        the same IEEE operations in the same order (so the same bits), without numpy's per-call
        cost (a localizer asks once per answer per step). None: not that case (a NaN row, a tilted
        sensor, a lens that diverges), the general path then answers."""
        c, v = np.asarray(column, float), np.asarray(row, float)
        if c.size != 1 or v.size != 1:
            return None
        col, rw = float(c.reshape(-1)[0]), float(v.reshape(-1)[0])
        if math.isnan(rw):
            return None
        k = self._constants()
        x = (col - self.cx) / self.fx
        y = (rw - self.cy) / self.fy
        if k.lens is not None:
            if k.sensor_tilt:
                return None
            xu, yu = x, y
            try:
                for _ in range(UNDISTORT_ITERATIONS):
                    radial, dx, dy = lens_terms(xu, yu, k.lens)
                    xu = (x - dx) / radial
                    yu = (y - dy) / radial
            except (ZeroDivisionError, OverflowError):
                return None
        else:
            xu, yu = x, y
        dh = 0.0 if target_height is None else float(target_height) - k.height
        if dh != 0.0:
            up = xu * k.r02 + yu * k.r12 + k.r22
            if not (up * dh > 0) and math.isfinite(col):
                return None  # the general path raises BeyondHorizonError with its message
        forward = float(k.axis @ (at[0] - self.centre[:2]))  # numpy's dot, as the general path
        depth = forward * k.cos_tilt - k.sin_tilt * dh
        depth = depth if not depth < min_depth else min_depth
        if k.scale is None:
            z = -xu * depth
            s0, s1 = -xu * k.slope0, -xu * k.slope1
        else:
            z = (k.r02 * dh - xu * depth) / k.scale
            s0, s1 = -xu * k.slope0, -xu * k.slope1
        return np.array([z]), np.array([[s0, s1]])

    def _constants(self) -> "_Constants":
        k = self.__dict__.get("_k")
        if k is None:
            k = _Constants.of(self)
            object.__setattr__(self, "_k", k)
        return k


@dataclass(frozen=True)
class _Constants:
    """Per-camera numbers `lateral_offset` asks for on every call, computed as it computes them."""

    lens: list | None  # the 14 coefficients as Python floats; None: no lens
    sensor_tilt: bool
    height: float
    r02: float
    r12: float
    r22: float
    axis: np.ndarray
    cos_tilt: float
    sin_tilt: float
    scale: float | None  # |r0_xy| of a rolled camera; None without roll
    slope0: float
    slope1: float

    @staticmethod
    def of(cam: PinholeCamera) -> "_Constants":
        d = cam._lens
        theta, tilt, roll = cam.pose()
        r = cam.rotation
        axis = np.array([math.cos(theta), math.sin(theta)])
        if roll == 0.0:
            scale = None
            slope = math.cos(tilt) * axis
        else:
            scale = math.hypot(r[0, 0], r[0, 1])
            slope = r[2, :2] / scale
        return _Constants(d.tolist() if d.any() else None, bool(d[12] or d[13]), float(cam.centre[2]),
                          float(r[0, 2]), float(r[1, 2]), float(r[2, 2]), axis, math.cos(tilt), math.sin(tilt),
                          scale, float(slope[0]), float(slope[1]))
