"""How the synthetic sessions are rendered (`RenderOptions`, lengths in metres) and the unit table."""

from __future__ import annotations

from dataclasses import dataclass

from camnet.scene import METRES_PER_UNIT

METRES = {unit: 1 / metres for unit, metres in METRES_PER_UNIT.items()}  # scene units per metre
TRUTH_FILE = "truth.toml"  # the true scene beside a session rendered with a recorded (nominal) one


@dataclass(frozen=True)
class RenderOptions:
    """Lengths in metres (converted to scene units), so a scene in any unit looks the same."""

    size: tuple[int, int] = (320, 240)  # (width, height) when a camera has no intrinsics
    fps: float = 15.0
    quality: int = 50  # JPEG quality of the MJPG video (small enough to keep sessions in git)
    supersample: int = 3  # rays per pixel side
    marker_diameter: float = 0.1524  # 6 in: >= 6 px across at 8 m on a 320-px-wide webcam
    marker_height: float = 1.016  # 40 in, centre of the marker above the floor
    default_camera_height: float = 1.2192  # 48 in, when the scene gives none
    ceiling: float = 2.75
    person_height: float = 1.72
    person_diameter: float | None = None  # None: the scene's moving-occluder diameter, else 0.3 m
    person_speed: float = 0.9  # m/s
    noise_sigma_o: float = 0.0  # injected measurement noise (paper's model), scene units
    noise_zeta: float = 0.0
    sensor_noise: float = 1.6  # DN, plus shot noise
    flicker: float = 0.012  # relative exposure flicker (std)
    render_static_occluders: bool = True
    marked_walker: bool = False  # the target is a walker wearing the target colour round its waist, not a tripod
    marked_band: float = 0.3  # m: the height of that colour band, centred on marker_height
