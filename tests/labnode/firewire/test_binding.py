"""The binding against the real libdc1394 and its headers: loading, a context, enumeration, error
strings, and every struct layout and enum value checked by a C program compiled against them."""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
from enum import IntEnum

import pytest

from labnode.firewire import binding as B
from labnode.firewire.listing import list_firewire_cameras
from labnode.firewire.source import NO_CAMERA_HINT, enumerate_ids

from tests.labnode.firewire.conftest import compile_c
from tests.labnode.helpers import REPO


def test_real_library_context_and_enumeration(real_lib):
    """Here there is no FireWire camera: libdc1394 gives a context and 0 cameras, or (no /dev/fw*
    and no usable platform) no context at all. Both are handled."""
    ctx = real_lib.dc1394_new()
    if not ctx:
        listing = list_firewire_cameras(real_lib)
        assert listing.cameras == () and "cannot start" in listing.note
        return
    try:
        ids = enumerate_ids(real_lib, ctx)
    finally:
        real_lib.dc1394_free(ctx)
    assert all(isinstance(g, int) and g > 0 for g, _ in ids)
    listing = list_firewire_cameras(real_lib)
    assert len(listing.cameras) == len(ids)
    if not ids:
        assert listing.note == NO_CAMERA_HINT and "no FireWire camera found" in listing.text()
        assert listing.as_json() == []


def test_error_strings_are_libdc1394s_own(real_lib, fake):
    fake_lib = B.load(str(fake.path))
    assert real_lib.error_string(B.NO_BANDWIDTH) == "Could not allocate bandwidth"
    assert real_lib.error_string(B.FAILURE) == "Generic failure"
    for code in range(0, -40, -1):  # the fake's table is the real one, so messages read the same
        assert fake_lib.error_string(code) == real_lib.error_string(code), code
    try:
        real_lib.check(B.FUNCTION_NOT_SUPPORTED, "shutter")
    except B.Dc1394Error as exc:
        assert str(exc) == "shutter: Function not supported by this camera" and exc.code == -3


def _c_enum_names() -> dict[type[IntEnum], callable]:
    return {
        B.VideoMode: lambda m: f"DC1394_VIDEO_MODE_{m.label}",
        B.ColorCoding: lambda m: f"DC1394_COLOR_CODING_{m.name}",
        B.ColorFilter: lambda m: f"DC1394_COLOR_FILTER_{m.name}",
        B.ByteOrder: lambda m: f"DC1394_BYTE_ORDER_{m.name}",
        B.Speed: lambda m: f"DC1394_ISO_SPEED_{m.name[1:]}",
        B.Framerate: lambda m: f"DC1394_FRAMERATE_{m.name[1:]}",
        B.OperationMode: lambda m: "DC1394_OPERATION_MODE_" + ("1394B" if m.name == "B1394" else m.name),
        B.CapturePolicy: lambda m: f"DC1394_CAPTURE_POLICY_{m.name}",
        B.Feature: lambda m: f"DC1394_FEATURE_{m.name}",
        B.FeatureMode: lambda m: f"DC1394_FEATURE_MODE_{m.name}",
        B.LogType: lambda m: f"DC1394_LOG_{m.name}",
    }


CONSTANTS = {"VIDEO_MODE_NUM": "DC1394_VIDEO_MODE_NUM", "VIDEO_MODE_FORMAT7_NUM": "DC1394_VIDEO_MODE_FORMAT7_NUM",
             "COLOR_CODING_NUM": "DC1394_COLOR_CODING_NUM", "FRAMERATE_NUM": "DC1394_FRAMERATE_NUM",
             "CAPTURE_FLAGS_DEFAULT": "DC1394_CAPTURE_FLAGS_DEFAULT", "SUCCESS": "DC1394_SUCCESS",
             "FAILURE": "DC1394_FAILURE", "NO_BANDWIDTH": "DC1394_NO_BANDWIDTH",
             "FUNCTION_NOT_SUPPORTED": "DC1394_FUNCTION_NOT_SUPPORTED", "QUERY_FROM_CAMERA": "DC1394_QUERY_FROM_CAMERA",
             "USE_RECOMMENDED": "DC1394_USE_RECOMMENDED", "TRUE": "DC1394_TRUE", "ON": "DC1394_ON"}


def _probe_source() -> str:
    """A C program printing, for everything the binding declares, what the headers say."""
    lines = ["#include <stddef.h>", "#include <stdio.h>", "#include <dc1394/dc1394.h>", "int main(void) {"]
    for cname, struct in B.STRUCTS.items():
        lines.append(f'printf("sizeof {cname} %zu\\n", sizeof({cname}));')
        for field, _ in struct._fields_:
            lines.append(f'printf("field {cname}.{field} %zu %zu\\n", offsetof({cname}, {field}), '
                         f'sizeof((({cname} *)0)->{field}));')
    for enum, to_c in _c_enum_names().items():
        for member in enum:
            lines.append(f'printf("value {enum.__name__}.{member.name} %lld\\n", (long long){to_c(member)});')
    for py, c in CONSTANTS.items():
        lines.append(f'printf("value {py} %lld\\n", (long long)({c}));')
    lines.append('printf("sizeof enum %zu\\n", sizeof(dc1394video_mode_t));')
    lines += ["return 0;", "}"]
    return "\n".join(lines) + "\n"


def test_struct_layouts_and_enum_values_match_the_installed_headers(cc, tmp_path, real_lib):
    src = tmp_path / "probe.c"
    src.write_text(_probe_source())
    exe = compile_c(cc, src, tmp_path / "probe", "-ldc1394")
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=30).stdout.split("\n")
    checked = 0
    for line in filter(None, out):
        kind, name, *nums = line.split()
        if kind == "sizeof" and name == "enum":
            assert int(nums[0]) == ctypes.sizeof(ctypes.c_int)
        elif kind == "sizeof":
            assert ctypes.sizeof(B.STRUCTS[name]) == int(nums[0]), name
        elif kind == "field":
            cname, field = name.split(".")
            desc = getattr(B.STRUCTS[cname], field)
            assert (desc.offset, desc.size) == (int(nums[0]), int(nums[1])), name
        else:
            owner, _, member = name.rpartition(".")
            value = getattr(B, owner)[member] if owner else getattr(B, name)
            assert int(value) == int(nums[0]), name
        checked += 1
    n_fields = sum(len(s._fields_) for s in B.STRUCTS.values())
    assert checked == len(B.STRUCTS) + n_fields + sum(len(e) for e in _c_enum_names()) + len(CONSTANTS) + 1


def test_every_prototype_resolves_in_the_real_library(real_lib):
    for name, (restype, argtypes) in B.PROTOTYPES.items():
        fn = getattr(real_lib, name)
        assert fn.restype == restype and fn.argtypes == argtypes, name


@pytest.mark.parametrize("required, expected_rc, words", [("1", 1, ("error", "failed")), ("0", 0, ("skipped",))])
def test_dc1394_gate_fails_in_ci_and_skips_elsewhere(required, expected_rc, words):
    """Without libdc1394, CAMNET_REQUIRE_DC1394=1 (CI) turns the FireWire tests into failures."""
    code = ("import sys; import labnode.firewire.binding as B; B.LIBRARY = 'libdc1394-absent.so.25'; import pytest; "
            "sys.exit(pytest.main(['-q', '-p', 'no:cacheprovider', "
            "'tests/labnode/firewire/test_binding.py::test_real_library_context_and_enumeration']))")
    env = dict(os.environ, CAMNET_REQUIRE_DC1394=required)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    assert run.returncode == expected_rc, run.stdout[-2000:]
    last = run.stdout.splitlines()[-1]
    assert any(w in last for w in words) and "passed" not in last
