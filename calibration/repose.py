"""A bumped camera's new pan and tilt from a short recording, without recalibrating the room.

The room's calibration leaves each camera a view reference (`camnet.view_reference`: the empty
room's image and the pose it was taken at, written by `calibrate reference`). A camera knocked
since then turned about its optical centre: its position and lens are as calibrated, only theta
and tilt changed. The turn is what maps the reference image onto the background of a few seconds
of the camera now (the per-pixel median of frames spread over the recording: people walking
through drop out), estimated as the node's bump watch does (`labnode.drift.estimate_turn`: phase
correlation refined through the one camera model). The new pose is the scene's plus the turn;
`calibrate repose` writes it into the scene and the new view as the camera's reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from camnet.errors import UserError
from camnet.scene import Camera, Intrinsics
from camnet.view_reference import ViewReference
from labnode.drift import Turn, estimate_turn
from recordings.session import iter_frames, read_background

BACKGROUND_FRAMES = 15
"""Frames of the recording whose median is the camera's view now (spread over the whole recording)."""
POSE_TOLERANCE_DEG = 0.05
"""The scene's pose and the reference's may differ by rounding; more means the scene changed since."""


@dataclass(frozen=True)
class Repose:
    """One camera's re-estimated pose (radians) and the turn it came from."""

    camera_id: str
    turn: Turn
    theta_before: float
    tilt_before: float
    theta: float
    tilt: float
    reference: ViewReference  # the new view's reference (its image: `background`)
    background: np.ndarray  # BGR, the camera's view now


def session_background(session, camera_id: str, frames: int = BACKGROUND_FRAMES) -> np.ndarray:
    """The camera's empty view in a session: the per-pixel median of `frames` frames spread over it
    (BGR, 8 bit); a session of one frame gives that frame."""
    cam = session.camera(camera_id)
    n = cam.n_frames
    if n < 1:
        raise UserError(f"camera {camera_id!r} has no frames", source=str(session.path))
    wanted = set(np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int)).tolist())
    picked = [img for i, _, img in iter_frames(session, camera_id) if i in wanted]
    return np.clip(np.rint(np.median(np.stack(picked), axis=0)), 0, 255).astype(np.uint8) if len(picked) > 1 \
        else picked[0]


def calibrated_background(session, camera_id: str) -> np.ndarray:
    """The view a calibration session recorded: its background image when it has one, else the median."""
    image = read_background(session, camera_id)
    return image if image is not None else session_background(session, camera_id)


def reference_of(cam: Camera, intrinsics: Intrinsics, image: Path) -> ViewReference:
    """The reference of a scene camera seen through `intrinsics`, its image at `image`."""
    i = intrinsics  # the file keeps the camera matrix only (the turn's warp leaves distortion out)
    lens = Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.cx), float(i.cy))
    return ViewReference(cam.id, Path(image), lens, cam.theta, cam.tilt, cam.roll)


def check_reference_pose(cam: Camera, ref: ViewReference, source: str) -> None:
    """The reference was taken at the scene's pose of the camera (else the scene changed since)."""
    for what, scene_value, ref_value in (("theta", cam.theta, ref.theta), ("tilt", cam.tilt, ref.tilt),
                                         ("roll", cam.roll, ref.roll)):
        if abs(math.degrees(scene_value - ref_value)) > POSE_TOLERANCE_DEG:
            raise UserError(f"was taken at {what} {math.degrees(ref_value):.2f}°, but the scene says "
                            f"{math.degrees(scene_value):.2f}° for camera {cam.id!r}: the scene changed after the "
                            "reference; take a new one (calibrate reference) before a camera is bumped", source=source)


def repose(cam: Camera, ref: ViewReference, reference_image: np.ndarray, now: np.ndarray) -> Repose:
    """Camera `cam`'s pose after the turn that maps `reference_image` onto `now` (both BGR, the
    reference's size); UserError when the two views do not overlap enough to tell."""
    if now.shape[:2] != reference_image.shape[:2]:
        raise UserError(f"the recording's frames are {now.shape[1]}x{now.shape[0]} px, the reference's "
                        f"{reference_image.shape[1]}x{reference_image.shape[0]}: record at the calibrated resolution",
                        source=str(ref.image))
    turn = estimate_turn(reference_image, now, ref)
    if turn is None:
        raise UserError(f"camera {cam.id!r}'s view now shares too little with its reference to tell the turn (moved "
                        "too far, the lens covered or the lights off?): recalibrate it (calibrate pose)",
                        source=str(ref.image))
    theta, tilt = cam.theta + math.radians(turn.pan_deg), cam.tilt + math.radians(turn.tilt_deg)
    new_ref = replace(ref, theta=theta, tilt=tilt, roll=cam.roll)
    return Repose(cam.id, turn, cam.theta, cam.tilt, theta, tilt, new_ref, now)


def png_bytes(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("OpenCV cannot encode the image as PNG")
    return buf.tobytes()
