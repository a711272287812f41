"""The fast tier keeps its promise: a test outside the `process` tier that opens a socket, starts a
process or opens a zenoh session fails, and the tests that do are put in the `process` tier from
their code. (The guard's tests import socket, subprocess and the like by name: the classifier reads
names, and these tests must stay in the fast tier, where the guard is armed.)"""

from __future__ import annotations

import importlib
import textwrap

import pytest

from tests.support.isolation import GUARD, Guard
from tests.support.net import free_port
from tests.support.tiers import Reach


def module(name: str):
    return importlib.import_module(name)


def test_a_fast_test_may_not_bind_or_connect_a_socket():
    sock = module("socket")
    with GUARD.expect_trip() as seen, sock.socket() as s:
        s.bind(("127.0.0.1", 0))
    assert "socket.bind" in seen[0] and "@pytest.mark.process" in seen[0]
    with GUARD.expect_trip() as seen, sock.socket() as s:
        s.connect(("127.0.0.1", 9))
    assert "socket.connect" in seen[0]


def test_a_fast_test_may_not_start_a_process():
    for start in (lambda: module("subprocess").run(["true"]), lambda: module("os").fork(),
                  lambda: module("os").system("true")):
        with GUARD.expect_trip() as seen:
            start()
        assert seen


def test_a_fast_test_may_not_start_workers():
    futures = module("concurrent.futures")
    context = module("multiprocessing").get_context("spawn")
    with GUARD.expect_trip(), futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        pool.submit(abs, -1).result(timeout=30)


def test_a_fast_test_may_not_open_a_zenoh_session_or_serve_rerun():
    with GUARD.expect_trip():
        module("zenoh").open(module("camnet.network").zenoh_config(listen=["tcp/127.0.0.1:0"]))
    with GUARD.expect_trip():
        module("rerun").GrpcServerSink(bind_ip="127.0.0.1", port=0)


def test_a_trip_the_code_swallows_is_still_held_against_the_test():
    def swallowing():
        try:
            module("subprocess").run(["true"])
        except Exception:  # noqa: BLE001 - as a library's catch-all would
            pass

    with GUARD.expect_trip() as seen:
        swallowing()
    assert seen  # pytest_runtest_makereport fails a test that left a trip like this one behind


def test_the_guard_patches_only_while_armed():
    sock = module("socket")
    outer = vars(sock.socket)["bind"]  # this test is in the fast tier: armed
    inner = Guard()
    with inner.armed():
        assert vars(sock.socket)["bind"] is not outer
    assert vars(sock.socket)["bind"] is outer and not inner.tripped()


@pytest.mark.process
def test_a_process_test_opens_sockets_freely():
    assert 0 < free_port() < 65536


def _compiled(source: str, name: str = "tests.sample") -> dict:
    """Test-side functions from source (module `name`), to classify without importing a real module."""
    namespace = {"__name__": name}
    exec(compile(textwrap.dedent(source), f"<{name}>", "exec"), namespace)
    return namespace


def test_a_test_that_reaches_a_process_through_test_side_helpers_is_classified_process():
    ns = _compiled("""
        import subprocess

        def _labnode(*args):
            return subprocess.run(["labnode", *args])

        class Peer:
            def __init__(self):
                import zenoh
                self.session = zenoh.open(None)

        def helper_calls_helper():
            return _labnode("run")

        def test_through_a_helper():
            assert helper_calls_helper().returncode == 0

        def test_through_a_class():
            Peer()

        def test_in_a_lambda(wait):
            wait(lambda: _labnode("query"))

        def test_pure():
            assert sorted([2, 1]) == [1, 2]
    """)
    reach = Reach()
    assert reach.function(ns["test_through_a_helper"])
    assert reach.function(ns["test_through_a_class"])
    assert reach.function(ns["test_in_a_lambda"])
    assert not reach.function(ns["test_pure"])


def test_library_code_is_not_followed():
    ns = _compiled("""
        from clusterhead.offline import nodes

        def test_calls_the_library():
            nodes.node_toml
    """)
    assert not Reach().function(ns["test_calls_the_library"])  # the guard catches these; they are marked by hand


def test_the_shared_helpers_put_a_test_in_its_tier():
    ns = _compiled("""
        from tests.support.net import free_port
        from tests.support.processes import LabnodeProcess, run_module
        from tests.support.wait import wait_until

        def test_a_port():
            free_port()

        def test_a_node(tmp_path):
            LabnodeProcess(["run"], tmp_path)

        def test_a_command():
            run_module("labnode", "--help")

        def test_waits_for_a_thread(thread):
            wait_until(lambda: not thread.is_alive())
    """)
    reach = Reach()
    assert reach.function(ns["test_a_port"]) and reach.function(ns["test_a_node"])
    assert reach.function(ns["test_a_command"])
    assert not reach.function(ns["test_waits_for_a_thread"])  # waiting starts nothing
