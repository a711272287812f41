"""OpenCV FileStorage calibration files (XML or YAML, read through `cv2.FileStorage`).

OpenCV's calibration samples write `camera_matrix` (3x3), `distortion_coefficients` and, with
them, `image_width` / `image_height`; a pose is `rvec` (Rodrigues) and `tvec`, OpenCV's
world -> camera x_cam = R X + t. WILDTRACK splits one camera over two files,
`intr_<name>.xml` (the matrix and distortion) and `extr_<name>.xml` (rvec, tvec), with no image
size. So a camera is the nodes of every file of its name: the file stem without an `intr_`,
`extr_`, `intrinsic_` or `extrinsic_` prefix (or such a suffix). Every camera needs all four
nodes; the image size comes from the files or, failing that, from the caller.

Text in (paths), `calibration.interop.WorldCamera`s out. A file that is not one is one line naming
the file and the node (or that it does not parse), a `camnet.errors.UserError`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration.interop import FILE_LENS_LENGTHS, WorldCamera
from camnet.errors import UserError
from camnet.scene import Intrinsics

OPENCV_SUFFIXES = (".xml", ".yml", ".yaml")
INTRINSIC_NODES = ("camera_matrix", "distortion_coefficients")
EXTRINSIC_NODES = ("rvec", "tvec")
SIZE_NODES = ("image_width", "image_height")
_NAME_AFFIX = re.compile(r"^(?:intr|extr|intrinsics?|extrinsics?)[_-]|[_-](?:intr|extr|intrinsics?|extrinsics?)$",
                         re.IGNORECASE)
MAX_STORAGE_BYTES = 16 * 2**20
"""A calibration file is a few kB; a bigger one is not one (and FileStorage would read it all)."""


def is_opencv_file(path: Path) -> bool:
    """By its suffix, or (any suffix) by the first bytes OpenCV writes: `<?xml` or `%YAML`."""
    if path.suffix.lower() in OPENCV_SUFFIXES:
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError:
        return False
    return head.startswith((b"<?xml", b"%YAML", b"<opencv_storage"))


def camera_name(path: Path) -> str:
    """The camera a file belongs to: `intr_CVLab1.xml` and `extr_CVLab1.xml` are both CVLab1."""
    return _NAME_AFFIX.sub("", path.stem) or path.stem


def _open(path: Path) -> cv2.FileStorage:
    source = str(path)
    if not path.is_file():
        raise UserError("no such file", source=source)
    try:
        if path.stat().st_size > MAX_STORAGE_BYTES:
            raise UserError(f"is {path.stat().st_size} bytes: not a calibration file", source=source)
        with open(path, "rb"):  # readable? (FileStorage would only log it)
            pass
    except OSError as exc:
        raise UserError(f"cannot read ({exc.strerror})", source=source) from None
    try:
        fs = cv2.FileStorage(source, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # cv2 raises SystemError around the parser's cv2.error
        cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        detail = re.sub(r"^.*error: \(-?\d+:[^)]*\) ", "", detail)[:160]
        raise UserError(f"not an OpenCV FileStorage file (XML or YAML): {detail}", source=source) from None
    if not fs.isOpened():
        raise UserError("not an OpenCV FileStorage file (XML or YAML)", source=source)
    return fs


def _node_numbers(node: cv2.FileNode, source: str, name: str) -> np.ndarray:
    """A matrix (type_id opencv-matrix), a sequence of numbers or one number, as floats."""
    if node.isMap():
        m = node.mat()
        if m is None:
            raise UserError("is not a matrix (rows, cols, dt, data)", source=source, field=name)
        return np.asarray(m, float)
    if node.isSeq():
        items = [node.at(i) for i in range(node.size())]
        if not all(it.isReal() or it.isInt() for it in items):
            raise UserError("must hold numbers only", source=source, field=name)
        return np.array([it.real() for it in items], float)
    if node.isReal() or node.isInt():
        return np.array([node.real()], float)
    raise UserError("must be a matrix or numbers", source=source, field=name)


def read_storage(path: Path) -> dict[str, np.ndarray]:
    """The calibration nodes a FileStorage file holds (of INTRINSIC, EXTRINSIC and SIZE_NODES)."""
    fs = _open(path)
    try:
        out = {}
        for name in INTRINSIC_NODES + EXTRINSIC_NODES + SIZE_NODES:
            node = fs.getNode(name)
            if not node.empty():
                out[name] = _node_numbers(node, str(path), name)
        if not out:
            raise UserError(f"holds none of the nodes of an OpenCV calibration "
                            f"({', '.join(INTRINSIC_NODES + EXTRINSIC_NODES)})", source=str(path))
        return out
    finally:
        fs.release()


@dataclass(frozen=True)
class _Node:
    value: np.ndarray
    source: str  # the file it came from


def _gather(paths: list[Path]) -> dict[str, dict[str, _Node]]:
    """camera name -> node name -> value and file; a node given twice for one camera is refused."""
    cams: dict[str, dict[str, _Node]] = {}
    for path in paths:
        nodes = cams.setdefault(camera_name(path), {})
        for name, value in read_storage(path).items():
            if name in nodes:
                raise UserError(f"camera {camera_name(path)}: {name} is also in {nodes[name].source}",
                                source=str(path), field=name)
            nodes[name] = _Node(value, str(path))
    return cams


_PARTNER = {"camera_matrix": "distortion_coefficients", "distortion_coefficients": "camera_matrix",
            "rvec": "tvec", "tvec": "rvec"}


def _missing(name: str, nodes: dict[str, _Node], need: str) -> UserError:
    """The node `need` is in none of the camera's files: name the file its partner is in (the
    intrinsics' or the pose's file), else the camera's files."""
    partner = nodes.get(_PARTNER[need])
    files = [partner.source] if partner is not None else sorted({n.source for n in nodes.values()})
    return UserError(f"no node {need} for camera {name} (an OpenCV calibration has camera_matrix and "
                     "distortion_coefficients, and rvec and tvec: pass both files of a split one)",
                     source=", ".join(files), field=need)


def _image_size(name: str, nodes: dict[str, _Node], default: tuple[int, int] | None) -> tuple[int, int]:
    if all(n in nodes for n in SIZE_NODES):
        w, h = (nodes[n].value.ravel() for n in SIZE_NODES)
        if w.size != 1 or h.size != 1 or w[0] < 1 or h[0] < 1 or w[0] != int(w[0]) or h[0] != int(h[0]):
            raise UserError("image_width and image_height must be positive integers",
                            source=nodes["image_width"].source, field="image_width")
        return int(w[0]), int(h[0])
    if default is None:
        raise UserError(f"no node image_width for camera {name}: give the image size (--image-size WxH)",
                        source=nodes["camera_matrix"].source, field="image_width")
    return default


def _intrinsics(name: str, nodes: dict[str, _Node], size: tuple[int, int]) -> Intrinsics:
    k_node, d_node = nodes["camera_matrix"], nodes["distortion_coefficients"]
    k = k_node.value
    if k.size == 9:
        k = k.reshape(3, 3)
    if k.shape != (3, 3) or k[0, 0] <= 0 or k[1, 1] <= 0 or not np.isfinite(k).all():
        raise UserError(f"must be a 3x3 camera matrix with fx, fy > 0, got {k.ravel().tolist()}",
                        source=k_node.source, field="camera_matrix")
    dist = tuple(float(x) for x in d_node.value.ravel())
    if len(dist) not in FILE_LENS_LENGTHS or not np.isfinite(dist).all():
        takes = ", ".join(map(str, FILE_LENS_LENGTHS[:-1])) + f" or {FILE_LENS_LENGTHS[-1]}"
        raise UserError(f"OpenCV takes {takes} finite coefficients, got {len(dist)}", source=d_node.source,
                        field="distortion_coefficients")
    return Intrinsics(size[0], size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), dist)


def _pose(nodes: dict[str, _Node]) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name in EXTRINSIC_NODES:
        v = nodes[name].value
        if v.size != 3 or not np.isfinite(v).all():
            raise UserError(f"must be 3 finite numbers, got {v.ravel().tolist()}", source=nodes[name].source,
                            field=name)
        out.append(v.ravel().astype(float))
    return cv2.Rodrigues(out[0])[0], out[1]


def opencv_cameras(paths: list[Path], image_size: tuple[int, int] | None = None,
                   sizes: dict[str, tuple[int, int]] | None = None) -> list[WorldCamera]:
    """The cameras of OpenCV FileStorage files, in the order their names first appear.

    `image_size`: for cameras whose files have no image_width / image_height; `sizes`: the same
    per camera name (e.g. the scene's intrinsics), used before `image_size`.
    """
    out = []
    for name, nodes in _gather(list(paths)).items():
        for need in INTRINSIC_NODES + EXTRINSIC_NODES:
            if need not in nodes:
                raise _missing(name, nodes, need)
        size = _image_size(name, nodes, (sizes or {}).get(name, image_size))
        r, t = _pose(nodes)
        out.append(WorldCamera(name, _intrinsics(name, nodes, size), r, t))
    return out
