"""Reading an image a user gives the node (a background of the empty scene) within camnet's one
decoding budget (`camnet.images.MAX_IMAGE_PIXELS`): the decoded size is read from the file's header
and an image that would not fit is refused before anything is decoded (a 30 000 x 30 000 PNG of a
few kB must not fill the RAM). A format whose header camnet.images does not read is refused too,
because its decoded size cannot be known without decoding. OpenCV decodes here, not in camnet.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from camnet.images import MAX_IMAGE_PIXELS, budget_reason, header_size

__all__ = ["MAX_IMAGE_PIXELS", "ImageError", "image_size", "read_image"]


class ImageError(ValueError):
    """An image the node cannot use (unreadable, an unknown format, over the budget)."""


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) px from the file's header, without decoding; ImageError when unknown."""
    try:
        size = header_size(path)
    except OSError as exc:
        raise ImageError(f"cannot read ({exc.strerror or exc})") from None
    except (ValueError, struct.error) as exc:
        raise ImageError(f"is not a readable image ({exc})") from None
    if size is None:
        raise ImageError("is not a PNG, JPEG, BMP, TIFF or PNM image (the formats whose size the node can check "
                         "before decoding)")
    return int(size[0]), int(size[1])


def read_image(path: str | Path) -> np.ndarray:
    """The image as 8-bit BGR, refused (ImageError) before decoding when it is over the budget."""
    width, height = image_size(path)
    if width < 1 or height < 1:
        raise ImageError(f"header says {width}x{height} px")
    reason = budget_reason(width, height)
    if reason:
        raise ImageError(f"declares {reason}; not decoded")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ImageError("cannot be decoded")
    return image
