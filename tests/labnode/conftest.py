"""Fixtures for the lab-node tests: loopback ports, node subprocesses, zenoh clients, Aravis gate."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.labnode.helpers import DATA
from tests.support.net import free_port
from tests.support.processes import LabnodeProcess


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def aravis():
    """The Aravis module; fails (not skips) when CAMNET_REQUIRE_ARAVIS=1 and it is missing."""
    from labnode.sources import import_aravis

    try:
        return import_aravis()
    except ImportError as exc:
        if os.environ.get("CAMNET_REQUIRE_ARAVIS") == "1":
            pytest.fail(f"CAMNET_REQUIRE_ARAVIS=1 but {exc}")
        pytest.skip(str(exc))


@pytest.fixture
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"test data folder {DATA} is absent")
    return DATA


@pytest.fixture
def start_node(tmp_path):
    nodes: list[LabnodeProcess] = []

    def start(*args: str) -> LabnodeProcess:
        n = LabnodeProcess(list(args), tmp_path)
        nodes.append(n)
        return n

    yield start
    for n in nodes:
        n.stop()


@pytest.fixture
def client_session():
    """Open a zenoh peer session connected to given endpoints; closed at teardown."""
    import zenoh

    from camnet.network import zenoh_config

    sessions = []

    def open_(connect: list[str], listen: list[str] = ()):  # type: ignore[assignment]
        s = zenoh.open(zenoh_config(connect=connect, listen=list(listen)))
        sessions.append(s)
        return s

    yield open_
    for s in sessions:
        s.close()
