"""One tick's localization from the answers of the asked cameras, with any of the three localizers.

- `linear`: the paper's best linear estimator under the occlusion-aware model (eq. 1): a camera
  that did not see the target reports a_iᵀμ; gain and error covariance come from the tick's
  metric tables, so the covariance is the predicted MSE matrix.
- `visibility`: the linear estimator over the cameras that actually saw the target.
- `bayes`: the grid posterior of clusterhead.core.bayes with the full pinhole model and negative
  information, its visibility probabilities from the room model and the occluder priors.

Columns become the paper's z_i (length units) with clusterhead.core.localization.measurement_from_column,
and one tick is localized with clusterhead.core.localization's estimators; `linear_batch` /
`visibility_batch` are the same estimators vectorized over many draws of one subset (the replay
evaluates thousands per placement).
Pure functions; the service and the replay call them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numba
import numpy as np

from camnet.camera import BeyondHorizonError, PinholeCamera
from clusterhead.core import localization
from clusterhead.core.bayes import BayesConfig, CameraModel, FirstPass, Observation, bayes_estimate, prepare_first_pass
from clusterhead.core.geometry import RoomModel
from clusterhead.core.metric import Metric, solve_psd
from clusterhead.core.occlusion import OccluderTables, stadium_probability
from camnet.scene import Camera, GaussianPrior

LOCALIZERS = ("linear", "visibility", "bayes")


@dataclass(frozen=True)
class Answer:
    """A camera's answer at one tick: its centre column (pixels) or None (not seen / no reply), and
    the centre's image row (pixels) when the node measured it (None: unknown; the localizers then
    take the row at which the camera sees the linearization point at the target's height)."""

    camera: int  # index into the room's cameras
    column: float | None
    image_width: int | None = None
    image_height: int | None = None
    row: float | None = None  # px, image row of the target's centre; None: unknown


@dataclass(frozen=True)
class Fix:
    mean: np.ndarray
    cov: np.ndarray
    seen: tuple[int, ...]  # camera indices whose column was used
    localizer: str
    notes: tuple[str, ...] = ()  # what the head should tell a person (a node's row it could not use)

    @property
    def informative(self) -> bool:
        return bool(self.seen)


def camera_models(room: RoomModel, widths: Mapping[int, tuple[int, int]] | None = None,
                  only: Sequence[int] | None = None) -> dict[int, CameraModel]:
    widths = widths or {}
    out = {}
    for i in (range(len(room.scene.cameras)) if only is None else only):
        w, h = widths.get(i, (None, None))
        out[i] = CameraModel.from_camera(room.scene.cameras[i], w, h)
    return out


def scaled_column(camera: Camera, column: float, image_width: int) -> float:
    """A column from an image `image_width` wide, in the pixels of the camera's calibrated
    intrinsics (a node may stream at another resolution than it was calibrated at). Pixel
    centres sit at integers, so the scaling is about the image's left edge at -0.5."""
    intr = camera.intrinsics
    if intr is None or not image_width or image_width == intr.width:
        return float(column)
    return (float(column) + 0.5) * intr.width / image_width - 0.5


def with_intrinsics(camera: Camera, model: CameraModel) -> Camera:
    """The camera with the intrinsics the bearing model uses (derived from its FOV when absent)."""
    return camera if camera.intrinsics is not None else replace(camera, intrinsics=model.intrinsics)


def column_z(camera: Camera, model: CameraModel, prior: GaussianPrior, column: float | np.ndarray) -> np.ndarray:
    """The paper's z_i = a_iᵀ(x − c_i) (length units) of one camera's column(s) (pixels, NaN stays
    NaN) read as the paper reads them: at the centre row, linearized once at the floor depth of the
    prior mean along the optical axis (the replay's regression anchor; `answer_lines` is the one
    camera geometry the localizers use)."""
    cam = with_intrinsics(camera, model)
    depth = max(localization.axis_depth(cam, prior.mean), 1e-6)
    return localization.measurement_from_column(cam, column, depth)


def answer_lines(room: RoomModel, answers: Sequence[Answer], models: Mapping[int, CameraModel], at: np.ndarray,
                 target_height: float | None, strict: bool = True,
                 pinholes: Mapping[int, PinholeCamera] | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The answers' z_i (NaN where not seen) linearized at the floor point `at`, and their slopes
    dz_i/d(at) (zero where not seen): `localization.column_measurement` with each answer's row
    (None: the row at which its camera sees `at` at the target's height). `strict`: None when `at`
    is at or behind the image plane of a camera that saw, or the row it implies looks past the
    horizon (no linearization there); otherwise the depth is clamped and such a row is the centre
    row, as the paper's reading at the prior mean always had it. `pinholes`: `answer_pinholes`."""
    pinholes = pinholes if pinholes is not None else answer_pinholes(room, answers, models)
    z = np.full(len(answers), np.nan)
    slope = np.zeros((len(answers), 2))
    for j, ans in enumerate(answers):
        if ans.column is None:
            continue
        cam = with_intrinsics(room.scene.cameras[ans.camera], models[ans.camera])
        dh = 0.0 if target_height is None or cam.height is None else target_height - cam.height
        if strict and np.cos(cam.tilt) * localization.axis_depth(cam, at) - np.sin(cam.tilt) * dh <= 0.0:
            return None
        model = pinholes[ans.camera]
        try:
            zj, sj = localization.column_measurement(cam, ans.column, at, target_height, ans.row, model=model)
        except BeyondHorizonError:
            if ans.row is not None:
                raise  # the node's row: a wrong row, tilt or target height
            if strict:
                return None  # no line at this point: the row it implies looks past the horizon
            zj, sj = localization.column_measurement(cam, ans.column, at, target_height, cam.intrinsics.cy,
                                                     model=model)
        z[j], slope[j] = zj[0], sj[0]
    return z, slope


def answer_pinholes(room: RoomModel, answers: Sequence[Answer],
                    models: Mapping[int, CameraModel]) -> dict[int, PinholeCamera]:
    """The one camera model of each camera that saw (built once per tick, asked at every step)."""
    return {a.camera: _pinhole_of(room.scene.cameras[a.camera], models[a.camera]) for a in answers
            if a.column is not None}


def _pinhole_of(camera: Camera, model: CameraModel) -> PinholeCamera:
    """`localization.pinhole` of the camera with the model's intrinsics, made once per model (kept
    on it beside the scene camera it was made of: a frame's models serve hundreds of localizations)."""
    kept = model.__dict__.get("_pinhole")
    if kept is not None and kept[0] is camera:
        return kept[1]
    pin = localization.pinhole(with_intrinsics(camera, model))
    object.__setattr__(model, "_pinhole", (camera, pin))
    return pin


def _lines_are_affine(answers: Sequence[Answer], pinholes: Mapping[int, PinholeCamera]) -> bool:
    """Whether every seen answer's line is exactly affine in the linearization point: its row
    reported, or a camera without lens distortion (its x_u does not depend on the row)."""
    return all(a.row is not None or not any(pinholes[a.camera].distortion) for a in answers if a.column is not None)


def measurements_z(room: RoomModel, prior: GaussianPrior, answers: Sequence[Answer],
                   models: Mapping[int, CameraModel], target_height: float | None = None) -> np.ndarray:
    """The seen answers' z_i linearized once at the prior mean (`answer_lines`), NaN for the others."""
    return answer_lines(room, answers, models, np.asarray(prior.mean, float), target_height, strict=False)[0]


def static_visibility_fn(room: RoomModel, cams: Sequence[int]):
    """points -> (len(cams), G): I_i(x), the FOV and the static occluders (sharp, cheap)."""
    cams = np.asarray(cams, int)

    def vis(points: np.ndarray) -> np.ndarray:
        if len(cams) == 0:
            return np.zeros((0, len(points)))
        return room.static_visibility(points, cams).astype(float)

    return vis


def unoccluded_fn(room: RoomModel, occluders: OccluderTables, cams: Sequence[int], model: str = "exact"):
    """points -> (len(cams), G): Π_s (1 − q_i^s(x)), no moving occluder blocks (smooth, costly)."""
    cams = np.asarray(cams, int)

    def vis(points: np.ndarray) -> np.ndarray:
        if len(cams) == 0 or occluders.m == 0:
            return np.ones((len(cams), len(points)))
        pos = room.cameras.position[cams]
        q = stadium_probability(pos[:, None, :], points[None, :, :], occluders, model)  # (n, G, M)
        return np.exp(np.log(np.maximum(1.0 - q, 1e-12)).sum(-1))

    return vis


def inside_polygon_fn(scene):
    """points -> (G,) bool: inside the room (`camnet.polygons.point_in_polygon`'s even-odd rule, the same
    comparisons and the same arithmetic per edge, compiled: the Bayes grids ask it per subset)."""
    boundary = np.asarray(scene.room.boundary, float)
    x0, y0 = np.ascontiguousarray(boundary[:, 0]), np.ascontiguousarray(boundary[:, 1])
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    return lambda points: _inside_even_odd(np.ascontiguousarray(points, float), x0, y0, x1, y1)


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _inside_even_odd(points, x0, y0, x1, y1):
    out = np.empty(points.shape[0], np.bool_)
    for g in range(points.shape[0]):
        px, py = points[g, 0], points[g, 1]
        count = 0
        for e in range(x0.shape[0]):
            if (y0[e] > py) != (y1[e] > py):
                xint = x0[e] + (py - y0[e]) * (x1[e] - x0[e]) / (y1[e] - y0[e])
                if px < xint:
                    count += 1
        out[g] = count % 2 == 1
    return out


def prepare_bayes(room: RoomModel, metric: Metric, cams: Sequence[int], models: Mapping[int, CameraModel],
                  prior: GaussianPrior, bayes_config: BayesConfig | None = None,
                  target_height: float | None = None) -> FirstPass:
    """The Bayes localizer's first pass for cameras `cams` (room indices, in the order they will
    answer), before their answers are in: `localize(..., first_pass=)` then only adds the answers."""
    return prepare_first_pass(prior, [models[i] for i in cams], static_visibility_fn(room, cams), bayes_config,
                              inside_polygon_fn(room.scene), target_height,
                              unoccluded_fn(room, metric.occluders, cams, metric.config.occlusion_model))


def localize(localizer: str, room: RoomModel, metric: Metric, answers: Sequence[Answer],
             models: Mapping[int, CameraModel], bayes_config: BayesConfig | None = None,
             target_height: float | None = None, prior: GaussianPrior | None = None,
             first_pass: FirstPass | None = None, relinearize: bool = True) -> Fix:
    """Estimate the target position from the answers (scene units), under the metric's priors.

    `prior` overrides the metric's target prior for the `visibility` and `bayes` localizers (a
    selection reused from an earlier tick); `linear` needs the metric built on the tick's prior.
    `first_pass`: from `prepare_bayes` with the same cameras, models and prior (bayes only).
    `target_height`: of the target's centre above the floor (None: the scene's
    `target_centre_height`). The linear localizers linearize each column at their own estimate
    (`localization.relinearized`; `relinearize=False`: once, at the prior mean, as the paper).
    Raises `camnet.camera.BeyondHorizonError` for an answer whose row's ray never meets the
    target's plane.
    """
    if prior is None:
        prior = metric.target
    elif localizer == "linear" and prior is not metric.target:
        raise ValueError("the linear estimator needs the metric of the tick's own prior")
    if target_height is None:
        target_height = room.scene.target_centre_height
    idx = [a.camera for a in answers]
    seen_mask = np.array([a.column is not None for a in answers], bool)
    if localizer in ("linear", "visibility"):
        if localizer == "linear":
            estimate = localization.linear_estimator(metric, idx, seen_mask)
        else:
            cams = room.cameras
            a, noise = cams.a[idx], cams.noise_variance(prior.mean)[idx]
            estimate = localization.visibility_aware_estimator(cams.position[idx], a, noise, prior, seen_mask,
                                                               indices=idx)
        mu = np.asarray(prior.mean, float)
        if relinearize and seen_mask.any():
            pins = answer_pinholes(room, answers, models)
            est = localization.relinearized(
                estimate, lambda at: answer_lines(room, answers, models, at, target_height, pinholes=pins), mu,
                first=answer_lines(room, answers, models, mu, target_height, strict=False, pinholes=pins),
                affine=_lines_are_affine(answers, pins))
        else:
            est = estimate(measurements_z(room, prior, answers, models, target_height))
        return Fix(est.mean, est.cov, est.cameras_used, localizer)
    if localizer == "bayes":
        obs = [Observation(models[a.camera], a.column, a.row) for a in answers]
        res = bayes_estimate(prior, obs, static_visibility_fn(room, idx), bayes_config,
                             inside_room=inside_polygon_fn(room.scene), target_height=target_height,
                             smooth_visibility=unoccluded_fn(room, metric.occluders, idx,
                                                             metric.config.occlusion_model), first_pass=first_pass,
                             height_sd=room.scene.target_height_sd)
        used = tuple(i for j, (i, s) in enumerate(zip(idx, seen_mask)) if s and j not in res.rejected)
        return Fix(res.mean, res.cov, used, "bayes")
    raise ValueError(f"unknown localizer {localizer!r} (expected one of {', '.join(LOCALIZERS)})")


def linear_batch(metric: Metric, cams: Sequence[int], z: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's best linear estimate for many draws of one subset: z, seen (T, |S|).

    x̂ = μ + Σ_xz Σ_z⁻¹ (z − E z), with z_i = a_iᵀ(μ − c_i) for a camera that did not see (eq. 1) and
    E z_i = a_iᵀ(μ − c_i) + ρ_i; z in localization.measurement_from_column's convention.
    The error covariance is the metric's (the same for every draw): returns means (T, 2), covs (T, 2, 2).
    """
    mu = np.asarray(metric.target.mean, float)
    idx = np.asarray(list(cams), int)
    t = len(z)
    if len(idx) == 0:
        return np.tile(mu, (t, 1)), np.tile(metric.sigma_x, (t, 1, 1))
    cams_ = metric.room.cameras
    a = cams_.a[idx]
    b = metric.cross_covariance(idx)  # (S, 2)
    gain = solve_psd(metric.z_covariance(idx), b).T  # (2, S) = Σ_xz Σ_z⁻¹
    amu = ((mu - cams_.position[idx]) * a).sum(1)
    zz = np.where(seen, np.nan_to_num(z), amu[None, :])
    innov = zz - (amu + metric.z_mean_offset(idx))[None, :]
    mean = mu[None, :] + innov @ gain.T
    cov = metric.sigma_x - gain @ b
    return mean, np.broadcast_to(0.5 * (cov + cov.T), (t, 2, 2)).copy()


def visibility_batch(room: RoomModel, prior: GaussianPrior, cams: Sequence[int], z: np.ndarray,
                     seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linear (Gaussian) estimate from the cameras that saw, per draw: information form."""
    mu = np.asarray(prior.mean, float)
    idx = np.asarray(list(cams), int)
    t = len(z)
    info0 = np.linalg.inv(prior.cov)
    if len(idx) == 0:
        return np.tile(mu, (t, 1)), np.tile(np.asarray(prior.cov, float), (t, 1, 1))
    a = room.cameras.a[idx]
    offset = (room.cameras.position[idx] * a).sum(1)  # a_iᵀc_i: z + a_iᵀc_i = a_iᵀx + v_i
    w = seen / room.cameras.noise_variance(mu)[idx][None, :]  # (T, S)
    info = info0[None] + np.einsum("ts,si,sj->tij", w, a, a)
    vec = (info0 @ mu)[None] + np.einsum("ts,si->ti", w * (np.nan_to_num(z) + offset[None, :]), a)
    cov = np.linalg.inv(info)
    return np.einsum("tij,tj->ti", cov, vec), cov
