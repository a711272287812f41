"""The views' colours: labels readable on Rerun's dark theme, one fixed colour per plotted series,
one stable colour per track id.

Rerun draws a label's text in its instance's colour on a rounded box of the theme's
`widget_inactive_bg_fill` (Gray.300, #31383b, in the 0.41 viewer's default dark theme) over the
viewport's black. A colour that carries a label must keep a WCAG contrast of at least
`MIN_LABEL_CONTRAST` against both, or the label is unreadable (a faint grey marker gives a faint
grey label): `readable` lightens a colour until it does.
"""

from __future__ import annotations

import colorsys
import zlib
from dataclasses import dataclass

Colour = tuple[int, int, int]

LABEL_BACKGROUND: Colour = (0x31, 0x38, 0x3B)  # Rerun 0.41 dark theme: the spatial label box (Gray.300)
VIEWPORT_BACKGROUND: Colour = (0, 0, 0)  # Rerun 0.41 dark theme: viewport_background (Gray.0)
MIN_LABEL_CONTRAST = 4.5  # WCAG AA for body text
GOLDEN = 0.618033988749895  # hue step between consecutive ids: neighbours land far apart on the wheel


def relative_luminance(colour: Colour) -> float:
    """WCAG 2 relative luminance of an sRGB colour (0 black .. 1 white)."""
    def linear(v: int) -> float:
        c = v / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(int(v)) for v in colour[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def contrast(a: Colour, b: Colour) -> float:
    """WCAG 2 contrast ratio (1 .. 21)."""
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def label_contrast(colour: Colour) -> float:
    """The worst contrast of a label drawn in `colour` on the viewer's label box or viewport."""
    return min(contrast(colour, LABEL_BACKGROUND), contrast(colour, VIEWPORT_BACKGROUND))


def readable(colour: Colour) -> Colour:
    """`colour`, blended toward white just enough for a label in it to read on the dark theme."""
    r, g, b = (int(v) for v in colour[:3])
    for step in range(21):
        t = step / 20
        c = (round(r + (255 - r) * t), round(g + (255 - g) * t), round(b + (255 - b) * t))
        if label_contrast(c) >= MIN_LABEL_CONTRAST:
            return c
    return (255, 255, 255)


def hue_colour(hue: float, saturation: float = 0.7, value: float = 1.0) -> Colour:
    r, g, b = colorsys.hsv_to_rgb(hue % 1.0, saturation, value)
    return (round(255 * r), round(255 * g), round(255 * b))


def track_colour(track_id: int) -> Colour:
    """The colour of track `track_id`: the same in every run and every view (it depends on the id
    only), consecutive ids far apart in hue, readable as a label."""
    return readable(hue_colour(int(track_id) * GOLDEN))


# The camera markers: every camera a small grey dot with its id (readable: ~6.5:1 on the label box);
# the cameras asked this tick get their field of view and a bright marker on top.
CAMERA_LABEL: Colour = (0xAE, 0xC2, 0xCA)  # Rerun's Gray.700, the viewer's own list-item text


@dataclass(frozen=True)
class SeriesStyle:
    """How one time series is drawn: its legend name, its colour, line or points."""

    name: str
    colour: Colour
    points: bool = False


SERIES: dict[str, SeriesStyle] = {
    "error/predicted_rmse": SeriesStyle("predicted RMSE", (255, 160, 0)),
    "error/actual": SeriesStyle("actual error", (60, 140, 255), points=True),
    "error/estimate_rms": SeriesStyle("estimate RMS (its covariance)", (190, 120, 255)),
    "error/by_method/greedy": SeriesStyle("greedy", (80, 220, 120)),
    "error/by_method/optimal": SeriesStyle("optimal", (245, 90, 200)),
    "error/by_method/closest": SeriesStyle("closest", (90, 220, 235)),
    "error/by_method/uniform": SeriesStyle("uniform", (235, 235, 90)),
}
"""Every series camnet plots under a fixed name and colour (selectors' colours are the same in every
recording); any other path gets `series_style`'s stable colour from its name."""


def series_style(path: str) -> SeriesStyle:
    """The style of the series at entity `path`: its fixed one, or its last part as its name and a
    colour derived from the path (stable from run to run)."""
    path = path.strip("/")
    if path in SERIES:
        return SERIES[path]
    hue = (zlib.crc32(path.encode()) & 0xFFFF) / 0x10000
    return SeriesStyle(path.rsplit("/", 1)[-1], hue_colour(hue, 0.6, 0.95))
