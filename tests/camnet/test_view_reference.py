"""The view reference file (camnet.view_reference) and NodeInfo's view-change fields (camnet.protocol)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from camnet import protocol as P
from camnet.errors import UserError
from camnet.scene import Intrinsics
from camnet.view_reference import (ViewReference, is_moved, load_view_reference, reference_path,
                                   write_view_reference)


def _ref(tmp_path: Path) -> ViewReference:
    return ViewReference("cam03", tmp_path / "cam03.png", Intrinsics(320, 240, 367.97, 368.1, 158.4, 121.2),
                         math.radians(100.8), math.radians(2.0), math.radians(-0.5))


def test_a_reference_reads_back_as_written(tmp_path):
    path = reference_path(tmp_path / "scene.toml", "cam03")
    assert path == tmp_path / "references" / "cam03.toml"
    ref = _ref(path.parent)
    write_view_reference(path, ref, b"\x89PNG not decoded here")
    back = load_view_reference(path)
    assert back.image == path.parent / "cam03.png" and back.image.read_bytes().startswith(b"\x89PNG")
    for name in ("camera_id", "width", "height", "theta", "tilt", "roll"):
        assert getattr(back, name) == pytest.approx(getattr(ref, name), abs=1e-9), name
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(back.lens, name) == pytest.approx(getattr(ref.lens, name), abs=1e-9), name


@pytest.mark.parametrize("edit, said", [
    (("fx = 367.97", "fx = 0"), "fx: must be > 0"),
    (("width = 320", "width = 3.5"), "width: must be an integer"),
    (("tilt_deg = 2.0", "tilt_deg = 95"), "tilt_deg: must be <= 89"),
    (('image = "cam03.png"', 'image = "gone.png"'), "image: no such file"),
    (('camera = "cam03"', 'camera = "cam03"\nzoom = 2'), "zoom: unknown key"),
    (('theta_deg', 'theta'), "unknown key"),
])
def test_a_bad_reference_is_refused_in_one_line_naming_the_key(tmp_path, edit, said):
    path = tmp_path / "cam03.toml"
    write_view_reference(path, _ref(tmp_path), b"png")
    path.write_text(path.read_text().replace(*edit))
    with pytest.raises(UserError) as e:
        load_view_reference(path)
    assert said in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)


def test_moved_has_a_hysteresis():
    assert not is_moved(0.2, 0.0) and not is_moved(0.49, -0.49) and is_moved(0.5, 0.0) and is_moved(0.0, -1.0)
    assert is_moved(0.35, 0.0, was_moved=True) and not is_moved(0.29, 0.1, was_moved=True)


def _info(**extra) -> P.NodeInfo:
    return P.NodeInfo(room="lab", camera_id="cam03", resolution=(320, 240), source="file:x.avi", fps=15.0,
                      version="t", hostname="pc", **extra)


def test_node_info_carries_the_view_change_and_stays_v1_without_it():
    info = _info(pan_change_deg=2.1, tilt_change_deg=-0.4)
    back = P.NodeInfo.from_bytes(info.to_bytes())
    assert (back.pan_change_deg, back.tilt_change_deg) == (2.1, -0.4)
    plain = _info().to_dict()
    assert "pan_change_deg" not in plain and "tilt_change_deg" not in plain  # an older head reads it as before
    assert P.NodeInfo.from_dict(plain).pan_change_deg is None


@pytest.mark.parametrize("extra", [{"pan_change_deg": 1.0}, {"tilt_change_deg": 1.0},
                                   {"pan_change_deg": "1", "tilt_change_deg": 0.0},
                                   {"pan_change_deg": float("nan"), "tilt_change_deg": 0.0}])
def test_node_info_refuses_half_or_malformed_view_changes(extra):
    with pytest.raises(P.ProtocolError):
        _info(**extra)
