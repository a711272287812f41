"""Fixtures for the FireWire tests: the real libdc1394, gcc with libdc1394-dev, and the fake
libdc1394 (fake/fake_dc1394.c) built once per session. Without them the tests skip, unless
CAMNET_REQUIRE_DC1394=1 (CI), where they fail."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from labnode.firewire import binding as B

HERE = Path(__file__).resolve().parent
HEADER = Path("/usr/include/dc1394/dc1394.h")
FAKE_GUID = 0x00B09D01004B3C2A  # the fake's first camera; the next ones count up


def need(what: str) -> None:
    """Skip for a missing prerequisite; fail instead when CAMNET_REQUIRE_DC1394=1."""
    if os.environ.get("CAMNET_REQUIRE_DC1394") == "1":
        pytest.fail(f"CAMNET_REQUIRE_DC1394=1 but {what}")
    pytest.skip(what)


@pytest.fixture(scope="session")
def real_lib() -> B.Lib:
    try:
        return B.load(B.LIBRARY)
    except B.LibraryMissing as exc:
        need(str(exc))


@pytest.fixture(scope="session")
def cc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        need("gcc is not installed")
    if not HEADER.is_file():
        need(f"{HEADER} is missing (apt-get install libdc1394-dev)")
    return gcc


def compile_c(cc: str, source: Path, out: Path, *flags: str) -> Path:
    run = subprocess.run([cc, "-O2", "-Wall", "-Werror", *flags, "-o", str(out), str(source)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return out


@pytest.fixture(scope="session")
def fake_path(cc, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fake-dc1394") / "libfake_dc1394.so"
    return compile_c(cc, HERE / "fake" / "fake_dc1394.c", out, "-shared", "-fPIC")


class Fake:
    """The fake library's controls (the same loaded copy the binding uses)."""

    def __init__(self, path: Path):
        self.path = path
        self._lib = ctypes.CDLL(str(path))
        self._lib.fake_dc1394_set.argtypes = [ctypes.c_char_p, ctypes.c_longlong]
        self._lib.fake_dc1394_get.argtypes = [ctypes.c_char_p]
        self._lib.fake_dc1394_get.restype = ctypes.c_longlong
        self._lib.fake_dc1394_target_center.argtypes = [ctypes.c_ulonglong, ctypes.c_uint]
        self._lib.fake_dc1394_target_center.restype = ctypes.c_double

    def set(self, **values: int) -> None:
        for key, value in values.items():
            assert self._lib.fake_dc1394_set(key.encode(), int(value)) == 0, key

    def get(self, key: str) -> int:
        return self._lib.fake_dc1394_get(key.encode())

    def target_center(self, frame_number: int, width: int = 640) -> float:
        return self._lib.fake_dc1394_target_center(frame_number, width)

    def reset(self) -> None:
        self._lib.fake_dc1394_reset()


@pytest.fixture
def fake(fake_path, monkeypatch):
    """The binding pointed at the fake (CAMNET_LIBDC1394), its state reset; the process forgets which
    cameras it has had open and the bus budget is empty."""
    from labnode.firewire import source

    monkeypatch.setenv(B.ENV_LIBRARY, str(fake_path))
    ctl = Fake(fake_path)
    ctl.reset()
    source._OPENED.clear()
    yield ctl
    ctl.reset()
    source._OPENED.clear()
    source.BUSES._claims.clear()  # a test that failed before closing its sources must not fill the next one's bus
