"""A lab of several rooms through a zenoh router (`clusterhead router`, `camnet.access.lab_access_control`):
real zenoh sessions on 127.0.0.1 in client mode behind a real router, with the lab's certificates.
Each room's head reads only its room (and the cameras it shares), a camera speaks only for itself
in its own room, an observer sees every room."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import protocol as P
from camnet.access import (LabError, LabRooms, RoomMembers, init_lab_rooms, lab_access_control, lab_rooms,
                           read_lab_rooms, rooms_from_json)
from camnet.keys import KeysError, Lab, list_identities
from camnet.network import NetworkSettings, Security, router_config, zenoh_config
from tests.support.net import free_port
from tests.support.processes import popen_module
from tests.support.wait import wait_until

REPO = Path(__file__).resolve().parents[2]
LAB = lab_rooms([Lab("A", ("cam01", "cam02"), ("viewer",)), Lab("B", ("cam03", "cam04"))],
                shared={"B": ["cam02"]}, routers=["router"], name="floor1")
SETTLE = 1.0  # s for declarations to cross the router


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("rooms") / "lab-keys"
    init_lab_rooms(folder, LAB)
    return folder


@pytest.fixture(scope="module")
def router(keys):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    session = zenoh.open(router_config(NetworkSettings(listen=(endpoint,), keys=keys)))
    yield endpoint
    session.close()


def client(keys: Path, name: str, endpoint: str):
    return zenoh.open(zenoh_config(connect=[endpoint], security=Security(keys, name), mode="client"))


# ---------------------------------------------------------------------------- the lab file and the rules


def test_the_keys_folder_holds_every_room_and_lab_json_round_trips(keys):
    names = {n: (role, status) for n, role, _, status in list_identities(keys)}
    assert set(names) == {"head-A", "head-B", "cam01", "cam02", "cam03", "cam04", "viewer", "router"}
    assert all(status == "ok" for _, status in names.values())
    assert not (keys / "head.pem").exists()  # a lab of several rooms has no room-less head
    assert read_lab_rooms(keys) == LAB
    assert LAB.home_of("cam02") == "A" and LAB.room("B").shared == ("cam02",)


def test_a_one_room_lab_json_still_reads():
    lab = rooms_from_json({"room": "lab", "cameras": ["cam01"], "observers": ["v"]})
    assert lab.rooms == (RoomMembers("lab", ("cam01",)),) and lab.observers == ("v",)


@pytest.mark.parametrize("body, says", [
    ({"rooms": [{"room": "A", "cameras": ["c1"]}, {"room": "B", "cameras": ["c1"]}]}, "lives in one room"),
    ({"rooms": [{"room": "A", "cameras": ["c1"], "shared": ["c9"]}]}, "no other room"),
    ({"rooms": [{"room": "A", "cameras": ["router"]}], "routers": ["router"]}, "two roles"),
])
def test_an_inconsistent_lab_is_refused_in_one_line(tmp_path, body, says):
    (tmp_path / "lab.json").write_text(json.dumps(body))
    with pytest.raises(KeysError) as err:
        read_lab_rooms(tmp_path)
    assert says in str(err.value) and str(tmp_path / "lab.json") in str(err.value)
    assert "\n" not in str(err.value)


names = st.from_regex(r"[a-z][a-z0-9]{0,5}", fullmatch=True)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(names, st.lists(names, min_size=1, max_size=4, unique=True)), min_size=1, max_size=4,
                unique_by=lambda r: r[0]))
def test_every_camera_may_send_only_under_its_home_room(rooms):
    seen: set[str] = set()
    labs = []
    for room, cams in rooms:
        cams = [f"{room}-{c}" for c in cams if f"{room}-{c}" not in seen]
        seen.update(cams)
        labs.append(Lab(room, tuple(cams)))
    acl = lab_access_control(labs)
    rules = {r["id"]: r for r in acl["rules"]}
    for lab in labs:
        for camera in lab.cameras:
            policy = next(p for p in acl["policies"] if p["subjects"] == [f"camera-{camera}"])
            ingress = [rules[r] for r in policy["rules"] if rules[r]["flows"] == ["ingress"]]
            keys = {k for r in ingress for k in r["key_exprs"]}
            assert keys == {P.node_keys(lab.room, camera), P.liveliness_key(lab.room, camera)}
    assert acl["default_permission"] == "deny"


def test_a_lab_with_two_rooms_of_the_same_camera_is_refused():
    with pytest.raises(LabError, match="cam01"):
        LabRooms((RoomMembers("A", ("cam01",), head="head-A"), RoomMembers("B", ("cam01",), head="head-B")))


# ---------------------------------------------------------------------------- through a real router


def test_each_room_reads_its_own_cameras_and_the_ones_it_shares(keys, router):
    got: dict[str, list[str]] = {"A": [], "B": [], "alive-B": []}
    with client(keys, "head-A", router) as head_a, client(keys, "head-B", router) as head_b, \
            client(keys, "cam01", router) as cam01, client(keys, "cam02", router) as cam02:
        head_a.declare_subscriber(P.measurement_wildcard("A"), lambda s: got["A"].append(str(s.key_expr)))
        head_b.declare_subscriber(P.measurement_wildcard("B"), lambda s: got["B"].append(str(s.key_expr)))
        head_b.liveliness().declare_subscriber(P.liveliness_wildcard("*"),
                                               lambda s: got["alive-B"].append(str(s.key_expr)), history=True)
        for cam, session in (("cam01", cam01), ("cam02", cam02)):
            session.declare_queryable(P.query_key("A", cam), lambda q, cam=cam: q.reply(q.key_expr, cam.encode()))
        token = cam02.liveliness().declare_token(P.liveliness_key("A", "cam02"))
        time.sleep(SETTLE)
        cam01.put(P.measurement_key("A", "cam01"), b"own")
        cam01.put(P.measurement_key("B", "cam01"), b"forged")  # room A's camera under room B's keys
        cam01.put(P.measurement_key("B", "cam03"), b"forged")  # ... and as room B's camera

        def answers(session, cam):
            return [r.ok.payload.to_bytes() for r in session.get(P.query_key("A", cam), timeout=2.0) if r.ok]

        assert answers(head_a, "cam01") == [b"cam01"]
        assert answers(head_b, "cam02") == [b"cam02"]  # the shared camera answers room B's head
        assert answers(head_b, "cam01") == []  # room B's head cannot take room A's other cameras
        assert wait_until(lambda: got["A"])
        time.sleep(0.5)
        token.undeclare()
    assert got["A"] == [P.measurement_key("A", "cam01")]
    assert got["B"] == []
    assert P.liveliness_key("A", "cam02") in got["alive-B"]


def test_an_observer_sees_every_room_and_only_a_room_s_head_publishes_its_estimate(keys, router):
    seen: list[tuple[str, bytes]] = []
    at_a: list[bytes] = []
    with client(keys, "viewer", router) as viewer, client(keys, "head-A", router) as head_a, \
            client(keys, "head-B", router) as head_b, client(keys, "cam03", router) as cam03:
        viewer.declare_subscriber("camnet/*/estimate", lambda s: seen.append((str(s.key_expr), s.payload.to_bytes())))
        head_a.declare_subscriber(P.estimate_key("A"), lambda s: at_a.append(s.payload.to_bytes()))
        time.sleep(SETTLE)
        head_a.put(P.estimate_key("A"), b"A")
        head_b.put(P.estimate_key("B"), b"B")
        head_a.put(P.estimate_key("B"), b"forged by A's head")
        cam03.put(P.estimate_key("B"), b"forged by a camera")
        assert wait_until(lambda: len(seen) >= 2)
        viewer.put(P.estimate_key("A"), b"forged by the observer")  # (its own subscriber gets it locally)
        time.sleep(0.5)
    own = (P.estimate_key("A"), b"forged by the observer")
    assert sorted(m for m in seen if m != own) == [(P.estimate_key("A"), b"A"), (P.estimate_key("B"), b"B")]
    assert at_a == [b"A"]  # the observer's put never left its session


def test_a_foreign_identity_is_refused_by_the_router(keys, router, tmp_path):
    other = tmp_path / "other-lab"
    init_lab_rooms(other, LAB)  # the same names, another CA
    got: list[str] = []
    # (a peer: a client's open waits until a router accepts it, which this one never does)
    intruder_conf = zenoh_config(connect=[router], security=Security(other, "cam01"))
    with client(keys, "head-A", router) as head_a, zenoh.open(intruder_conf) as intruder:
        head_a.declare_subscriber(P.measurement_wildcard("A"), lambda s: got.append(str(s.key_expr)))
        time.sleep(SETTLE)
        intruder.put(P.measurement_key("A", "cam01"), b"forged")
        time.sleep(0.5)
        assert list(intruder.info.routers_zid()) == [] and list(intruder.info.peers_zid()) == []
    assert got == []


# ---------------------------------------------------------------------------- the command


def cli(*args, **kw) -> subprocess.Popen:
    return popen_module("clusterhead.cli", "router", *args, **kw)


@pytest.mark.parametrize("args, says", [
    (["--listen", "tcp/0.0.0.0:7447"], "--insecure"),
    (["--listen", "tcp/127.0.0.1:7447", "--keys", "KEYS"], "is not encrypted"),
    ([], "needs an endpoint"),
    (["--listen", "tls/127.0.0.1:7447", "--keys", "KEYS", "--identity", "nobody"], "nobody.pem"),
])
def test_the_router_refuses_a_bad_configuration_in_one_line(keys, args, says):
    proc = cli(*[str(keys) if a == "KEYS" else a for a in args])
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in err


def test_the_router_routes_until_sigterm_and_logs_its_links(keys):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = cli("--listen", endpoint, "--keys", keys)
    try:
        got: list[bytes] = []
        with client(keys, "head-A", endpoint) as head_a, client(keys, "cam01", endpoint) as cam01:
            head_a.declare_subscriber(P.measurement_key("A", "cam01"), lambda s: got.append(s.payload.to_bytes()))
            assert wait_until(lambda: list(cam01.info.routers_zid()) and list(head_a.info.routers_zid()), 30)
            time.sleep(SETTLE)
            cam01.put(P.measurement_key("A", "cam01"), b"through the router")
            assert wait_until(lambda: got)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "mutual TLS" in err and "links: 0 peers" not in err.split("router stopped")[0].splitlines()[0]
    assert "router stopped" in err


def test_a_room_s_head_is_named_from_the_lab_and_an_unknown_room_is_refused(keys):
    from camnet.network import session_config

    net = NetworkSettings(connect=("tls/127.0.0.1:7447",), keys=keys, mode="client")
    conf = json.loads(str(session_config(net, "head", room="B")))
    assert conf["mode"] == "client"
    assert conf["transport"]["link"]["tls"]["connect_certificate"] == str(keys / "head-B.pem")
    with pytest.raises(KeysError, match="no room 'C'"):
        session_config(net, "head", room="C")
    with pytest.raises(KeysError, match="head.pem"):  # a lab of several rooms has no room-less head
        session_config(net, "head")
